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
Realtime mode at 1 kHz: period error and missed periods of the plant's wall-clock timer.

Runs the four real executables (``sine_disturbance/pid_dob``, no recorder) with
``-p mode:=realtime -p duration:=60 -p stats_file:=...`` on the plant and reads
the plant's statistics: the error |period - dt| of the intervals between timer
callbacks (p50, p99, max) and ``missed_periods`` (intervals > 1.5 dt).

The plant's count is checked here: an rcl timer that falls behind by more
than a period skips the lost periods, so one long interval stands for several
lost steps and ``missed_periods`` (one per long interval) undercounts them.
The lost steps follow from the wall time instead: ``round(wall / dt) - steps``
(the plant stops after ``duration / dt`` callbacks, so every lost period
lengthens the run). Both are reported; the target uses the larger.
Targets: p99 period error < 0.2 ms, < 0.1 % missed. Results go to
``bench/results/realtime.json``.

Run: ``python bench/bench_realtime.py [--duration 60]`` (inside the .venv).
"""

import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import bench_env, RESULTS, run_loop, write_result  # noqa: E402

TARGET_P99_MS = 0.2
TARGET_MISSED_PERCENT = 0.1
DT = 1e-3


def measure(duration, env, peers):
    """Run the realtime loop (or the plant alone) once; return the result dict."""
    workdir = tempfile.mkdtemp(prefix='bench_realtime_')
    code, stats, log = run_loop(['mode:=realtime', f'duration:={duration}'], env, workdir,
                                timeout=120.0 + 3.0 * duration, peers=peers)
    if code != 0 or 'period_error_p99_ms' not in stats:
        raise SystemExit(f'bench_realtime: plant exited with {code}:\n{log[-3000:]}')
    steps = stats['steps']
    wall = stats['wall_s']
    # The timer's first callback comes one period after the start; the plant's wall
    # time runs from the start to the last step.
    lost = max(0, int(round(wall / DT)) - steps)
    expected = steps + lost
    missed_reported = stats['missed_periods']
    missed_percent = 100.0 * max(lost, missed_reported) / expected
    non_finite = log.count('non-finite effort')
    return {
        'nodes': 'plant, controller, reference, disturbance' if peers else 'plant alone',
        'plant_stats': stats,
        'period_error_p50_ms': stats['period_error_p50_ms'],
        'period_error_p99_ms': stats['period_error_p99_ms'],
        'period_error_max_ms': stats['period_error_max_ms'],
        'missed_periods_reported': missed_reported,
        'lost_periods_from_wall_time': lost,
        'missed_percent': missed_percent,
        'target_p99_ms': TARGET_P99_MS,
        'target_missed_percent': TARGET_MISSED_PERCENT,
        'meets_p99_target': stats['period_error_p99_ms'] < TARGET_P99_MS,
        'meets_missed_target': missed_percent < TARGET_MISSED_PERCENT,
        'non_finite_command_warnings': non_finite,
    }


def main():
    """Run the benchmark and write bench/results/realtime.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=60.0, help='run length (s)')
    parser.add_argument('--output', default=os.path.join(RESULTS, 'realtime.json'))
    parser.add_argument('--skip-plant-only', action='store_true',
                        help='do not also time the plant alone (the timer without load)')
    opts = parser.parse_args()
    env = bench_env(190 + os.getpid() % 40)
    runs = {'full_loop': measure(opts.duration, env, peers=True)}
    if not opts.skip_plant_only:
        runs['plant_only'] = measure(opts.duration, env, peers=False)
    full = runs['full_loop']
    result = {
        'benchmark': 'realtime plant at 1 kHz with controller, reference and disturbance '
                     '(no recorder); the plant alone for comparison',
        'experiment': 'sine_disturbance/pid_dob',
        'duration_s': opts.duration,
        'period_error_p50_ms': full['period_error_p50_ms'],
        'period_error_p99_ms': full['period_error_p99_ms'],
        'period_error_max_ms': full['period_error_max_ms'],
        'missed_percent': full['missed_percent'],
        'meets_p99_target': full['meets_p99_target'],
        'meets_missed_target': full['meets_missed_target'],
        'runs': runs,
    }
    write_result(opts.output, result)
    for name, run in runs.items():
        print(f"bench_realtime {name}: period error p50 {run['period_error_p50_ms']:.3f} ms, "
              f"p99 {run['period_error_p99_ms']:.3f} ms (target < {TARGET_P99_MS}), "
              f"max {run['period_error_max_ms']:.3f} ms; missed "
              f"{run['missed_periods_reported']} reported, "
              f"{run['lost_periods_from_wall_time']} lost by wall time "
              f"({run['missed_percent']:.3f} %, target < {TARGET_MISSED_PERCENT} %)")
    print(f'bench_realtime: -> {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
