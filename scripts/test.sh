#!/usr/bin/env bash
# Run the whole test suite (linters, numeric core, nodes over real DDS, bags,
# report) inside the project's .venv: every tier. Extra arguments go to pytest;
# the tiers (markers, pytest.ini): -m "not ros" (no DDS),
# -m "not stress" (no CPU hogs, netns, SIGKILL/restart or long runs).
# Two pytest sessions: the tests without DDS side by side on every CPU
# (pytest-xdist, whole files per worker), then the ROS tests one at a time, as their
# timing is part of what they test. A -m expression narrows both; -n N sets the
# workers of the first only.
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
marker=''
workers='auto'
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    -m) marker="${2:?test.sh: -m needs an expression}"; shift 2 ;;
    -m=*) marker="${1#-m=}"; shift ;;
    -m*) marker="${1#-m}"; shift ;;
    -n|--numprocesses) workers="${2:?test.sh: -n needs a number}"; shift 2 ;;
    --numprocesses=*) workers="${1#--numprocesses=}"; shift ;;
    -n*) workers="${1#-n}"; shift ;;
    *) args+=("$1"); shift ;;
  esac
done
tier() { if [ -n "$marker" ]; then echo "($1) and ($marker)"; else echo "$1"; fi; }
parallel=(-n "$workers" --dist loadfile)
if ! python -c 'import xdist' 2>/dev/null; then
  echo "test.sh: pytest-xdist is missing (run scripts/setup.sh): one worker" >&2
  parallel=()
fi
status=()
for session in 'not ros' 'ros'; do
  spread=()
  [ "$session" = 'not ros' ] && spread=(${parallel[@]+"${parallel[@]}"})
  code=0
  python -m pytest -p no:cacheprovider ${spread[@]+"${spread[@]}"} -m "$(tier "$session")" \
    ${args[@]+"${args[@]}"} || code=$?
  status+=("$code")
done
# pytest's 5 is "no test selected": fine for one session, not for both.
for code in "${status[@]}"; do
  if [ "$code" != 0 ] && [ "$code" != 5 ]; then exit "$code"; fi
done
[ "${status[0]}" = 5 ] && [ "${status[1]}" = 5 ] && exit 5
exit 0
