"""ROS 2 node shells: convert messages, call the core."""

# before numpy loads: one BLAS thread, the same BLAS kernels on every machine (why:
# sil_common.blas)
from sil_common.blas import pin_blas_kernels, use_one_blas_thread

use_one_blas_thread()
pin_blas_kernels()
