#!/usr/bin/env bash
# Run the whole test suite (linters, numeric core, nodes over real DDS, bags,
# report) inside the project's .venv: every tier. Extra arguments go to pytest;
# the tiers (markers, pytest.ini): -m "not ros" (no DDS, under a minute),
# -m "not stress" (no CPU hogs, netns, SIGKILL/restart or long runs; a few minutes).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DOB_SERVO_VENV:-$repo/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  echo "test.sh: no $venv; run scripts/setup.sh first" >&2
  exit 1
fi
# shellcheck disable=SC1091
source "$venv/bin/activate"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (($$ % 90)) + 110 ))}"
# Quicker initial discovery (config/fastdds.xml), unless the caller chose a profile.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && \
    [ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" = rmw_fastrtps_cpp ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$repo/config/fastdds.xml"
fi
# The real ros2 and mcap CLIs, where the workplace provides them beside the repo
# (CI does): installed once into .ros-clients/, put on PATH for the tests that use
# them; elsewhere those tests skip and say why.
clients="${DOB_SERVO_ROS_CLIENTS:-$repo/../shared/tools/ros-clients}"
if [ -x "$clients/install.sh" ]; then
  if [ ! -x "$repo/.ros-clients/bin/ros2" ] || [ ! -e "$repo/.ros-clients/env.sh" ]; then
    echo "test.sh: installing the ros2 and mcap CLIs from $clients into .ros-clients/" >&2
    bash "$clients/install.sh" "$repo/.ros-clients" >&2 \
      || echo "test.sh: could not install the ros2/mcap CLIs; the tests that need them skip" >&2
  fi
  # shellcheck disable=SC1091
  [ -e "$repo/.ros-clients/env.sh" ] && source "$repo/.ros-clients/env.sh"
fi
cd "$repo"
exec python -m pytest -p no:cacheprovider "$@"
