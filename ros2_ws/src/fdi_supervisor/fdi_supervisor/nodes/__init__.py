"""ROS 2 node shells: convert messages, call the core."""

# before numpy loads: one BLAS thread (why: sil_common.blas)
from sil_common.blas import use_one_blas_thread

use_one_blas_thread()
