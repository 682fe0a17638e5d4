"""Residual evaluation, adaptive thresholds, fault isolation and the /fdi/diagnosis publisher."""
