#!/usr/bin/env bash
# Run one experiment over ROS 2 with the real nodes, no launch file:
#   scripts/run_experiment.sh [--overwrite] [--composed] [--lenient] [--namespace NS] [--params-file FILE]... EXPERIMENT CONTROLLER OUT [MODE]
# EXPERIMENT: step_disturbance | sine_disturbance | sine_tracking (config/experiments/)
# CONTROLLER: pid | pid_dob;  MODE: lockstep (default) | realtime
# OUT becomes a rosbag2 (MCAP) bag directory of the run, plus OUT.log with the nodes' output
# (a trailing slash on OUT is dropped: the log goes beside the bag).
# An OUT that is not empty, or an existing OUT.log, is refused (exit 2) unless --overwrite;
# --overwrite replaces only the bag's metadata.yaml and *.mcap (the recorder's
# overwrite) and OUT.log, every other file in OUT stays.
# --composed: run plant, controller, reference and disturbance as one `servo` process
# (four nodes, their control path by direct calls, every topic still on DDS); the recorder
# stays a process of its own. Lockstep gives the same samples, faster.
# --namespace NS: every node of the run, the recorder included, in namespace /NS, and so
# every topic (/NS/joint_states, /NS/servo/...; the lockstep clock /NS/clock): several
# axes run side by side in one domain. The params files' /**/NODE sections match there.
# --params-file FILE (repeatable): your own ROS 2 params file, given to every node after
# the package's config/paper.yaml, controllers/CONTROLLER.yaml and experiments/EXPERIMENT.yaml,
# so its values override theirs (node-sectioned: /plant, /controller, /reference,
# /disturbance, /recorder or /**; later files override earlier ones). The recorder stores
# the parameters every node ran with in the bag, and the report predicts from them.
# The params files are checked before anything starts or is written: malformed YAML, a
# value of the wrong type, or a name no node knows is refused (exit 2, naming it);
# --lenient makes unknown names a warning in OUT.log instead. A node that stops at
# start-up has its own error lines printed, and a run refused before its first step
# leaves no OUT or OUT.log behind (files that were there before stay).
# Exit codes: docs/DESIGN.md "Exit codes (scripts)": 0, 1 a node failed, 2 refused,
# 5 a node reported a fault (last line: fault, node, time), 130/143 stopped by a signal.
# Without ROS_DOMAIN_ID it picks a domain no other live run uses (scripts/domain.sh:
# a lock per domain, DOB_SERVO_DOMAINS=20-99) and says which.
set -euo pipefail
# Each background node runs in a process group of its own (set -m around its start), so
# a signal to it reaches all of it; the script's own foreground commands stay in the
# script's group, the terminal's foreground one, so that ^C reaches the script itself.

