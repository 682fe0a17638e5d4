description: MR dampers (building.actuator mr), El Centro (peak 1 m/s^2), the current driver of damper 2 fails (0 V, passive-off) from 5 s, in the strong motion
duration_s: 20.0
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 7, load_cell_std_N: 10.0}
faults:
  - {component: actuator_2, kind: driver_failure, start_s: 5.0}
