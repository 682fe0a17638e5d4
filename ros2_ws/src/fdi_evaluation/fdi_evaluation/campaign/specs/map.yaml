# The map of issue 12 (docs/evaluation.md "The map"): every component, every fault kind the
# simulator injects on the ideal-actuator building, a ladder of sizes, onsets in El
# Centro's strong motion (3 s; peak 1 m/s^2 at 2-4 s) and in its quiet tail (36 s; the
# ground's RMS there is 3 % of the peak), ten noise seeds, stiffness -5 %, 0, +5 % of the
# simulated plant, both banks. Metrics: isolated within 1 s, 95 %.
#   strong  5 s runs, onset 3 s          6 660 runs
#   quiet   38 s runs, onset 36 s        6 660 runs
# Fault-free runs over the mismatch range are the `mismatch` campaign's.
name: map
description: every component and fault kind, sizes, onsets in the strong motion and the quiet tail of El Centro, 10 seeds x stiffness 0.95/1.00/1.05, both banks
scenario: elcentro
bank: [paper, robust]
sensor_noise: {std_m_s: 1.0e-4, seed: {first: 1, count: 10}}
model_mismatch: {stiffness_scale: [0.95, 1.0, 1.05]}
metrics: {isolation_deadline_s: 1.0, probability: 0.95, delay_percentiles: [50, 95]}
groups:
  - name: strong
    duration_s: 5.0
    faults:
      - {component: sensors, kind: bias, start_s: 3.0,
         magnitude: [2.5e-4, 5.0e-4, 1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2]}
      - {component: sensors, kind: drift, start_s: 3.0,
         magnitude: [5.0e-4, 1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2, 5.0e-2]}
      - {component: sensors, kind: gain, start_s: 3.0,
         magnitude: [0.99, 0.98, 0.95, 0.9, 0.8, 0.5]}
      - {component: sensors, kind: stuck, start_s: 3.0}
      - {component: sensors, kind: intermittent, start_s: 3.0, period_s: 0.5, duty: 0.5,
         magnitude: [1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2]}
      - {component: actuators, kind: additive, start_s: 3.0,
         magnitude: [3.0e+2, 1.0e+3, 3.0e+3, 1.0e+4, 3.0e+4, 1.0e+5]}
      - {component: actuators, kind: loss_of_effectiveness, start_s: 3.0,
         magnitude: [0.25, 0.5, 0.75, 1.0]}
      - {component: actuators, kind: stuck, start_s: 3.0}
  - name: quiet
    duration_s: 38.0
    faults:
      - {component: sensors, kind: bias, start_s: 36.0,
         magnitude: [2.5e-4, 5.0e-4, 1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2]}
      - {component: sensors, kind: drift, start_s: 36.0,
         magnitude: [5.0e-4, 1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2, 5.0e-2]}
      - {component: sensors, kind: gain, start_s: 36.0,
         magnitude: [0.99, 0.98, 0.95, 0.9, 0.8, 0.5]}
      - {component: sensors, kind: stuck, start_s: 36.0}
      - {component: sensors, kind: intermittent, start_s: 36.0, period_s: 0.5, duty: 0.5,
         magnitude: [1.0e-3, 2.0e-3, 5.0e-3, 1.0e-2, 2.0e-2]}
      - {component: actuators, kind: additive, start_s: 36.0,
         magnitude: [3.0e+2, 1.0e+3, 3.0e+3, 1.0e+4, 3.0e+4, 1.0e+5]}
      - {component: actuators, kind: loss_of_effectiveness, start_s: 36.0,
         magnitude: [0.25, 0.5, 0.75, 1.0]}
      - {component: actuators, kind: stuck, start_s: 36.0}
