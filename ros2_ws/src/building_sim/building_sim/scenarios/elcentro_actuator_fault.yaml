description: El Centro (peak 1 m/s^2) with a damper 2 additive force of 20 kN from 5 s, in the strong motion
duration_s: 20.0
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 7}
faults:
  - {component: actuator_2, kind: additive, start_s: 5.0, magnitude: 2.0e+4}
