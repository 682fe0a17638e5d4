# The sequential test (CUSUM) off against on (issue 12 point 3, docs/supervisor.md
# "Sequential test"), both banks, ten noise seeds; each group twice, with the parameter
# file of the test off (<group>_off) and on (<group>_on):
#   strong      faults at 3 s in El Centro's strong motion (peak 1 m/s^2), 5 s runs
#   quiet       faults at 35 s in El Centro's quiet end (e_y 4-9 mm/s), 37 s runs
#   fault_free  40 s of El Centro at stiffness 0.95, 1.00, 1.05
#   still       a building at rest (scenario fault_free: noise only), faults at 3 s, 6 s
#               runs, sizes below and at the targets
# Targets: 0 ERROR fault-free, 0 wrong isolations, isolated within 1 s.
name: sequential
description: sequential test off vs on - small persistent faults in El Centro, both banks, ten seeds
bank: [paper, robust]
scenario: elcentro
sensor_noise: {seed: {first: 1, count: 10}}
metrics: {isolation_deadline_s: 1.0, probability: 0.95}
groups:
  - name: strong_off
    parameters: params/sequential_off.yaml
    duration_s: 5.0
    faults: &strong
      - {component: sensors, kind: bias, magnitude: 0.002, start_s: 3.0}
      - {component: sensors, kind: drift, magnitude: 0.005, start_s: 3.0}
      - {component: sensors, kind: gain, magnitude: 0.95, start_s: 3.0}
      - {component: sensors, kind: stuck, start_s: 3.0}
      - {component: actuators, kind: additive, magnitude: 1000.0, start_s: 3.0}
  - name: strong_on
    parameters: params/sequential_on.yaml
    duration_s: 5.0
    faults: *strong
  - name: quiet_off
    parameters: params/sequential_off.yaml
    duration_s: 37.0
    faults: &quiet
      - {component: sensors, kind: bias, magnitude: 0.002, start_s: 35.0}
      - {component: sensors, kind: drift, magnitude: 0.005, start_s: 35.0}
      - {component: sensors, kind: gain, magnitude: 0.95, start_s: 35.0}
      - {component: sensors, kind: stuck, start_s: 35.0}
      - {component: actuators, kind: additive, magnitude: 1000.0, start_s: 35.0}
  - name: quiet_on
    parameters: params/sequential_on.yaml
    duration_s: 37.0
    faults: *quiet
  - name: still_off
    parameters: params/sequential_off.yaml
    scenario: fault_free
    duration_s: 6.0
    faults: &still
      - {component: sensors, kind: bias, magnitude: [2.0e-4, 5.0e-4, 2.0e-3], start_s: 3.0}
      - {component: sensors, kind: drift, magnitude: [1.0e-3, 5.0e-3], start_s: 3.0}
      - {component: actuators, kind: additive, magnitude: [300.0, 1000.0], start_s: 3.0}
  - name: still_on
    parameters: params/sequential_on.yaml
    scenario: fault_free
    duration_s: 6.0
    faults: *still
  - name: fault_free_off
    parameters: params/sequential_off.yaml
    duration_s: 40.0
    model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
  - name: fault_free_on
    parameters: params/sequential_on.yaml
    duration_s: 40.0
    model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
