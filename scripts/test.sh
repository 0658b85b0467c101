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
cd "$repo"
exec python -m pytest -p no:cacheprovider "$@"
