#!/usr/bin/env bash
# Run one realtime experiment across two network namespaces, as across two hosts:
#   scripts/netns_loop.sh [--delay-ms X] [--link veth|tun] [--overwrite] [--params-file FILE]... EXPERIMENT pid|pid_dob OUT
# The plant, reference, disturbance and recorder run in one namespace, the controller in
# the other; a veth pair joins them (10.231.0.1/24 and 10.231.0.2/24), and DDS finds its
# peers over it (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, multicast on the veth). The
# controller talks UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS): no shared-memory path
# (/dev/shm is shared) can bypass the veth.
# --delay-ms X: `tc qdisc ... netem delay Xms` on both ends of the veth, X ms one way,
# 2X ms round trip (joint state out, command back). Needs sch_netem in the kernel (exit 2
# if missing). --link tun (kernels without sch_netem): two tun devices instead of the
# veth, and scripts/tun_delay.py copies the packets between them, each X ms late (user
# space, SCHED_FIFO 75).
# The sources run at SCHED_FIFO 50 (DOB_SERVO_SOURCE_PRIORITY; 0: ordinary): across the
# namespaces the loop's realtime threads and the tun delay line starve them otherwise.
# Mode realtime, dob.input applied (scripts/run_experiment.sh does the run inside the
# namespaces). Writes the bag OUT, OUT.log (the nodes' output), OUT.stats.json (the
# plant's timing and command-age statistics) and OUT.netns.json (delay, link packet
# counters, the tun delay line's lateness).
# Needs root and `ip netns` (exit 2 otherwise). Touches only the link and the two
# namespaces it creates (names with this script's PID), and removes them on any exit.
set -euo pipefail

usage() {
  echo "usage: $0 [--delay-ms X] [--link veth|tun] [--overwrite] [--params-file FILE]... EXPERIMENT pid|pid_dob OUT" >&2
  exit 2
}
delay_ms=0
link=veth
passed=()
while [ $# -gt 0 ]; do
  arg=$1; shift
  case "$arg" in
    --delay-ms) [ $# -gt 0 ] || usage; delay_ms=$1; shift ;;
    --delay-ms=*) delay_ms=${arg#--delay-ms=} ;;
    --link) [ $# -gt 0 ] || usage; link=$1; shift ;;
    --link=*) link=${arg#--link=} ;;
    -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
    --params-file) [ $# -gt 0 ] || usage; passed+=("$arg" "$1"); shift ;;
    *) passed+=("$arg") ;;
  esac
done
[[ "$delay_ms" =~ ^[0-9]+([.][0-9]+)?$ ]] || {
  echo "netns_loop.sh: --delay-ms must be a number of milliseconds >= 0, got '$delay_ms'" >&2; exit 2; }
case "$link" in veth|tun) ;; *) echo "netns_loop.sh: --link must be veth or tun, got '$link'" >&2; exit 2;; esac
[ "$(id -u)" -eq 0 ] || { echo "netns_loop.sh: needs root (network namespaces, veth, tc); run it as root" >&2; exit 2; }
command -v ip >/dev/null && ip netns list >/dev/null 2>&1 || {
  echo "netns_loop.sh: 'ip netns' is not available (iproute2 with network namespace support needed)" >&2; exit 2; }
zero_delay=$(awk -v d="$delay_ms" 'BEGIN { print (d == 0) ? 1 : 0 }')
if [ "$zero_delay" -eq 0 ] && [ "$link" = veth ]; then
  command -v tc >/dev/null || { echo "netns_loop.sh: --delay-ms $delay_ms needs tc (iproute2)" >&2; exit 2; }
