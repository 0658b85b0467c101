#!/usr/bin/env bash
# Run the whole test suite (linters, numeric core, nodes over real DDS, bags,
# report) inside the project's .venv. Extra arguments go to pytest.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DOB_SERVO_VENV:-$repo/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  echo "test.sh: no $venv; run scripts/setup.sh first" >&2
  exit 1
fi
# shellcheck disable=SC1091
source "$venv/bin/activate"
# shellcheck source=scripts/ros_env.sh disable=SC1091
source "$repo/scripts/ros_env.sh"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (($$ % 90)) + 110 ))}"
cd "$repo"
exec python -m pytest -p no:cacheprovider "$@"