usage() {
  echo "usage: $0 [--overwrite] [--composed] [--lenient] [--namespace NS] [--params-file FILE]... EXPERIMENT pid|pid_dob OUT [lockstep|realtime]" >&2
  exit 2
}
overwrite=0
composed=0
lenient=0
namespace=""
positional=()
user_params=()
while [ $# -gt 0 ]; do
  arg=$1; shift
  case "$arg" in
    --overwrite) overwrite=1 ;;
    --composed) composed=1 ;;
    --lenient) lenient=1 ;;
    --namespace|--namespace=*)
      if [ "$arg" = --namespace ]; then
        [ $# -gt 0 ] || { echo "run_experiment.sh: --namespace needs a name" >&2; usage; }
        namespace=$1; shift
      else
        namespace=${arg#--namespace=}
      fi
      namespace="/${namespace#/}"
      [[ "$namespace" =~ ^(/[A-Za-z_][A-Za-z0-9_]*)+$ ]] || {
        echo "run_experiment.sh: namespace '$namespace' is not a ROS namespace (letters, digits, _ and /, no leading digit)" >&2; exit 2; } ;;
    --params-file|--params-file=*)
      if [ "$arg" = --params-file ]; then
        [ $# -gt 0 ] || { echo "run_experiment.sh: --params-file needs a FILE" >&2; usage; }
        file=$1; shift
      else
        file=${arg#--params-file=}
      fi
      [ -f "$file" ] && [ -r "$file" ] || {
        echo "run_experiment.sh: params file '$file' is not a readable file" >&2; exit 2; }
      user_params+=(--params-file "$(cd "$(dirname -- "$file")" && pwd)/$(basename -- "$file")") ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    -*) echo "run_experiment.sh: unknown option '$arg'" >&2; usage ;;
    *) positional+=("$arg") ;;
  esac
done
set -- ${positional[@]+"${positional[@]}"}
[ $# -ge 3 ] && [ $# -le 4 ] || usage
experiment=$1 controller=$2 out=$3 mode=${4:-lockstep}
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${DOB_SERVO_VENV:-$repo/.venv}"
config="$repo/config"
case "$controller" in pid|pid_dob) ;; *) echo "run_experiment.sh: unknown controller '$controller' (pid or pid_dob)" >&2; exit 2;; esac
case "$mode" in lockstep|realtime) ;; *) echo "run_experiment.sh: unknown mode '$mode' (lockstep or realtime)" >&2; exit 2;; esac
[ -f "$config/experiments/$experiment.yaml" ] || {
  echo "run_experiment.sh: unknown experiment '$experiment' (have: $(cd "$config/experiments" && ls ./*.yaml | sed 's|./||; s|.yaml||' | tr '\n' ' '))" >&2; exit 2; }

# Nothing is deleted or overwritten unless asked: these checks come before any node starts.
out="${out%"${out##*[!/]}"}"  # drop trailing slashes
case "$(basename -- "${out:-/}")" in
  /|.|..) echo "run_experiment.sh: OUT '$3' must name a bag directory to create" >&2; exit 2;;
esac
log="$out.log"
ready="$out.ready"
recording=0
[ -x "$venv/bin/recorder" ] && [ "${DOB_SERVO_RECORD:-1}" = 1 ] && recording=1
if [ "$recording" -eq 1 ] && { [ -e "$out" ] || [ -L "$out" ]; }; then
  [ -d "$out" ] || { echo "run_experiment.sh: $out exists and is not a directory, will not replace it" >&2; exit 2; }
  if [ "$overwrite" -eq 0 ] && [ -n "$(ls -A -- "$out")" ]; then
    echo "run_experiment.sh: $out exists and is not empty, will not overwrite it (--overwrite replaces its metadata.yaml and *.mcap, and keeps the rest)" >&2
    exit 2
  fi
fi
if [ -d "$log" ]; then echo "run_experiment.sh: $log is a directory, will not replace it" >&2; exit 2; fi
if [ -e "$log" ] && [ "$overwrite" -eq 0 ]; then
  echo "run_experiment.sh: $log exists, will not overwrite it (--overwrite replaces it)" >&2; exit 2
fi
[ -x "$venv/bin/plant" ] || { echo "run_experiment.sh: no $venv; run scripts/setup.sh first" >&2; exit 1; }

