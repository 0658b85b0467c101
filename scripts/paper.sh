#!/usr/bin/env bash
# The main job: the paper's three experiments, each with PID and PID+DOB, run over
# ROS 2 with the real nodes (lockstep), recorded as MCAP bags, then the report.
#   scripts/paper.sh [--overwrite] [--composed] [--lenient] [--namespace NS] [--params-file FILE]... [OUT]   (default OUT: runs/paper)
# Lays out OUT/<experiment>/<pid|pid_dob>/ (bag directories) and OUT/report.md.
# An OUT that is not empty is refused (exit 2) unless --overwrite, which replaces
# the files the runs and the report write and keeps every other file in OUT.
# --params-file FILE (repeatable) is passed to every run (scripts/run_experiment.sh -h):
# its values override the package's; the report predicts from what each run recorded.
# --composed runs each experiment's loop as one `servo` process (scripts/run_experiment.sh -h).
# --lenient: a name no node knows in a params file is a warning, not exit 2.
# --namespace NS runs every experiment in namespace /NS (scripts/run_experiment.sh -h).
# Exit codes as run_experiment.sh's; 5 after the report when a run reported a fault.
# Without ROS_DOMAIN_ID it picks one free domain for all its runs (scripts/domain.sh).
set -euo pipefail
overwrite=()
composed=()
lenient=()
namespace=()
user_params=()
positional=()
usage() { echo "usage: $0 [--overwrite] [--composed] [--lenient] [--namespace NS] [--params-file FILE]... [OUT]" >&2; exit 2; }
while [ $# -gt 0 ]; do
  arg=$1; shift
  case "$arg" in
    --overwrite) overwrite=(--overwrite) ;;
    --composed) composed=(--composed) ;;
    --lenient) lenient=(--lenient) ;;
    --namespace)
      [ $# -gt 0 ] || { echo "paper.sh: --namespace needs a name" >&2; usage; }
      namespace=(--namespace "$1"); shift ;;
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
out_existed=0
[ -e "$out" ] && out_existed=1
mkdir -p "$out"
# ^C (SIGINT to the terminal's foreground process group) or SIGINT/SIGTERM to this
# script: the run under way is asked to stop (SIGTERM: it stops every node it started
# and finalises its bag), waited for, and no further run or report starts.
run_pid=""
on_stop_signal() {  # on_stop_signal SIGNAL CODE
  trap '' INT TERM
  echo "paper.sh: $1, stopping the run under way" >&2
  if [ -n "$run_pid" ]; then
    kill -TERM "$run_pid" 2>/dev/null || true
    wait "$run_pid" 2>/dev/null || true
  fi
  echo "paper.sh: stopped by $1; no report written" >&2
  exit "$2"
}
trap 'on_stop_signal SIGINT 130' INT
trap 'on_stop_signal SIGTERM 143' TERM
faulty=()
total=$(( ${#experiments[@]} * ${#controllers[@]} ))
n=0
start=$SECONDS
for experiment in "${experiments[@]}"; do
  for controller in "${controllers[@]}"; do
    n=$((n + 1))
    echo "paper.sh: [$n/$total] $experiment / $controller ..."
    mkdir -p "$out/$experiment"
    # In the background, so that this script's traps run while it waits; the indenting
    # filter ignores ^C and ends with the run's output.
    bash "$repo/scripts/run_experiment.sh" ${overwrite[@]+"${overwrite[@]}"} \
      ${composed[@]+"${composed[@]}"} ${lenient[@]+"${lenient[@]}"} \
      ${namespace[@]+"${namespace[@]}"} \
      ${user_params[@]+"${user_params[@]}"} "$experiment" \
      "$controller" "$out/$experiment/$controller" lockstep \
      > >(trap '' INT TERM; exec sed 's/^/    /') &
    run_pid=$!
    set +e; wait "$run_pid"; rc=$?; set -e
    run_pid=""
    # A run with a fault (exit 5) goes into the report, which says so; any other
    # failure stops here.
    if [ "$rc" -eq 5 ]; then
      faulty+=("$experiment/$controller: $(grep -m1 -E '^\[[a-z_]+\] fault at t=' \
        "$out/$experiment/$controller.log" || true)")
    elif [ "$rc" -ne 0 ]; then
      # Refused before any run: the empty directories made here go too.
      [ "$n" -gt 1 ] || rmdir -- "$out/$experiment" 2>/dev/null || true
      [ "$n" -gt 1 ] || [ "$out_existed" -eq 1 ] || rmdir -- "$out" 2>/dev/null || true
      exit "$rc"
    fi
  done
done
echo "paper.sh: $total runs in $((SECONDS - start)) s; writing the report"
"$venv/bin/report" --paper "$out" --out "$out" ${overwrite[@]+"${overwrite[@]}"}
if [ ${#faulty[@]} -gt 0 ]; then
  printf 'paper.sh: fault in %s\n' "${faulty[@]}" >&2
  echo "paper.sh: fault (exit 5): ${#faulty[@]} of $total runs reported a fault, first ${faulty[0]}" >&2
  exit 5
fi
