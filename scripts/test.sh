#!/usr/bin/env bash
# The test command (README, .ci/run): set up if needed, lint, then the whole test suite.
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
# a domain of our own for this run, so concurrent runs on the machine never meet
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
cd "$root"
echo "[test] ruff check"
ruff check .
echo "[test] pytest (ROS_DOMAIN_ID=$ROS_DOMAIN_ID)"
python -m pytest "$@"
