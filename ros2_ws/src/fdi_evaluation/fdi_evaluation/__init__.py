"""Offline evaluation of the monitor: closed-loop runs, calibration, bag analysis, plots."""
