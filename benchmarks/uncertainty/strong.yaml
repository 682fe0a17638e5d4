# Issue 12 point 2, reduced map: the robust bank in El Centro's strong motion (onset 3 s),
# the target sizes of every component, 10 seeds x stiffness 0.95/1.00/1.05, and the
# fault-free 40 s records of the same grid. Run with and without the parameter file:
#   campaign benchmarks/uncertainty/strong.yaml -o DIR        (uncertainty threshold on)
name: uncertainty_strong
description: robust bank, strong-motion onset, target sizes, uncertainty threshold on
parameters: uncertainty_on.yaml
scenario: elcentro
bank: robust
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 10}}
model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
metrics: {isolation_deadline_s: 1.0, probability: 0.95, delay_percentiles: [50, 95]}
groups:
  - name: strong
    duration_s: 5.0
    faults:
      - {component: sensors, kind: bias, start_s: 3.0, magnitude: [2.0e-3, 5.0e-3]}
      - {component: sensors, kind: drift, start_s: 3.0, magnitude: [5.0e-3, 2.0e-2]}
      - {component: sensors, kind: gain, start_s: 3.0, magnitude: [0.95]}
      - {component: sensors, kind: stuck, start_s: 3.0}
      - {component: actuators, kind: additive, start_s: 3.0, magnitude: [1.0e+3, 3.0e+3]}
  - name: fault_free
    duration_s: 40.0
    fault_free: true
