description: fault- and disturbance-free case (paper, fig. 2)
duration_s: 20.0
ground_motion: {kind: none}
sensor_noise: {std_m_s: 1.0e-4, seed: 1}