# shellcheck disable=SC1091
source "$venv/bin/activate"
# DOB_SERVO_DISCOVERY_RANGE: SUBNET when the nodes are on different hosts or network
# namespaces (scripts/netns_loop.sh); this host's nodes only by default.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${DOB_SERVO_DISCOVERY_RANGE:-LOCALHOST}"
# shellcheck source=scripts/domain.sh
source "$repo/scripts/domain.sh"
claim_domain run_experiment.sh  # a domain no other live run uses (ROS_DOMAIN_ID if set)
export PYTHONUNBUFFERED=1
# Quicker initial discovery (config/fastdds.xml), unless the caller chose a profile.
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && \
    [ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" = rmw_fastrtps_cpp ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$config/fastdds.xml"
fi
params=(--params-file "$config/paper.yaml" --params-file "$config/controllers/$controller.yaml"
        --params-file "$config/experiments/$experiment.yaml"
        ${user_params[@]+"${user_params[@]}"})
# Every node in the run's namespace; ROS's time source reads /clock, so it moves too.
ns_args=()
[ -n "$namespace" ] && ns_args=(-r "__ns:=$namespace" -r "/clock:=$namespace/clock")
# Unknown names stop every node (exit 2) unless --lenient; the files are checked here
# first, before anything is written, with the nodes' own checks (dob_servo.runtime.node).
[ "$lenient" -eq 1 ] || export DOB_SERVO_STRICT=1
"$venv/bin/python" - "$lenient" "${params[@]}" <<'EOF' || exit 2
import sys

from dob_servo.core.config import load_params_file
from dob_servo.core.errors import DobServoError
from dob_servo.runtime.node import params_file_type_errors, params_file_warnings

lenient, args = sys.argv[1] == '1', sys.argv[1:]
nodes = ('plant', 'controller', 'reference', 'disturbance', 'recorder')
errors = []
for path in args[2::2]:
    try:
        load_params_file(path)
    except DobServoError as error:
        errors.append(str(error))
errors += params_file_type_errors(args, nodes)
if not lenient:
    errors += [f'{text} (--lenient: a warning)' for text in params_file_warnings(args, nodes)]
for error in errors:
    print(f'run_experiment.sh: error: params file: {error}', file=sys.stderr)
sys.exit(2 if errors else 0)
EOF
# A run refused before its first step removes what it created (never what was there).
out_existed=0 out_had_bag=0 log_existed=0
{ [ -e "$out" ] || [ -L "$out" ]; } && out_existed=1
{ [ -e "$out/metadata.yaml" ] || compgen -G "$out/*.mcap" >/dev/null; } && out_had_bag=1
[ -e "$log" ] && log_existed=1
mkdir -p "$(dirname "$out")"
: >"$log"
pids=()
names=()
start() {  # start NAME EXE ARGS...: a node in the background, output to the log
  local name=$1; shift
  set -m; "$@" >>"$log" 2>&1 & set +m
  pids+=("$!"); names+=("$name")
  echo "run_experiment.sh: started $name, pid $!" >>"$log"
}
plant_pid=""
stop_all() {  # SIGTERM: the nodes end cleanly on it, and unlike SIGINT it raises no
  local pid    # KeyboardInterrupt traceback in a node that is still importing
  for pid in ${plant_pid:+"$plant_pid"} "${pids[@]}"; do kill -TERM -- "-$pid" 2>/dev/null || true; done
}
trap 'stop_all' EXIT
recover_hint() {  # the recorder died: its bag has no summary, but its closed chunks are on disk
  echo "run_experiment.sh: the recorder died, $out is not finalised; recover what it wrote" \
    "(beside it, in $out.recovered) with: dob-servo bag recover $(printf '%q' "$out")" >&2
}
stop_pid() {  # stop_pid PID NAME: SIGTERM, wait up to 30 s, then SIGKILL; sets rc
  local pid=$1 waited=0
  kill -TERM -- "-$pid" 2>/dev/null || true
  while kill -0 "$pid" 2>/dev/null && [ "$waited" -lt 600 ]; do
    sleep 0.05; waited=$((waited + 1))
  done
  if kill -0 "$pid" 2>/dev/null; then
    echo "run_experiment.sh: node $2 did not stop within 30 s of SIGTERM; killed" >&2
    kill -KILL -- "-$pid" 2>/dev/null || true
  fi
  set +e; wait "$pid"; rc=$?; set -e
}
stop_one() { stop_pid "${pids[$1]}" "${names[$1]}"; }  # stop_one INDEX
# ^C (SIGINT to the terminal's foreground process group: this script alone, as every
# node runs in a process group of its own) or SIGINT/SIGTERM to this script: stop the
# plant first, then the other nodes, the recorder last (it finalises its bag), each
# waited for; exit 130 (SIGINT) or 143 (SIGTERM).
on_stop_signal() {  # on_stop_signal SIGNAL CODE
  local i
  trap '' INT TERM
  trap - EXIT
  echo "run_experiment.sh: $1, stopping every node" >&2
  if [ -n "$plant_pid" ]; then stop_pid "$plant_pid" plant; fi
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do stop_one "$i"; done
  if [ "$recording" -eq 1 ] && [ -f "$out/metadata.yaml" ]; then
    echo "run_experiment.sh: stopped by $1; bag $out finalised" >&2
  elif [ "$recording" -eq 1 ] && compgen -G "$out/*.mcap" >/dev/null; then
    recover_hint
  else
    echo "run_experiment.sh: stopped by $1" >&2
  fi
  exit "$2"
}
trap 'on_stop_signal SIGINT 130' INT
trap 'on_stop_signal SIGTERM 143' TERM

# The plant starts once every link to the recorder is matched: the recorder sees
# the publishers of the three other nodes (ready file), the plant sees the
# recorder and the other nodes on each of its own topics (/joint_states: the
# controller; /clock: the use_sim_time clocks of controller, reference and
# disturbance, which step the sources, and the recorder's clock and recording).
js_subscribers=1 clock_subscribers=3 state_subscribers=0
rm -f "$ready"  # a stale one of a killed run
if [ "$recording" -eq 1 ]; then
  recorder_args=()
  [ "$overwrite" -eq 1 ] && recorder_args=(-p overwrite:=true)
  start recorder "$venv/bin/recorder" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} -p "output:=$out" \
    -p use_sim_time:=true -p "ready_file:=$ready" -p ready_publishers:=4 \
    ${recorder_args[@]+"${recorder_args[@]}"}
  js_subscribers=2 clock_subscribers=5 state_subscribers=1
