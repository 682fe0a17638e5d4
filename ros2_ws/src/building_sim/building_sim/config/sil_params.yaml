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
    controller:
      state_weight: 1.0e+3           # Q = state_weight * I (paper, section IV)
      input_weight: 1.0e-3           # R = input_weight * I (paper, section IV)
      force_limit_N: 0.0             # |u_i| <= limit; 0 means no limit
      # steady-state Kalman filter behind the LQR (the paper does not say which estimator)
      estimator_ground_acceleration_std_m_s2: 1.0   # process noise: ground motion as white noise
      estimator_measurement_std_m_s: 1.0e-4         # sensor noise std assumed by the filter
    simulator:
      scenario: elcentro_sensor_fault   # shipped scenario name or path to a scenario YAML
      mode: lockstep                    # lockstep | realtime
      lockstep_topics: [/control/command]   # stamps to wait for before sample k+1
      lockstep_timeout_s: 10.0          # no progress this long (wall) stops the run
      required_subscribers: [/building/measurement=1]   # topic=count before sample 0
