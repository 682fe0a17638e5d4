# Source this file (bash) to use the workspace: venv, ROS, built packages, loopback DDS.
# Run scripts/setup.sh once first.
_sil_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
set +u
[ -d /opt/ros/jazzy ] && source /opt/ros/jazzy/setup.bash
source "$_sil_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV"
source "$_sil_root/ros2_ws/install/setup.bash"
export SIL_ROOT="$_sil_root"
unset _sil_root
