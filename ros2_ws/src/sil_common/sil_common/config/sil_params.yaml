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
    # the per-sample cores' compiled (numba) twins: the LQR estimator, the bank's step, the
    # supervisor's evaluation, the MR damper model (docs/performance.md "Compiled cores");
    # the same numbers to rounding, the same diagnoses, ~100 us less CPU per sample (MR
    # plant: ~130 us more); costs numba's import (~1.5 s) at start. The offline chain
    # honours it too
    compiled_cores: false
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
      model: spencer1997             # sil_common/data/mr_damper_<model>.yaml (published values)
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
      # the only place these values are written: uio_bank.bank.DesignSettings reads them,
      # design_uio has no defaults. Bank size m + p + 2 follows from building.*
      bank: robust                   # paper | robust (also decoupled from the ground motion) | both (robust + paper rows, docs/supervisor.md)
      k1_method: riccati             # riccati (dual Kalman gain) | place (real poles)
      k1_process_weight: 1.0         # riccati: Q = q I on the observable part of (C, TA)
      k1_noise_weight: 1.0e+6        # riccati: R = r I; large r = slow, sensitive (docs/uio.md)
      k1_bandwidth_rad_s: 50.0       # place: poles exp(-w (1 + 0.1 k) Ts)
      structure_threshold: 1.0e-6    # sensitive if band gain > this * max over observers
      band_hz: [0.1, 20.0]           # band of the structure and fault-to-noise gains
      measurement_noise_std_m_s: 1.0e-4   # sensor noise std for residual RMS / FNR figures
      damper_residual:               # MR building (building.actuator: mr): Bouc-Wen force vs load cell
        drift_time_constant_s: 5.0   # tau of the leaky integrator of the measured velocity that
                                     # gives the damper's drift (docs/mr_damper.md, Monitoring)
        load_cell_noise_std_N: 10.0  # load-cell noise std (N) for the residual's noise figures
    supervisor:                      # residual evaluation and isolation (docs/supervisor.md)
      window_s: 0.01                 # N_w Ts: window of the RMS evaluation J_i
      excitation_time_constant_s: 0.2   # tau_e of the excitation EWMA e_y, e_u
      false_alarm_probability: 1.0e-9   # alpha: P(J_i > theta_i) per sample, noise only
      excitation_safety_factor: 1.2  # a_i, b_i = this * the least gains of the calibration
      warmup_s: 0.5                  # STALE this long after start or a reset
      max_gap_samples: 10            # more missing samples than this reset the evaluation
      # warm-up after such a gap: the bank and the uncertainty filter bridge lost samples,
      # but over a long gap the observers drift (slowest pole 0.9966/sample, tau 0.29 s)
      # and the tracked model error is not learnt while warming up; with 0.5 s or 2 s a
      # fault-free El Centro run with 11-500 sample gaps raised alarms, 3 s: none in 20
      # runs (docs/supervisor.md "Lost samples")
      gap_warmup_s: 3.0
      confirm_time_s: 0.05           # a stable pattern this long isolates a nested signature
      # isolation uses the observers that see a fault at >= this x its best observer's gain:
      # the robust bank's actuator-1 observer sees sensor_1 at 2.8e-4 and the sensor-1 one
      # actuator_1 at 6.6e-4 (docs/uio.md), which told them apart on paper and named the wrong
      # one in practice (docs/supervisor.md "Weak sensitivities and leakage"); 0: the design's
      sensitivity_ratio: 0.01
      required_gain_ratio: 0.0       # R_f: sensitive observers with gain >= this x the best; 0: all
      episode_timeout_s: 1.0         # no alarm this long ends an unisolated episode
      release_time_s: 0.0            # no alarm this long releases an isolated fault; 0 latches
      episode_hold_s: 1.0            # no alarm this long ends an isolated episode (a fault with a persistent signature): ERROR -> latched WARN until /fdi/reset; 0: never
      ground_motion_level_m_s: 5.0e-3   # e_y above this: shaking, reported as excitation
      # uio.bank: both - the paper rows that see the ground motion have no threshold while the
      # e_y of the threshold is above this (docs/supervisor.md "Both banks")
      quiet_rows_level_m_s: 5.0e-3
      # the model_mismatch hypothesis (docs/supervisor.md): off by default in this version -
      # with it on no component is ever named wrongly over stiffness 0.70-1.30 x damping
      # 0.5-2, but faults starting in the strong motion are reported as mismatch (and a
      # 20 kN damper fault ends as "no fault" when its episode times out)
      mismatch_hypothesis: false
      mismatch_level_m_s: 5.0e-4     # e_y above this: alarms within the damper directions may be model mismatch
      mismatch_bound: 200.0          # ... unless a J_i > this x Th_i in the episode (+-30 % gives <= 74)
      # an alarm counts only if its J_i/Th_i is at least this x the sample's largest: a large
      # fault leaks into the observers decoupled from it when the model is a few percent off
      # (docs/supervisor.md "Weak sensitivities and leakage"); 0 counts every alarm (the paper's)
      leakage_ratio: 0.01
      # an episode names a component only within this long of its onset, later it stays
      # "detected, not isolated": in the map the only wrong names left came 1.9 s after the
      # onset of small sensor faults in the strong motion, the pattern by then holding the
      # model mismatch's alarms too (docs/supervisor.md); 0: at any time
      isolation_window_s: 1.0
      # sequential test (docs/supervisor.md "Sequential test"): a CUSUM of each observer's
      # whitened residual energy beside the window test (an observer alarms if either does)
      sequential_test: false
      sequential_reference: 2.0      # kappa_q: CUSUM drift in a still building, x the noise energy
      sequential_safety_factor: 1.2  # kappa_e = this x the least excitation drift of the calibration
      sequential_cap: 2.0            # S_i capped at this x its limit h_i (the alarm ends soon after a fault)
      # thresholds matched to the model uncertainty (docs/supervisor.md "Thresholds matched
      # to the uncertainty"): Th_i += sum_j bound_j x the windowed RMS of the residual's
      # response to a scale error of K (j = stiffness) and C (damping), and a_i, b_i x scale;
      # with tracking the model follows the building (RLS of the scale errors, learning only
      # outside alarm episodes) and the bounds are those of the tracking error. On by default:
      # 0 alarms over stiffness 0.70-1.30 x damping 0.5-2 where the calibrated thresholds
      # named a wrong component (docs/supervisor.md); the MR building's damper rows keep
      # their calibration
      uncertainty_threshold: true
      uncertainty_stiffness_bound: 0.02     # |delta_K - its estimate| max (1)
      uncertainty_damping_bound: 0.02       # |delta_C - its estimate| max (1)
      uncertainty_drift_time_constant_s: 10.0   # leak of the drift read from the velocities
      uncertainty_excitation_scale: 0.0     # factor on the calibrated a_i, b_i where the part applies
      uncertainty_tracking_time_constant_s: 2.0   # > 0: RLS of delta (forgetting), 0: no tracking
      uncertainty_tracking_prior_std: 0.05  # the nominal model trusted to this (1 sigma) until data say otherwise
      uncertainty_tracking_level_m_s: 5.0e-4  # learn only while e_y is above this (at rest: ~1.7e-4, the noise)
      stale_timeout_s: 0.5           # node: no complete sample this long (wall clock) -> STALE
      residual_input: merged         # node: /uio/residuals (merged) or /uio/residual_1..N (split)
      excitation_input: residuals    # node, merged only: y_k, u_k from /uio/residuals (residuals) or their own topics (topics)
      # constants of `calibrate` per uio.bank, each in a file of its own with the settings
      # (window_s, excitation_time_constant_s, false_alarm_probability,
      # excitation_safety_factor) and bank design it was made for: change one and
      # `calibrate` again. Relative names: beside this file, else in the shipped config.
      calibration_files:
        paper: calibration_paper.yaml
        robust: calibration_robust.yaml
        both: calibration_both.yaml             # uio.bank: both (robust rows, then the paper's)
        paper_mr: calibration_paper_mr.yaml     # MR building: bank + damper-model residuals
        robust_mr: calibration_robust_mr.yaml
