#!/usr/bin/env bash
# The main job (README): set up if needed, then run a SIL scenario end to end.
#   bash scripts/run.sh [--scenario NAME|FILE] [--mode realtime] [--bank eight] ...
# (python scripts/run_sil.py --help lists every option)
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh" >/dev/null
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 101 ))}"
exec python "$root/scripts/run_sil.py" "$@"
