# The one parameter file of the SIL fault monitor: every node reads it with
#   --ros-args --params-file sil_params.yaml
# and the offline cores read it with building_sim.parameters.load_parameters().
# Defaults are the values of the paper (Robust FDI in semi-actively controlled buildings
# using a set of UIOs, eq. 1-9 and section IV). Matrices are row-major flat lists of
# floats (ROS parameters cannot nest lists); their shapes follow from story_mass_kg (n)
# and damper_location (n x m).
/**:
  ros__parameters:
    sample_time_s: 0.001            # Ts of the discretisation and of every topic (1 kHz)
    building:
      story_mass_kg: [6.0e+3, 6.0e+3, 6.0e+3]          # diagonal of M (eq. 3)
      stiffness_N_per_m: [3.4e+6, -1.8e+6, 0.0,         # K (eq. 3)
                          -1.8e+6, 3.4e+6, -1.6e+6,
                          0.0, -1.6e+6, 1.6e+6]
      damping_N_s_per_m: [12.4e+3, -5.16e+3, 0.0,       # C (eq. 3)
                          -5.16e+3, 12.4e+3, -4.59e+3,
                          0.0, -4.59e+3, 7.2e+3]
      damper_location: [-1.0, 1.0, 0.0,                 # L_u (eq. 3), n x m
                        0.0, -1.0, 1.0,
                        0.0, 0.0, -1.0]
      actuator: ideal               # ideal: the command is the force (N), applied exactly (the
                                    # paper); mr: an MR damper per location (damper section), the
                                    # command is its voltage (V) and a load cell measures its force
    controller:
      kind: lqr                      # lqr: forces (ideal actuator); clipped_optimal, passive_off
                                     # (0 V), passive_on (V_max): voltages (building.actuator: mr)
      state_weight: 1.0e+3           # Q = state_weight * I (paper, section IV)
      input_weight: 1.0e-3           # R = input_weight * I (paper, section IV)
      force_limit_N: 0.0             # |u_i| <= limit; 0 means no limit
      # steady-state Kalman filter behind the LQR (the paper does not say which estimator)
      estimator_ground_acceleration_std_m_s2: 1.0   # process noise: ground motion as white noise
      estimator_drift_std_m: 1.0e-5                 # process noise on each drift per sample
      estimator_measurement_std_m_s: 1.0e-4         # sensor noise std assumed by the filter
      clipped_optimal:               # Dyke et al. 1996: v_i = V_max H((f_c,i - f_i) f_i), f_c of
        state_weight: 3.0e+10        # an LQR (same estimator) with these weights, Q = q I, R = r I
        input_weight: 1.0            # (docs/mr_damper.md: chosen so that f_c is the damper's size)
    damper:                          # MR dampers (building.actuator: mr), docs/mr_damper.md
      model: spencer1997             # building_sim/data/mr_damper_<model>.yaml (published values)
      force_scale: 10.0              # multiplies every force parameter of the published device:
                                     # 12.6 kN at V_max and 0.1 m/s, 2.9 kN at 0 V (docs)
      substeps: 2                    # backward Euler sub-steps of the damper model per sample
    simulator:
      scenario: elcentro_sensor_fault   # shipped scenario name or path to a scenario YAML
      mode: lockstep                    # lockstep | realtime
      lockstep_topics: [/control/command]   # stamps to wait for before sample k+1
      # lockstep_max_lag: [/fdi/diagnosis=500]   # topic=samples a slower stream may lag
      lockstep_timeout_s: 10.0          # no progress this long (wall) stops the run
      required_subscribers: [/building/measurement=1]   # topic=count before sample 0
    uio:                             # unknown input observer bank (uio_bank, docs/uio.md)
      bank: robust                   # paper | robust (also decoupled from the ground motion)
      k1_method: riccati             # riccati (dual Kalman gain) | place (real poles)
      k1_process_weight: 1.0         # riccati: Q = q I on the observable part of (C, TA)
      k1_noise_weight: 1.0e+6        # riccati: R = r I; large r = slow, sensitive (docs/uio.md)
      k1_bandwidth_rad_s: 50.0       # place: poles exp(-w (1 + 0.1 k) Ts)
      structure_threshold: 1.0e-6    # sensitive if band gain > this * max over observers
      band_hz: [0.1, 20.0]           # band of the structure and fault-to-noise gains
      measurement_noise_std_m_s: 1.0e-4   # sensor noise std for residual RMS / FNR figures
    supervisor:                      # residual evaluation and isolation (docs/supervisor.md)
      window_s: 0.01                 # N_w Ts: window of the RMS evaluation J_i
      excitation_time_constant_s: 0.2   # tau_e of the excitation EWMA e_y, e_u
      false_alarm_probability: 1.0e-9   # alpha: P(J_i > theta_i) per sample, noise only
      excitation_safety_factor: 1.2  # a_i, b_i = this * the least gains of the calibration
      warmup_s: 0.5                  # STALE this long after start or a reset
      max_gap_samples: 10            # more missing samples than this reset the evaluation
      confirm_time_s: 0.05           # a stable pattern this long isolates a nested signature
      required_gain_ratio: 0.0       # R_f: sensitive observers with gain >= this x the best; 0: all
      episode_timeout_s: 1.0         # no alarm this long ends an unisolated episode
      release_time_s: 0.0            # no alarm this long releases an isolated fault; 0 latches
      ground_motion_level_m_s: 5.0e-3   # e_y above this: shaking, reported as excitation
      stale_timeout_s: 0.5           # node: no complete sample this long (wall clock) -> STALE
      # calibration settings: the window_s, excitation_time_constant_s, false_alarm_probability
      # and excitation_safety_factor it was made with; change one and `calibrate` again
      # >>> calibration (written by `calibrate`, per uio.bank; do not edit by hand)
      calibration:
        paper:
          residual_covariance_m2_s2: [5.000964587e-09, 5.003370876e-09, -1.126268997e-11, 5.003370876e-09, 5.005780645e-09, -1.610627621e-11, -1.126268997e-11, -1.610627621e-11, 1.008049218e-08, 8.314095180e-09, 3.319822908e-09, -1.675164118e-09, 3.319822908e-09, 3.332700057e-09, 3.347006445e-09, -1.675164118e-09, 3.347006445e-09, 8.372751763e-09, 1.003409292e-08, -7.347820334e-11, -3.430535090e-11, -7.347820334e-11, 8.062493522e-09, 4.028320782e-09, -3.430535090e-11, 4.028320782e-09, 2.012699041e-09, 1.848146608e-15, -4.330820688e-12, -2.158262495e-14, -4.330820688e-12, 1.014921291e-08, -3.116270546e-11, -2.158262495e-14, -3.116270546e-11, 1.007522174e-08, 7.644184939e-44, 1.490278458e-27, 3.641864383e-28, 1.490278458e-27, 1.012069730e-08, -4.162031949e-11, 3.641864383e-28, -4.162031949e-11, 1.006873667e-08, 1.003752745e-08, -4.629527182e-27, 3.589065436e-11, -4.629527182e-27, 7.212985926e-43, -3.740360987e-27, 3.589065436e-11, -3.740360987e-27, 1.007293019e-08, 1.003567629e-08, -1.007953560e-10, 2.414461535e-27, -1.007953560e-10, 1.011485707e-08, 3.319989484e-27, 2.414461535e-27, 3.319989484e-27, 1.219930593e-42, 8.828291388e-38, -4.666557026e-38, -1.914559671e-38, -4.666557026e-38, 2.571102277e-38, 1.077905665e-38, -1.914559671e-38, 1.077905665e-38, 4.599326563e-39]
          noise_threshold: [2.089863840e+00, 2.089992062e+00, 2.060761533e+00, 2.052145031e+00, 2.052200839e+00, 2.082653146e+00, 2.034655409e+00, 1.000000000e+00]
          output_gain_s_per_m: [0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 6.894383605e+02, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00]
          input_gain_per_N: [2.898786317e+02, 3.619744471e+02, 3.762652346e+02, 6.359905796e+00, 2.221424040e+02, 2.986467750e+02, 3.391837233e+02, 0.000000000e+00]
          bank_noise_gain: [1.421288169e+00, 1.419500796e+00, 1.420084222e+00, 1.422981669e+00, 1.421699542e+00, 1.420945501e+00, 1.420621809e+00, 3.454172475e-15]
          settings: [1.000000000e-02, 2.000000000e-01, 1.000000000e-09, 1.200000000e+00]
        robust:
          residual_covariance_m2_s2: [1.070972795e-19, 1.589485596e-17, -3.289416393e-14, 1.589485596e-17, 2.359037010e-15, -4.881991402e-12, -3.289416393e-14, -4.881991402e-12, 1.010320734e-08, 3.784874223e-16, -8.727865570e-13, -1.746697376e-12, -8.727865570e-13, 2.012633259e-09, 4.027859049e-09, -1.746697376e-12, 4.027859049e-09, 8.060906502e-09, 1.488938804e-15, -3.475132037e-12, -1.736312091e-12, -3.475132037e-12, 8.110838836e-09, 4.052492794e-09, -1.736312091e-12, 4.052492794e-09, 2.024784141e-09, 1.848146608e-15, -4.330820688e-12, -2.158262495e-14, -4.330820688e-12, 1.014921291e-08, -3.116270546e-11, -2.158262495e-14, -3.116270546e-11, 1.007522174e-08, 7.306846511e-26, 1.111961741e-19, -1.370597128e-17, 1.111961741e-19, 8.353233626e-13, -1.029614383e-10, -1.370597128e-17, -1.029614383e-10, 1.269096287e-08, 1.213151465e-19, 1.319952460e-32, -3.504179476e-14, 1.319952460e-32, 1.273186031e-40, -3.812673367e-27, -3.504179476e-14, -3.812673367e-27, 1.012179777e-08, 1.852617236e-15, -4.341472377e-12, 6.157106742e-28, -4.341472377e-12, 1.017392153e-08, -1.442872727e-24, 6.157106742e-28, -1.442872727e-24, 7.011975906e-40, 1.002187770e-08, -9.432589859e-11, 2.585988764e-11, -9.432589859e-11, 1.010805279e-08, -4.821859607e-11, 2.585988764e-11, -4.821859607e-11, 1.005876033e-08]
          noise_threshold: [2.573044155e+00, 2.565086164e+00, 2.479086926e+00, 2.052145031e+00, 2.588964303e+00, 2.569374779e+00, 2.454431148e+00, 1.855412983e+00]
          output_gain_s_per_m: [0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00, 0.000000000e+00]
          input_gain_per_N: [5.665258811e+00, 8.582461547e+00, 6.005804109e+00, 6.359905796e+00, 5.665897847e+00, 8.674709467e+00, 9.511857226e+00, 3.117733500e+02]
          bank_noise_gain: [1.007179353e+00, 1.005947382e+00, 1.007503168e+00, 1.422981669e+00, 1.128841048e+00, 1.007932877e+00, 1.008009782e+00, 1.739421063e+00]
          settings: [1.000000000e-02, 2.000000000e-01, 1.000000000e-09, 1.200000000e+00]
      # <<< calibration
