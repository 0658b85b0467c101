# Sourced by run_experiment.sh and paper.sh: one DDS domain per live run on this machine.
#   claim_domain PREFIX   (PREFIX starts the messages, e.g. "run_experiment.sh")
# Without ROS_DOMAIN_ID: takes the first domain of DOB_SERVO_DOMAINS (default 20-99)
# whose lock file ${XDG_RUNTIME_DIR:-/tmp}/dob_servo-domains/<id>.lock it can hold
# (flock, on a descriptor this shell and every node it starts keep open until they
# end), and exports it as ROS_DOMAIN_ID. With ROS_DOMAIN_ID set: takes that
# domain's lock if it can, and warns loudly if another dob_servo run holds it
# (the nodes then stop on the second writer, exit code 4). A caller that holds
# the lock already (paper.sh) passes it on in DOB_SERVO_DOMAIN_LOCK=<id>:<fd>.
# Exit 2 when every domain of the range is taken.

claim_domain() {
  local prefix=$1 dir="${XDG_RUNTIME_DIR:-/tmp}/dob_servo-domains"
  local range="${DOB_SERVO_DOMAINS:-20-99}" first last id fd held held_fd
  command -v flock >/dev/null || { echo "$prefix: warning: no flock; domain ${ROS_DOMAIN_ID:-0} unchecked" >&2; return 0; }
  mkdir -p "$dir"
  if [ -n "${ROS_DOMAIN_ID:-}" ]; then
    id=$ROS_DOMAIN_ID held=${DOB_SERVO_DOMAIN_LOCK:-}
    held_fd=${held#*:}
    if [ "${held%%:*}" = "$id" ] && [ -n "$held_fd" ] && \
        [ "$(readlink -f "/proc/$$/fd/$held_fd" 2>/dev/null)" = "$(readlink -f "$dir/$id.lock")" ]; then
      return 0  # our caller's lock, inherited with its descriptor
    fi
    exec {fd}>"$dir/$id.lock"
    if ! flock -n "$fd"; then
      {
        echo "$prefix: WARNING: another dob_servo run uses ROS_DOMAIN_ID $id (it holds $dir/$id.lock)."
        echo "$prefix: WARNING: two runs on one domain drive each other; the nodes stop on the second writer (exit 4)."
        echo "$prefix: WARNING: unset ROS_DOMAIN_ID to get a free domain."
      } >&2
      exec {fd}>&-
      return 0
    fi
  else
    first=${range%-*} last=${range#*-}
    for ((id = first; id <= last; id++)); do
      exec {fd}>"$dir/$id.lock"
      flock -n "$fd" && break
      exec {fd}>&-
    done
    if [ "$id" -gt "$last" ]; then
      echo "$prefix: every domain of $range is in use by another dob_servo run (locks in $dir); set ROS_DOMAIN_ID or DOB_SERVO_DOMAINS" >&2
      exit 2
    fi
    export ROS_DOMAIN_ID=$id
    echo "$prefix: ROS_DOMAIN_ID $id (free: no other dob_servo run holds $dir/$id.lock)"
  fi
  export DOB_SERVO_DOMAIN_LOCK="$id:$fd"
}
