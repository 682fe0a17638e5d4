# Fault-free El Centro runs (peak 1 m/s^2, noise 1e-4 m/s, three seeds) over the model
# mismatch range of issue 12: stiffness 0.70..1.30 x damping 0.5..2 of the simulated
# plant (the monitor keeps the nominal model). Target: no component ever ERROR (no
# false isolation); outside +-5 % stiffness only the `model_mismatch` WARN. The table of
# docs/evaluation.md ("Model mismatch") is this campaign's.
name: mismatch
description: fault-free El Centro over stiffness 0.70..1.30 x damping 0.5..2, three seeds, both banks
scenario: elcentro
duration_s: 12.0
bank: [paper, robust]
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 3}}
model_mismatch:
  stiffness_scale: [0.70, 0.75, 0.80, 0.85, 0.90, 0.95, 1.00, 1.05, 1.10, 1.15, 1.20, 1.25, 1.30]
  damping_scale: [0.5, 0.75, 1.0, 1.5, 2.0]
fault_free: true
metrics: {isolation_deadline_s: 1.0, probability: 0.95}
