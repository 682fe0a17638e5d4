# A quick campaign (124 runs of 6 s; 36 s on 2 workers here at load average 3-4, about a
# minute when the machine is busier): every component, a ladder of fault sizes injected at 3 s into the
# strong motion of El Centro (peak 1 m/s^2), four noise seeds, and the fault-free runs;
# the robust bank.
name: quick
description: every component, five sizes at 3 s in El Centro's strong motion, four noise seeds, robust bank
scenario: elcentro
duration_s: 6.0
bank: robust
sensor_noise: {seed: {first: 1, count: 4}}
faults:
  - {component: sensors, kind: bias, magnitude: [1.0e-3, 3.0e-3, 1.0e-2, 0.1, 1.0], start_s: 3.0}
  - {component: actuators, kind: additive, magnitude: [1.0e+3, 3.0e+3, 1.0e+4, 1.0e+5, 1.0e+6],
     start_s: 3.0}
fault_free: true
metrics: {isolation_deadline_s: 1.0, probability: 0.95}
