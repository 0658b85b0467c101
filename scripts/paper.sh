#!/usr/bin/env bash
# The main job: the paper's three experiments, each with PID and PID+DOB, run over
# ROS 2 with the real nodes (lockstep), recorded as MCAP bags, then the report.
#   scripts/paper.sh [--overwrite] [--composed] [--params-file FILE]... [OUT]   (default OUT: runs/paper)
# Lays out OUT/<experiment>/<pid|pid_dob>/ (bag directories) and OUT/report.md.
# An OUT that is not empty is refused (exit 2) unless --overwrite, which replaces
# the files the runs and the report write and keeps every other file in OUT.
# --params-file FILE (repeatable) is passed to every run (scripts/run_experiment.sh -h):
# its values override the package's; the report predicts from what each run recorded.
# --composed runs each experiment's loop as one `servo` process (scripts/run_experiment.sh -h).
# Without ROS_DOMAIN_ID it picks one free domain for all its runs (scripts/domain.sh).
set -euo pipefail
overwrite=()
composed=()
user_params=()
positional=()
usage() { echo "usage: $0 [--overwrite] [--composed] [--params-file FILE]... [OUT]" >&2; exit 2; }
while [ $# -gt 0 ]; do
  arg=$1; shift
  case "$arg" in
    --overwrite) overwrite=(--overwrite) ;;
    --composed) composed=(--composed) ;;
    --params-file)
      [ $# -gt 0 ] || { echo "paper.sh: --params-file needs a FILE" >&2; usage; }
      [ -f "$1" ] && [ -r "$1" ] || { echo "paper.sh: params file '$1' is not a readable file" >&2; exit 2; }
      user_params+=(--params-file "$1"); shift ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    -*) echo "paper.sh: unknown option '$arg'" >&2; usage ;;
    *) positional+=("$arg") ;;
  esac
done
[ ${#positional[@]} -le 1 ] || usage
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${positional[0]:-$repo/runs/paper}"
out="${out%"${out##*[!/]}"}"  # drop trailing slashes
out="${out:-/}"
# Nothing is deleted or overwritten unless asked: checked before any run starts.
if [ -e "$out" ] || [ -L "$out" ]; then
  [ -d "$out" ] || { echo "paper.sh: $out exists and is not a directory, will not replace it" >&2; exit 2; }
  if [ ${#overwrite[@]} -eq 0 ] && [ -n "$(ls -A -- "$out")" ]; then
    echo "paper.sh: $out exists and is not empty, will not overwrite it (--overwrite replaces the runs' bags, logs and report, and keeps the rest)" >&2
    exit 2
  fi
fi
venv="${DOB_SERVO_VENV:-$repo/.venv}"
[ -x "$venv/bin/python" ] || { echo "paper.sh: no $venv; run scripts/setup.sh first" >&2; exit 1; }
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# One domain for every run, that no other live run uses (ROS_DOMAIN_ID if set).
# shellcheck source=scripts/domain.sh
source "$repo/scripts/domain.sh"
claim_domain paper.sh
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
    bash "$repo/scripts/run_experiment.sh" ${overwrite[@]+"${overwrite[@]}"} \
      ${composed[@]+"${composed[@]}"} \
      ${user_params[@]+"${user_params[@]}"} "$experiment" \
      "$controller" "$out/$experiment/$controller" lockstep | sed 's/^/    /'
  done
done
echo "paper.sh: $total runs in $((SECONDS - start)) s; writing the report"
"$venv/bin/report" --paper "$out" --out "$out" ${overwrite[@]+"${overwrite[@]}"}
