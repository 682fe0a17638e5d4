description: sensor 1 bias of 4 m/s from 13.33 s (paper, scenario 1, fig. 3)
duration_s: 20.0
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 2}
faults:
  - {component: sensor_1, kind: bias, start_s: 13.33, magnitude: 4.0}
