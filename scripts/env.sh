# Source this file (bash) to use the workspace: venv, ROS, built packages, loopback DDS.
# Run scripts/setup.sh once first.
#
# DDS stays on this machine by default: Fast DDS loads sil_common's fastdds_loopback.xml
# (shared memory + UDP on 127.0.0.1 only, discovery by unicast to 127.0.0.1). For a real
# deployment across machines opt out with `SIL_DDS_LOOPBACK=0 source scripts/env.sh`
# (then ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST as before, or SUBNET if you export it).
_sil_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
set +u
[ -d /opt/ros/jazzy ] && source /opt/ros/jazzy/setup.bash
source "$_sil_root/.venv/bin/activate"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV"
source "$_sil_root/ros2_ws/install/setup.bash"
if [ "${SIL_DDS_LOOPBACK:-1}" != 0 ]; then
  # Fast DDS 2.14 (Jazzy) reads FASTRTPS_..., Fast DDS 3 FASTDDS_...
  export FASTRTPS_DEFAULT_PROFILES_FILE="$_sil_root/ros2_ws/install/sil_common/share/sil_common/config/fastdds_loopback.xml"
  export FASTDDS_DEFAULT_PROFILES_FILE="$FASTRTPS_DEFAULT_PROFILES_FILE"
  # LOCALHOST would make rmw_fastrtps add an unrestricted UDP transport of its own; the
  # profile does what LOCALHOST does (sil_common.ros repairs a LOCALHOST exported later)
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
else
  for _sil_var in FASTRTPS_DEFAULT_PROFILES_FILE FASTDDS_DEFAULT_PROFILES_FILE; do
    # a profile of your own stays; ours goes
    [[ "${!_sil_var}" == */fastdds_loopback.xml ]] && unset "$_sil_var"
  done
  unset _sil_var
  # SYSTEM_DEFAULT is what the loopback branch set: back to LOCALHOST
  [[ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-SYSTEM_DEFAULT}" == SYSTEM_DEFAULT ]] \
    && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
fi
export SIL_ROOT="$_sil_root"
unset _sil_root
