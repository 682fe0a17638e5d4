# The paper's "earthquake in a sinusoidal form with the amplitude of 10 mm and frequency
# of 2 Hz": read as a ground displacement of 10 mm amplitude, i.e. a ground acceleration
# of 0.01 * (2 pi 2)^2 = 1.58 m/s^2 amplitude.
description: sinusoidal ground motion, 10 mm at 2 Hz, no fault (paper, scenario 3, fig. 5)
duration_s: 20.0
ground_motion: {kind: sinusoid, amplitude: 0.010, amplitude_of: displacement, frequency_hz: 2.0}
sensor_noise: {std_m_s: 1.0e-4, seed: 4}
