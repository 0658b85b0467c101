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
The time of the controller's stability check on a runtime parameter set, and what it stalls.

A ``ros2 param set /controller dob.tau 0.002`` on the paper's PID + DOB runs
``dob_servo.core.stability.check_design_stability`` once: the sampled loop
identified for Pn, Pn x 1.25 and Pn / 1.25 at ``dob.design_delay``. Measured:

- ``check_ms``: the check alone, on a fresh candidate config each repeat (as the
  on-set callback gets it: validated, Q(s) built); this is how long the
  executor thread would stall if it ran the check itself; ``check_cpu_ms`` its
  CPU time (the wall time minus what other processes took);
- ``worker_longest_gap_ms``: the node's way (``runtime.param_precheck``): the
  check in a worker thread while the main thread runs a 1-kHz loop (sleep to
  each deadline, like an executor waiting for joint states); the longest
  interval of that loop while the check runs (1 ms when nothing stalls it;
  the GIL is shared, so the worker can delay it by up to the interpreter's
  switch interval, ``switch_interval_s``); ``idle_longest_gap_ms``: the same
  loop for as long without the check, the host's own floor at that time.

The host's load average is kept with each case: on a shared host the wall
times grow with it.

Cases: the paper's design at delay 0 and the applied-input DOB at
``dob.design_delay`` 3 (a larger loop state). Results go to
``bench/results/stability_check.json`` with the host, kernel, CPU model, date
and commit, every repeat, its median and range.

Run: ``python bench/bench_stability_check.py [--repeats 15]`` (inside the .venv).
"""

import argparse
import datetime
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import threading
import time

from dob_servo.core.config import paper_experiment
from dob_servo.core.stability import check_design_stability, DEFAULT_GAIN_MARGIN

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'results')
TICK_S = 1e-3

#: (label, controller variant, changes before the set, design delay).
CASES = [('paper pid_dob, dob.tau 1 -> 2 ms, design delay 0', {}, 0),
         ('applied-input DOB, dob.tau 1 -> 2 ms, design delay 3', {'dob_input': 'applied'}, 3)]


def spread(values):
    """Return the repeats (ms) with their median and range."""
    return {'runs': [round(v, 3) for v in values], 'median': round(statistics.median(values), 3),
            'min': round(min(values), 3), 'max': round(max(values), 3)}


def candidate(base, repeat):
    """Return a fresh validated config of the set (tau 2 ms; a new object every repeat)."""
    return base.with_changes(dob_tau=2e-3 * (1.0 + 1e-9 * repeat))


def check_ms(config, delay):
    """Return the wall and CPU time of one check (ms)."""
    start, cpu = time.perf_counter(), time.thread_time()
    check_design_stability(config, delay, DEFAULT_GAIN_MARGIN)
    return (time.perf_counter() - start) * 1e3, (time.thread_time() - cpu) * 1e3


def longest_gap(busy):
    """Run a 1-kHz loop while `busy()` is true; return its longest interval (ms)."""
    last = time.perf_counter()
    deadline = last
    longest = 0.0
    while busy():
        deadline += TICK_S
        time.sleep(max(0.0, deadline - time.perf_counter()))
        now = time.perf_counter()
        longest = max(longest, now - last)
        last = now
        deadline = max(deadline, now - TICK_S)
    return longest * 1e3


def longest_gap_with_worker(config, delay):
    """Run the check in a worker thread; return (the loop's longest interval, check) (ms)."""
    worker = threading.Thread(target=check_design_stability,
                              args=(config, delay, DEFAULT_GAIN_MARGIN))
    start = time.perf_counter()
    worker.start()
    gap = longest_gap(worker.is_alive)
    worker.join()
    return gap, (time.perf_counter() - start) * 1e3


def longest_gap_idle(duration_ms):
    """Return the loop's longest interval over `duration_ms` without the check (ms)."""
    end = time.perf_counter() + duration_ms / 1e3
    return longest_gap(lambda: time.perf_counter() < end)


def host():
    """Return the host's name, kernel, CPU model and count."""
    model = platform.processor() or 'unknown'
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as handle:
            model = next((line.split(':', 1)[1].strip() for line in handle
                          if line.startswith('model name')), model)
    except OSError:
        pass
    return {'hostname': socket.gethostname(), 'kernel': platform.release(),
            'cpu_model': model, 'cpus': os.cpu_count(), 'python': platform.python_version()}


def commit():
    """Return the git commit of the tree measured (+ '-dirty' with uncommitted changes)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=root, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=root, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    return head + ('-dirty' if dirty else '')


def main():
    """Measure each case and write bench/results/stability_check.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--repeats', type=int, default=15)
    parser.add_argument('--output', default=os.path.join(RESULTS, 'stability_check.json'))
    opts = parser.parse_args()
    if opts.repeats < 3:
        print('bench_stability_check: --repeats must be >= 3', file=sys.stderr)
        return 2
    base = paper_experiment('sine_disturbance', 'pid_dob').controller
    result = {'benchmark': 'check_design_stability on a runtime parameter set '
                           '(Pn, Pn x/ 1.25; dob_servo.core.stability)',
              'gain_margin': DEFAULT_GAIN_MARGIN, 'repeats': opts.repeats,
              'switch_interval_s': sys.getswitchinterval(), 'loop_tick_ms': TICK_S * 1e3,
              'cases': []}
    for label, changes, delay in CASES:
        start = base.with_changes(**changes)
        check_design_stability(start, delay, DEFAULT_GAIN_MARGIN)  # warm-up: imports, caches
        load = os.getloadavg()[0]
        inline = [check_ms(candidate(start, i), delay) for i in range(opts.repeats)]
        worker, idle = [], []
        for i in range(opts.repeats):
            gap, took = longest_gap_with_worker(candidate(start, opts.repeats + i), delay)
            worker.append(gap)
            idle.append(longest_gap_idle(took))
        case = {'case': label, 'design_delay': delay,
                'check_ms': spread([wall for wall, _ in inline]),
                'check_cpu_ms': spread([cpu for _, cpu in inline]),
                'worker_longest_gap_ms': spread(worker), 'idle_longest_gap_ms': spread(idle),
                'load_average_1min': [round(load, 2), round(os.getloadavg()[0], 2)]}
        result['cases'].append(case)
        print(f"{label}: check {case['check_ms']['median']:.1f} ms wall, "
              f"{case['check_cpu_ms']['median']:.1f} ms CPU; 1-kHz loop's longest interval "
              f"{case['worker_longest_gap_ms']['median']:.2f} ms with the check in a worker, "
              f"{case['idle_longest_gap_ms']['median']:.2f} ms without (load {load:.1f})",
              flush=True)
    result['host'] = host()
    result['date'] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    result['commit'] = commit()
    os.makedirs(os.path.dirname(opts.output), exist_ok=True)
    with open(opts.output, 'w', encoding='utf-8') as handle:
        json.dump(result, handle, indent=2)
        handle.write('\n')
    print(f'bench_stability_check: -> {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
