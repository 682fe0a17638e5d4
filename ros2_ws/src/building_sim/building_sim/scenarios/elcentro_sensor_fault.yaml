description: El Centro (peak 1 m/s^2) with a sensor 2 bias of 0.02 m/s from 5 s, in the strong motion
duration_s: 20.0
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 6}
faults:
  - {component: sensor_2, kind: bias, start_s: 5.0, magnitude: 0.02}
