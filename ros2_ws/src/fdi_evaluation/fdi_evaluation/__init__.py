"""Offline evaluation of the monitor: closed-loop runs, calibration, bag analysis, plots."""

# before numpy loads (where this package is imported first, e.g. its commands): the same
# BLAS kernels as the nodes, so offline numbers are those of the graph (sil_common.blas)
from sil_common.blas import pin_blas_kernels

pin_blas_kernels()
