# Sourced by the scripts that start ROS processes (not run on its own): keep the
# traffic on this machine, and use config/fastdds.xml (quicker initial discovery)
# unless the caller chose a Fast DDS profile or another middleware.
# Needs $repo (the repository root).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
if [ -z "${FASTRTPS_DEFAULT_PROFILES_FILE:-}" ] && \
    [ "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}" = rmw_fastrtps_cpp ]; then
  export FASTRTPS_DEFAULT_PROFILES_FILE="$repo/config/fastdds.xml"
fi
