# Issue 12 point 2: the mismatch sweep of the shipped `mismatch` spec (fault-free El
# Centro, stiffness 0.70..1.30 x damping 0.5..2, three seeds) with the uncertainty
# threshold with tracking on and the model_mismatch hypothesis OFF, robust bank: the
# strict target (no component ERROR), an alarm here would be a false one.
name: uncertainty_tracking_mismatch
description: fault-free El Centro over stiffness x damping, uncertainty threshold with tracking on, mismatch hypothesis off
parameters: uncertainty_tracking_on.yaml
scenario: elcentro
duration_s: 12.0
bank: robust
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 3}}
model_mismatch:
  stiffness_scale: [0.70, 0.75, 0.80, 0.85, 0.90, 0.95, 1.00, 1.05, 1.10, 1.15, 1.20, 1.25, 1.30]
  damping_scale: [0.5, 0.75, 1.0, 1.5, 2.0]
fault_free: true
metrics: {isolation_deadline_s: 1.0, probability: 0.95}
