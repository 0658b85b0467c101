# Copyright 2026 The dob_servo Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The machine's floor for realtime mode: a bare 1-kHz loop, no ROS, with and without PM QoS.

One thread steps at absolute deadlines with the plant's own
``dob_servo.runtime.realtime.wait_for_deadline`` (sleep until ``REALTIME_SPIN_NS`` before
each deadline, then spin; SCHED_FIFO 80 when permitted) and does nothing else.
It runs once with no CPU latency request and once holding ``/dev/cpu_dma_latency`` at 0 us
(``dob_servo.runtime.cpu_latency``). Same statistics as ``bench_realtime``: the error
|period - dt| (p50, p99, max) and the missed periods,
sum(max(round(period / dt) - 1, 0)).
Results go to ``bench/results/timer_floor.json``.

Run: ``python bench/bench_timer_floor.py [--duration 60]`` (inside the .venv).
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import RESULTS, write_result  # noqa: E402, I100
from dob_servo.runtime.cpu_latency import CpuLatencyRequest  # noqa: E402
from dob_servo.runtime.realtime import REALTIME_PRIORITY, realtime_scheduling  # noqa: E402
from dob_servo.runtime.realtime import wait_for_deadline  # noqa: E402
import numpy as np  # noqa: E402

DT_NS = 1_000_000


def bare_loop(steps):
    """Step `steps` times at absolute 1-ms deadlines; return the periods (ns) and the policy."""
    policy = realtime_scheduling(REALTIME_PRIORITY)
    periods = np.empty(steps, dtype=np.int64)
    deadline = last = time.monotonic_ns()
    for k in range(steps):
        now, deadline, _ = wait_for_deadline(deadline + DT_NS, DT_NS)
        periods[k] = now - last
        last = now
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    return periods, policy


def statistics(periods):
    """Return the period error percentiles (ms) and the missed periods of `periods` (ns)."""
    error = np.abs(periods - DT_NS) / 1e6
    missed = int(np.maximum(np.rint(periods / DT_NS) - 1, 0).sum())
    return {'period_error_p50_ms': float(np.percentile(error, 50)),
            'period_error_p99_ms': float(np.percentile(error, 99)),
            'period_error_max_ms': float(error.max()),
            'missed_periods': missed, 'missed_percent': 100.0 * missed / len(periods)}


def main():
    """Run both configurations and write bench/results/timer_floor.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=60.0, help='s per configuration')
    parser.add_argument('--output', default=os.path.join(RESULTS, 'timer_floor.json'))
    opts = parser.parse_args()
    steps = int(opts.duration * 1e9 / DT_NS)
    result = {'benchmark': 'bare 1-kHz Python loop (the plant stepping thread without ROS)',
              'duration_s': opts.duration, 'runs': {}}
    for label, microseconds in (('no_request', -1), ('cpu_latency_0us', 0)):
        with CpuLatencyRequest(microseconds) as request:
            periods, policy = bare_loop(steps)
        stats = statistics(periods)
        stats.update(scheduling=policy, cpu_latency=request.status)
        result['runs'][label] = stats
        print(f"{label}: p99 {stats['period_error_p99_ms']:.3f} ms, max "
              f"{stats['period_error_max_ms']:.2f} ms, {stats['missed_periods']} missed "
              f"({stats['missed_percent']:.3f} %); {request.status}", flush=True)
    write_result(opts.output, result)
    print(f'bench_timer_floor: -> {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
