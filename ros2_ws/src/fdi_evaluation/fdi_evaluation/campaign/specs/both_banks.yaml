# uio.bank: both against robust (docs/supervisor.md "Both banks", issue 12 point 4): every
# component, two sizes, onsets in a building without ground motion, in El Centro's strong
# motion (3 s; peak 1 m/s^2 at 2-4 s) and in its quiet tail (36 s), two noise seeds,
# stiffness -5 %, 0, +5 % of the simulated plant, and the fault-free runs of each.
#   still   4 s runs, onset 2 s, no ground motion    156 runs
#   strong  5 s runs, onset 3 s                      156 runs
#   quiet   38 s runs, onset 36 s                    156 runs
name: both_banks
description: both banks against robust - every component, two sizes, a still building, El Centro's strong motion and quiet tail, 2 seeds x stiffness 0.95/1.00/1.05
scenario: elcentro
bank: [robust, both]
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 2}}
model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
fault_free: true
metrics: {isolation_deadline_s: 1.0, probability: 0.95, delay_percentiles: [50, 95]}
groups:
  - name: still
    duration_s: 4.0
    ground_motion: {kind: none}
    faults:
      - {component: sensors, kind: bias, start_s: 2.0, magnitude: [2.0e-3, 2.0e-2]}
      - {component: actuators, kind: additive, start_s: 2.0, magnitude: [3.0e+3, 3.0e+4]}
  - name: strong
    duration_s: 5.0
    faults:
      - {component: sensors, kind: bias, start_s: 3.0, magnitude: [2.0e-3, 2.0e-2]}
      - {component: actuators, kind: additive, start_s: 3.0, magnitude: [3.0e+3, 3.0e+4]}
  - name: quiet
    duration_s: 38.0
    faults:
      - {component: sensors, kind: bias, start_s: 36.0, magnitude: [2.0e-3, 2.0e-2]}
      - {component: actuators, kind: additive, start_s: 36.0, magnitude: [3.0e+3, 3.0e+4]}
