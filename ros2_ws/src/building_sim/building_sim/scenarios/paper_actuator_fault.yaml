description: damper 2 additive force of 0.5e6 N from 13.33 s (paper, scenario 2, fig. 4)
duration_s: 20.0
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 3}
faults:
  - {component: actuator_2, kind: additive, start_s: 13.33, magnitude: 5.0e+5}