fi
# In realtime the controller's executor thread goes SCHED_FIFO 60 (below the
# plant's threads; dob_servo.runtime.realtime.REALTIME_CONTROLLER_PRIORITY) once the loop
# runs: the commands' age p99 was 4-8 periods, against 94-255 at ordinary priority.
# In realtime the DOB estimates from the input the plant applied (joint state effort[0]):
# commands arrive late or are held there, and the paper's structure (dob.input
# commanded, the lockstep default) diverges from two steps of delay (docs/DELAY.md).
node_errors() {  # node_errors NAME: the node's own last error lines in the log
  grep -E "^\[$1\] (error|warning)|^\[(ERROR|FATAL)\] \[[0-9.]+\] \[$1\]|^Traceback|^[A-Za-z_.]+(Error|Exception): " \
    "$log" | tail -n 5 | sed 's/^/    /' >&2 || true
}
refused_at_start_up() {  # refused_at_start_up INDEX: a node stopped before the first step
  local i=$1 j code
  set +e; wait "${pids[$i]}"; code=$?; set -e
  echo "run_experiment.sh: node ${names[$i]} stopped at start-up (exit $code):" >&2
  node_errors "${names[$i]}"
  for ((j = ${#pids[@]} - 1; j >= 0; j--)); do [ "$j" -eq "$i" ] || stop_one "$j"; done
  trap - EXIT
  # No step ran: remove what this run created (the recorder's empty bag, the log).
  if [ "$out_had_bag" -eq 0 ] && [ -d "$out" ]; then
    rm -f -- "$out/metadata.yaml" "$out"/*.mcap
    [ "$out_existed" -eq 1 ] || rmdir -- "$out" 2>/dev/null || true
  fi
  [ "$log_existed" -eq 1 ] || rm -f -- "$log"
  rm -f -- "$ready"
  [ "$code" -eq 2 ] && exit 2
  exit 1
}
wait_for_recorder() {  # the recorder has seen the publishers of the other nodes (ready file)
  if [ "$recording" -eq 1 ]; then
    for _ in $(seq 600); do
      [ -f "$ready" ] && break
      for i in "${!pids[@]}"; do
        kill -0 "${pids[$i]}" 2>/dev/null || refused_at_start_up "$i"
      done
      sleep 0.05
    done
    [ -f "$ready" ] || { echo "run_experiment.sh: the recorder did not see the nodes within 30 s (see $log)" >&2; exit 1; }
    rm -f "$ready"
  fi
}
# The controller follows the plant's mode: in realtime it answers the newest joint state
# (keep-last 1) and skips, and counts, those it could not answer in time.
controller_args=(-p "mode:=$mode")
[ "$mode" = realtime ] && controller_args+=(-p realtime_priority:=60 -p dob.input:=applied)
plant_args=(-p "mode:=$mode" -p "wait_for_subscribers:=$js_subscribers"
            -p "wait_for_clock_subscribers:=$clock_subscribers"
            -p "wait_for_state_subscribers:=$state_subscribers")
# Composed: the plant also waits for the recorder on the other nodes' outputs, and the
# realtime sources send their first steps once it has matched them (local reader + 1).
[ "$composed" -eq 1 ] && plant_args+=(-p "wait_for_output_subscribers:=$recording"
                                     -p "wait_for_readers:=$((1 + recording))")
if [ "$composed" -eq 1 ]; then
  # One process: the plant in it starts once the recorder has matched its topics.
  # shellcheck disable=SC2086  # DOB_SERVO_PLANT_ARGS: words, as for the plant below
  set -m
  "$venv/bin/servo" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} ${controller_args[@]+"${controller_args[@]}"} \
    "${plant_args[@]}" ${DOB_SERVO_PLANT_ARGS:-} >>"$log" 2>&1 &
  set +m
  plant_pid=$!
  echo "run_experiment.sh: started servo, pid $plant_pid" >>"$log"
  pids+=("$plant_pid"); names+=(servo)
  wait_for_recorder
  unset 'pids[-1]' 'names[-1]'
else
  # DOB_SERVO_CONTROLLER_PREFIX: words put before the controller's command, such as
  # "ip netns exec NS" (scripts/netns_loop.sh runs it in another network namespace).
  read -r -a controller_prefix <<<"${DOB_SERVO_CONTROLLER_PREFIX:-}"
  start controller ${controller_prefix[@]+"${controller_prefix[@]}"} "$venv/bin/controller" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} ${controller_args[@]+"${controller_args[@]}"}
  # The sources have a whole step to answer, the plant and the controller do not:
  # without a recorder, at a lower CPU priority they stay off the critical path
  # (~20 % more steps/s here). With one they would queue behind the busy recorder
  # (~15 % fewer), so then they keep the default priority.
  default_nice=19
  [ "$recording" -eq 1 ] && default_nice=0
  source_nice="${DOB_SERVO_SOURCE_NICE:-$default_nice}"
  source_sched=(nice -n "$source_nice")
  # Realtime: the sources must publish 1000 samples/s each. At SCHED_OTHER, the
  # SCHED_FIFO threads (plant, controller, a tun delay line) starved them on 2 CPUs: the
  # disturbance reached the plant up to 1 s late and its 1-Hz part fell from 3 V to ~1 V
  # (bench/bench_netem.py). DOB_SERVO_SOURCE_PRIORITY=50 runs them at SCHED_FIFO 50 (where
  # permitted), which keeps them on time there; it is off by default because beside two CPU
  # hogs the FIFO sources starved the recorder instead (it lost /joint_states).
  source_priority="${DOB_SERVO_SOURCE_PRIORITY:-0}"
  if [ "$mode" = realtime ] && [ "$source_priority" -gt 0 ] && chrt -f "$source_priority" true 2>/dev/null; then
    source_sched=(chrt -f "$source_priority")
  fi
  # Realtime: a source's writer is volatile, so it sends its first steps once its reader
  # (the controller, the plant) and the recorder have matched.
  source_args=(-p "mode:=$mode" -p "wait_for_readers:=$((1 + recording))")
  start reference "${source_sched[@]}" "$venv/bin/reference" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} "${source_args[@]}"
  start disturbance "${source_sched[@]}" "$venv/bin/disturbance" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} "${source_args[@]}"
  wait_for_recorder
  # shellcheck disable=SC2086
  set -m
  "$venv/bin/plant" --ros-args "${params[@]}" ${ns_args[@]+"${ns_args[@]}"} "${plant_args[@]}" ${DOB_SERVO_PLANT_ARGS:-} \
    >>"$log" 2>&1 &
  set +m
  plant_pid=$!
  echo "run_experiment.sh: started plant, pid $plant_pid" >>"$log"
fi
form=""
[ "$composed" -eq 1 ] && form=", composed"
echo "run_experiment.sh: $experiment/$controller ($mode$form), domain $ROS_DOMAIN_ID, log $log"
set +e
wait "$plant_pid"
plant_rc=$?
set -e
failed=0
recorder_failed=0
for i in "${!pids[@]}"; do
  if ! kill -0 "${pids[$i]}" 2>/dev/null; then
    echo "run_experiment.sh: node ${names[$i]} died during the run (see $log)" >&2
    failed=1
    [ "${names[$i]}" = recorder ] && recorder_failed=1
  fi
done
# One node at a time: Fast DDS 2.14 can deadlock deleting a participant while a
# peer's participant leaves at the same moment (the nodes' teardown watchdog
# ends such a node after 10 s, but it need not happen at all).
# The recorder (started first) stops last.
for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
  stop_one "$i"
  # The recorder finalises its bag on SIGTERM (exit 0). It exits 1 with the bag finalised
  # when the middleware lost messages before it got them (a fault, its fault line names
  # them); any other end leaves the bag unfinalised.
  if [ "${names[$i]}" = recorder ] && [ "$rc" -ne 0 ]; then
    if [ -f "$out/metadata.yaml" ] && grep -q '^\[recorder\] fault at' "$log"; then
      continue
    elif [ ! -f "$out/metadata.yaml" ]; then
      recorder_failed=1
    fi
  fi
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 143 ]; then
    echo "run_experiment.sh: node ${names[$i]} exited with code $rc (see $log)" >&2
    failed=1
  fi
done
trap - EXIT
# A node that saw a fault that invalidates the run (a supervisor trip, an implausible
# state held, lost messages, the watchdog zeroing beyond its bound) printed
# "[node] fault at t=T s: WHAT" at its end (dob_servo.runtime.node): exit 5, the last
# line naming the first of them.
faults=$(grep -E '^\[[a-z_]+\] fault at t=' "$log" || true)
report_faults() {  # the fault lines, then the first one as the last line; exit 5
  local count first
  count=$(printf '%s\n' "$faults" | wc -l)
  first=$(printf '%s\n' "$faults" | head -n 1)
  printf '%s\n' "$faults" | sed 's/^/run_experiment.sh: /' >&2
  [ "$recording" -eq 1 ] && [ -f "$out/metadata.yaml" ] && echo "run_experiment.sh: bag $out (a faulty run)" >&2
  first=${first#\[}
  echo "run_experiment.sh: fault (exit 5): node ${first%%]*} ${first#*] fault }$(
    [ "$count" -gt 1 ] && echo " (and $((count - 1)) more above)")" >&2
  exit 5
}
[ "$recorder_failed" -eq 0 ] || { failed=1; recover_hint; }
if [ "$plant_rc" -ne 0 ]; then
  echo "run_experiment.sh: plant failed (code $plant_rc): $(grep -m1 'error' "$log" || tail -n 1 "$log")" >&2
  exit 1
fi
[ "$failed" -eq 0 ] || { [ -z "$faults" ] || printf '%s\n' "$faults" | sed 's/^/run_experiment.sh: /' >&2; exit 1; }
grep -m1 'done:' "$log" | sed 's/^/run_experiment.sh: /' || true
[ -z "$faults" ] || report_faults
[ "$recording" -eq 1 ] && echo "run_experiment.sh: bag $out"
exit 0
