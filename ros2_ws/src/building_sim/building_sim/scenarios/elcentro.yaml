description: El Centro 1940 NS scaled to a peak of 1 m/s^2 (paper, section II), no fault
duration_s: 40.0
ground_motion: {kind: elcentro, peak_m_s2: 1.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 5}
