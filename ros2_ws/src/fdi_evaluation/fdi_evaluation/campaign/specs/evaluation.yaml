# The runs of benchmarks/bench_evaluation.py (docs/evaluation.md) as a campaign, both banks:
#   shipped              the paper's scenarios and El Centro as shipped (their own faults)
#   in_elcentro / quiet  small faults (sensor bias 2 mm/s, damper force 1 kN) at 3 s, 7 s runs
#   ladder               fault sizes at 3 s in El Centro's strong motion, 5 s runs: the
#                        smallest size isolated within 0.5 s (metrics.isolation_deadline_s)
#   fault_free_elcentro  40 s of El Centro, 20 noise seeds x stiffness -5 %, 0, +5 %
# 260 runs; 7.8 minutes on 2 workers here (shared machine, load average ~10).
name: evaluation
description: the supervisor evaluation of docs/evaluation.md (benchmarks/bench_evaluation.py) as a campaign
bank: [paper, robust]
metrics: {isolation_deadline_s: 0.5, probability: 0.95}
groups:
  - name: shipped
    scenario: [paper_sensor_fault, paper_actuator_fault, paper_sinusoid, elcentro]
    faults: scenario
  - name: in_elcentro
    scenario: elcentro
    duration_s: 7.0
    faults:
      - {component: sensors, kind: bias, magnitude: 0.002, start_s: 3.0}
      - {component: actuators, kind: additive, magnitude: 1000.0, start_s: 3.0}
  - name: quiet
    scenario: fault_free
    duration_s: 7.0
    faults:
      - {component: sensors, kind: bias, magnitude: 0.002, start_s: 3.0}
      - {component: actuators, kind: additive, magnitude: 1000.0, start_s: 3.0}
  - name: ladder
    scenario: elcentro
    duration_s: 5.0
    faults:
      - {component: sensors, kind: bias, start_s: 3.0,
         magnitude: [5.0e-4, 1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2, 5.0e-2, 0.1, 0.5, 4.0]}
      - {component: actuators, kind: additive, start_s: 3.0,
         magnitude: [3.0e+2, 1.0e+3, 3.0e+3, 1.0e+4, 3.0e+4, 1.0e+5, 5.0e+5, 2.0e+6]}
  - name: fault_free_elcentro
    scenario: elcentro
    sensor_noise: {seed: {first: 1, count: 20}}
    model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
