"""Shear-frame building simulator: model, ground motion, faults, noise, /clock."""
