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
each deadline, then spin; SCHED_FIFO 80 when permitted) and does nothing else: the loop
of the plant's start-up self-check, ``dob_servo.runtime.host_probe.timer_floor_loop``.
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import RESULTS, write_result  # noqa: E402, I100
from dob_servo.core.timing_rules import timer_floor_statistics  # noqa: E402
from dob_servo.runtime.cpu_latency import CpuLatencyRequest  # noqa: E402
from dob_servo.runtime.host_probe import timer_floor_loop  # noqa: E402

DT_NS = 1_000_000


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
            periods, policy = timer_floor_loop(steps, DT_NS)
        stats = timer_floor_statistics(periods, DT_NS)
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
