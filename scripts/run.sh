#!/usr/bin/env bash
# The main job (README): set up if needed, then run a SIL scenario end to end.
#   bash scripts/run.sh [--ideal] [--scenario NAME|FILE] [--mode realtime] [--bank eight] ...
# (python scripts/run_sil.py --help lists every option)
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh" >/dev/null
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
# The default: the semi-active building of the paper (MR dampers, clipped-optimal control,
# El Centro with damper 2's current driver failing at 5 s: sil_params_mr.yaml). --ideal,
# or any --params FILE, runs that configuration instead (--ideal: the shipped parameter
# file, the paper's ideal actuators, default scenario El Centro with a sensor 2 bias).
params=(--params "$root/ros2_ws/src/sil_common/sil_common/config/sil_params_mr.yaml")
args=()
for arg in "$@"; do
    case "$arg" in
        --ideal) params=() ;;
        --params|--params=*) params=(); args+=("$arg") ;;
        *) args+=("$arg") ;;
    esac
done
exec python "$root/scripts/run_sil.py" "${params[@]}" "${args[@]}"