fi
out=
for arg in ${passed[@]+"${passed[@]}"}; do out=$arg; done  # OUT is the last argument
out="${out%"${out##*[!/]}"}"
[ "${#passed[@]}" -ge 3 ] && [ -n "$out" ] || usage
overwrite=0
for arg in "${passed[@]}"; do [ "$arg" = --overwrite ] && overwrite=1; done
stats="$out.stats.json" report="$out.netns.json" wire_stats="$out.tun_delay.json"
for file in "$stats" "$report" "$wire_stats"; do
  if [ -e "$file" ] && [ "$overwrite" -eq 0 ]; then
    echo "netns_loop.sh: $file exists, will not overwrite it (--overwrite replaces it)" >&2; exit 2
  fi
done
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

plant_ns="dob_plant_$$" controller_ns="dob_ctrl_$$"
plant_veth="dobp$$" controller_veth="dobc$$"  # at most 15 characters
plant_ip=10.231.0.1 controller_ip=10.231.0.2
wire_pid=
stop_wire() {  # the tun relay: SIGTERM, it writes its statistics and exits
  [ -n "$wire_pid" ] || return 0
  kill -TERM "$wire_pid" 2>/dev/null || true
  wait "$wire_pid" 2>/dev/null || true
  wire_pid=
}
cleanup() {  # deleting a namespace deletes its end of the veth, and so the pair
  stop_wire
  ip netns del "$plant_ns" 2>/dev/null || true
  ip netns del "$controller_ns" 2>/dev/null || true
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
ip netns add "$plant_ns"
ip netns add "$controller_ns"
if [ "$link" = veth ]; then
  ip link add "$plant_veth" netns "$plant_ns" type veth peer name "$controller_veth" netns "$controller_ns"
else
  wire_ready="$out.tun_delay.ready"
  rm -f "$wire_ready"
  "${DOB_SERVO_VENV:-$repo/.venv}/bin/python" "$repo/scripts/tun_delay.py" --delay-ms "$delay_ms" \
    --ready "$wire_ready" --stats "$wire_stats" \
    "$plant_ns" "$plant_veth" "$controller_ns" "$controller_veth" &
  wire_pid=$!
  for _ in $(seq 200); do [ -f "$wire_ready" ] && break; kill -0 "$wire_pid" || break; sleep 0.05; done
  [ -f "$wire_ready" ] || { echo "netns_loop.sh: scripts/tun_delay.py did not start" >&2; exit 1; }
  rm -f "$wire_ready"
fi
for end in "$plant_ns $plant_veth $plant_ip" "$controller_ns $controller_veth $controller_ip"; do
  read -r ns dev address <<<"$end"
  ip -n "$ns" link set lo up
  ip -n "$ns" addr add "$address/24" dev "$dev"
  ip -n "$ns" link set "$dev" multicast on up
  ip -n "$ns" route add 224.0.0.0/4 dev "$dev"  # DDS discovery multicast goes over the veth
  if [ "$zero_delay" -eq 0 ] && [ "$link" = veth ]; then
    ip netns exec "$ns" tc qdisc add dev "$dev" root netem delay "${delay_ms}ms" 2>/dev/null || {
      echo "netns_loop.sh: tc netem is not available here (kernel without sch_netem," \
        "CONFIG_NET_SCH_NETEM): cannot add ${delay_ms} ms of delay; --link tun delays" \
        "in user space instead" >&2
      exit 2; }
  fi
done

counters() {  # counters NS DEV: "tx_packets rx_packets" of DEV
  ip netns exec "$1" cat "/sys/class/net/$2/statistics/tx_packets" \
    "/sys/class/net/$2/statistics/rx_packets" | tr '\n' ' '
}
echo "netns_loop.sh: plant side $plant_ns ($plant_ip), controller $controller_ns" \
  "($controller_ip), $link, delay ${delay_ms} ms each way"
set +e
ip netns exec "$plant_ns" env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
  DOB_SERVO_DISCOVERY_RANGE=SUBNET \
  DOB_SERVO_SOURCE_PRIORITY="${DOB_SERVO_SOURCE_PRIORITY:-50}" \
  DOB_SERVO_CONTROLLER_PREFIX="ip netns exec $controller_ns env FASTDDS_BUILTIN_TRANSPORTS=UDPv4" \
  DOB_SERVO_PLANT_ARGS="${DOB_SERVO_PLANT_ARGS:-} -p stats_file:=$stats" \
  bash "$repo/scripts/run_experiment.sh" "${passed[@]}" realtime
rc=$?
set -e
read -r tx rx <<<"$(counters "$plant_ns" "$plant_veth")"
stop_wire
wire=null
if [ -f "$wire_stats" ]; then wire=$(cat "$wire_stats"); rm -f "$wire_stats"; fi
cat >"$report" <<EOF
{
  "delay_ms_one_way": $delay_ms,
  "link": "$link",
  "tun_delay": $wire,
  "plant_namespace": "$plant_ns",
  "controller_namespace": "$controller_ns",
  "plant_link_tx_packets": $tx,
  "plant_link_rx_packets": $rx,
  "run_experiment_exit_code": $rc
}
EOF
echo "netns_loop.sh: $link packets plant->controller $tx, controller->plant $rx; $report"
if [ "$rc" -eq 0 ] && [ -f "$stats" ]; then
  "${DOB_SERVO_VENV:-$repo/.venv}/bin/python" -c '
import json, sys
s = json.load(open(sys.argv[1]))
print("netns_loop.sh: command age p50 %s, p99 %s periods; %s steps" % (
    s.get("command_age_p50_periods"), s.get("command_age_p99_periods"), s.get("steps")))
' "$stats"
fi
if [ "$rc" -eq 5 ]; then  # the run's fault line last, as run_experiment.sh ends
  echo "netns_loop.sh: fault (exit 5): $(grep -m1 -E '^\[[a-z_]+\] fault at t=' "$out.log")" >&2
fi
exit "$rc"
