"""ROS 2 node shells: convert messages, call the core."""

# before numpy loads: one BLAS thread, the same BLAS kernels on every machine (why:
# sil_common.blas)
from sil_common.blas import configure_node_blas

configure_node_blas()
