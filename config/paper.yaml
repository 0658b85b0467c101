# The paper's system as ROS 2 parameters (params-file format, one section per node):
# actual plant P(s), nominal model Pn(s), PID C(s) = 10 + 40/s + 0.2 s and
# Q(s) = 1 / (1e-6 s^2 + 0.002 s + 1) (eq. 13, tau = 1 ms), at a 1 kHz control rate.
# The offline simulator (`dob-servo simulate`) reads this same file; the values are
# those of dob_servo/core/paper.py (test/test_paper_config.py checks them).
/**/plant:
  ros__parameters:
    # P(s) = (15.985 s + 18.75) / (0.239 s^3 + 10.107 s^2 + 0.634 s + 0.00677), rad/V
    model.num: [15.985, 18.75]
    model.den: [0.239, 10.107, 0.634, 0.00677]
    substeps: 1
    mode: lockstep
    duration: 8.0
    # Speed only, results unchanged: /clock every 10 steps (the sources publish 20
    # steps ahead), and CPUs that poll instead of halting while the run lasts
    # (Linux PM QoS, needs root; skipped with a warning otherwise).
    clock_every: 10
    cpu_latency_us: 0
    # Realtime only: lock the plant's pages in RAM (mlockall) so that reclaimed
    # pages cannot cost a step a page fault. Skipped with a warning without the right.
    lock_memory: true
    # Realtime only: -1 lets the plant's threads run on any CPU; N pins them to CPU N
    # (best an isolated one).
    realtime_cpu: -1
/**/controller:
  ros__parameters:
    use_sim_time: true
    kp: 10.0
    ki: 40.0
    kd: 0.2
    derivative_filter_time: 0.0001
    derivative_on: error
    anti_windup: none
    dob.enabled: true
    dob.tau: 0.001
    dob.order: 2
    dob.relative_degree: 2
    dob.method: tustin
    # Pn(s) = 1.53 / (0.0254 s^2 + s), rad/V
    nominal.num: [1.53]
    nominal.den: [0.0254, 1.0, 0.0]
/**/reference:
  ros__parameters:
    use_sim_time: true
    lookahead_steps: 20
/**/disturbance:
  ros__parameters:
    use_sim_time: true
    lookahead_steps: 20
# Settings every node shares, written once: ROS 2 applies /** to every node. It comes
# last: ROS applies the sections in the order they first appear (and -p NAME:=VALUE
# joins /**), so a /** section ahead of /controller would let /controller's values beat
# every -p. Change sample_time in a /** section of your own file (or with -p); a node
# whose sample_time disagrees with the plant's stamps stops with exit 2.
/**:
  ros__parameters:
    sample_time: 0.001
