#!/usr/bin/env bash
# Set up (or refresh) the workspace: a virtual environment with the pinned dependencies
# and a colcon build of ros2_ws. Idempotent: on a set-up machine it only rebuilds what
# changed (seconds). Where /opt/ros/jazzy exists its ROS is used instead of the wheels.
set -euo pipefail
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$root/requirements.txt" | cut -d' ' -f1)"
# the installer of the pinned dependencies (pip installs it into the venv; pip is the fallback)
UV_VERSION=0.13.15

if [ -d /opt/ros/jazzy ]; then
  set +u; source /opt/ros/jazzy/setup.bash; set -u
  reqs=$(grep -vE '^(ros-jazzy-|#|$)' "$root/requirements.txt")
  venv_args=(--system-site-packages)
else
  reqs=$(grep -vE '^(#|$)' "$root/requirements.txt")
  venv_args=()
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating virtual environment $venv"
  python3.11 -m venv "${venv_args[@]}" "$venv" 2>/dev/null || python3 -m venv "${venv_args[@]}" "$venv"
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "[setup] installing pinned dependencies"
  # uv first: it fetches and unpacks the wheels in parallel where pip takes them one by one
  # (a fresh venv here: 57 s with pip, 6 s with uv from an empty cache). uv reads neither
  # pip.conf nor $PIP_*: it asks PyPI (or $UV_INDEX_URL...). Where uv cannot be installed
  # or cannot install (no route to its index), pip does it as before, with its own
  # configuration. Both skip compiling bytecode (the bytecode step below does it once).
  # shellcheck disable=SC2086
  if ! { "$venv/bin/pip" install --disable-pip-version-check -q "uv==$UV_VERSION" \
           > "$venv/uv-install.log" 2>&1 \
         && "$venv/bin/uv" pip install --quiet --python "$venv/bin/python" $reqs \
           >> "$venv/uv-install.log" 2>&1; }; then
    echo "[setup] uv could not install them ($venv/uv-install.log): pip instead (about a" \
         "minute on a fresh machine)"
    # --no-compile: the bytecode step below compiles once, in parallel (76 -> 53 s here)
    # shellcheck disable=SC2086
    "$venv/bin/pip" install --disable-pip-version-check --no-compile -q $reqs 2>&1 | grep -v "is ignored: it is neither" || true
  fi
  "$venv/bin/python" -c "import rclpy, numpy, scipy, rosbags, mcap" \
    || { echo "[setup] dependency install failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
# The dependencies' bytecode, once per install. --no-compile above counts on Python
# caching what it compiles on first import, but with PYTHONDONTWRITEBYTECODE set (this
# machine sets it for every process) nothing is cached, and every node compiled its
# imports again at every start: 0.8 s more CPU per node, two to three times the start-up
# of a fresh clone's graph runs (docs/performance.md, "Bytecode").
bytecode="$venv/.bytecode.sha256"
if [ "$(cat "$bytecode" 2>/dev/null)" != "$want" ]; then
  echo "[setup] compiling the dependencies' bytecode (once, ~12 s)"
  # not their own test suites (1 575 of 6 573 files; nothing here imports them): 16 -> 12 s
  "$venv/bin/python" -m compileall -q -j 0 -x '/tests?/' \
    "$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')" \
    > /dev/null 2>&1 || true      # a package's own broken test files must not stop this
  echo "$want" > "$bytecode"
fi

set +u; source "$venv/bin/activate"; set -u
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$venv"
cd "$root/ros2_ws"
mkdir -p log
# one build at a time: parallel runs would race on build/ and install/
exec 9>"$root/ros2_ws/log/.build.lock"; flock 9
echo "[setup] colcon build"
colcon --log-base log build --symlink-install --event-handlers console_cohesion- summary- \
  > "$root/ros2_ws/log/colcon-build.txt" 2>&1 \
  || { cat "$root/ros2_ws/log/colcon-build.txt" >&2; echo "[setup] colcon build failed" >&2; exit 1; }
# the workspace's own bytecode too, for the same reason (only what changed; a second)
python -m compileall -q -j 0 src > /dev/null 2>&1 || true      # build/ links to src/
echo "[setup] ready: source scripts/env.sh"
