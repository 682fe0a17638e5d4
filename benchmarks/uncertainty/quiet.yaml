# Issue 12 point 2: the same target sizes in El Centro's quiet tail (onset 36 s), five
# seeds x stiffness 0.95/1.00/1.05 (no regression where the baseline already isolates).
name: uncertainty_quiet
description: robust bank, quiet-tail onset, target sizes, uncertainty threshold on
parameters: uncertainty_on.yaml
scenario: elcentro
bank: robust
duration_s: 38.0
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 5}}
model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
metrics: {isolation_deadline_s: 1.0, probability: 0.95, delay_percentiles: [50, 95]}
faults:
  - {component: sensors, kind: bias, start_s: 36.0, magnitude: [2.0e-3]}
  - {component: sensors, kind: gain, start_s: 36.0, magnitude: [0.95]}
  - {component: actuators, kind: additive, start_s: 36.0, magnitude: [1.0e+3]}
