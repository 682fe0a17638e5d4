"""Discrete LQR damper controller fed by a steady-state Kalman estimate of the building state."""
