# bench/bench_netem.py gives this to every node of its runs (scripts/netns_loop.sh
# --params-file): the sources publish 0.5 s ahead of the loop, so a source that a
# loaded host holds off for less than that still has its samples at the plant in time.
/disturbance:
  ros__parameters:
    lookahead_steps: 500
/reference:
  ros__parameters:
    lookahead_steps: 500
