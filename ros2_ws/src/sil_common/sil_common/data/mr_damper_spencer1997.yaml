# Modified Bouc-Wen model of a magnetorheological damper (sil_common/mr_damper.py).
# Values of Table 1 of B. F. Spencer Jr., S. J. Dyke, M. K. Sain, J. D. Carlson,
# "Phenomenological model for magnetorheological dampers", Journal of Engineering
# Mechanics 123(3), 230-238, 1997: a prototype Lord damper of about 1.5 kN at 2.25 V.
# Provenance and the equations: mr_damper_spencer1997.md beside this file.
# Units exactly as published (N, cm, s, V); the loader converts to SI. gamma and beta
# are in cm^-n (cm^-2 for n = 2); A and n have no unit.
source: Spencer, Dyke, Sain and Carlson, J. Eng. Mech. 123(3), 230-238, 1997, Table 1
units: {force: N, length: cm, time: s, voltage: V}
voltage_max_V: 2.25        # the voltage range the parameters were identified over: 0 .. 2.25 V
c0a: 21.0                  # N s/cm   viscous damping at large velocity, field-independent part
c0b: 3.50                  # N s/(cm V)                              field-dependent part
k0: 46.9                   # N/cm     stiffness at large velocity
c1a: 283.0                 # N s/cm   viscous damping at low velocity (the roll-off), field-independent
c1b: 2.95                  # N s/(cm V)                              field-dependent part
k1: 5.00                   # N/cm     accumulator stiffness
x0: 14.3                   # cm       initial displacement of the accumulator spring k1
alpha_a: 140.0             # N/cm     evolutionary (hysteretic) coefficient, field-independent
alpha_b: 695.0             # N/(cm V)                                field-dependent
gamma: 363.0               # cm^-2
beta: 363.0                # cm^-2
A: 301.0                   # -
n: 2.0                     # -
eta: 190.0                 # 1/s      first-order lag of the current driver, du/dt = -eta (u - v)
