#!/usr/bin/env bash
# The main job: the paper's three experiments, each with PID and PID+DOB, run over
# ROS 2 with the real nodes (lockstep), recorded as MCAP bags, then the report.
#   scripts/paper.sh [OUT]        (default OUT: runs/paper)
# Lays out OUT/<experiment>/<pid|pid_dob>/ (bag directories) and OUT/report.md.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$repo/runs/paper}"
venv="${DOB_SERVO_VENV:-$repo/.venv}"
[ -x "$venv/bin/python" ] || { echo "paper.sh: no $venv; run scripts/setup.sh first" >&2; exit 1; }
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 80) + 20 ))}"
experiments=(step_disturbance sine_disturbance sine_tracking)
controllers=(pid pid_dob)
mkdir -p "$out"
total=$(( ${#experiments[@]} * ${#controllers[@]} ))
n=0
start=$SECONDS
for experiment in "${experiments[@]}"; do
  for controller in "${controllers[@]}"; do
    n=$((n + 1))
    echo "paper.sh: [$n/$total] $experiment / $controller ..."
    mkdir -p "$out/$experiment"
    bash "$repo/scripts/run_experiment.sh" "$experiment" "$controller" \
      "$out/$experiment/$controller" lockstep | sed 's/^/    /'
  done
done
echo "paper.sh: $total runs in $((SECONDS - start)) s; writing the report"
"$venv/bin/report" --paper "$out" --out "$out"
