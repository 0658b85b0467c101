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
The live view's cost: missed periods of the realtime loop with and without ``foxglove_port``.

Runs the realtime loop of ``bench_realtime.py`` (``sine_disturbance/pid_dob``,
the four executables, or the composed ``servo`` with ``--composed``; no
recorder) ``--repeats`` times without the live view and as many times with
``foxglove_port`` set on the plant and a viewer connected
(:class:`foxglove_client.FoxgloveViewer`, subscribed to every servo topic, as
the Foxglove app with the shipped layout is), the two kinds interleaved so
that they share the host's conditions. Each run's figures come from the
plant's ``stats_file``: missed periods (the larger of ``missed_periods`` and
``lost_periods``, as ``bench_realtime.py`` counts them) in percent of the
periods, the period error p99 and the command age p99; a run with the view
adds the messages the viewer received per topic. The view does not raise the
missed-period rate when the median with it is at most the median without it
plus :data:`TOLERANCE_PERCENT` (percentage points: the scatter of that median
between sets of runs on a quiet host). Results go to
``bench/results/foxglove.json``.

Run (inside the .venv, on a quiet machine):
``python bench/bench_foxglove.py [--duration 30] [--repeats 5] [--composed] [--domain N]``.
"""

import argparse
import os
import socket
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import bench_env, RESULTS, run_loop, write_result  # noqa: E402
from foxglove_client import FoxgloveViewer  # noqa: E402

#: How much the view may add to the median missed-period rate (percentage points).
TOLERANCE_PERCENT = 0.05
#: The plant statistics kept per run.
PLANT_KEYS = ('period_error_p99_ms', 'missed_periods', 'lost_periods',
              'command_age_p99_periods', 'step_work_p99_ms')


def free_port():
    """Return a TCP port nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def one_run(opts, env, workdir, view):
    """Run the realtime loop once, with the live view and a viewer if `view`; return its entry."""
    params = ['mode:=realtime', f'duration:={opts.duration}']
    viewer = None
    if view:
        port = free_port()
        params.append(f'foxglove_port:={port}')
        viewer = FoxgloveViewer(port, time.monotonic() + 120.0 + 2.0 * opts.duration)
        viewer.start()
    code, stats, log = run_loop(params, env, workdir, timeout=60.0 + 3.0 * opts.duration,
                                composed=opts.composed)
    if viewer is not None:
        viewer.deadline = time.monotonic()
        viewer.join(timeout=5.0)
    if code != 0 or 'missed_periods' not in stats:
        raise SystemExit(f'bench_foxglove: plant exited with {code}:\n{log[-3000:]}')
    missed = max(stats['missed_periods'], stats['lost_periods'])
    entry = {'live_view': view, 'steps': stats['steps'],
             'missed_percent': 100.0 * missed / (stats['steps'] + stats['lost_periods']),
             **{key: stats.get(key) for key in PLANT_KEYS}}
    if viewer is not None:
        if viewer.error is not None:
            raise SystemExit(f'bench_foxglove: the viewer failed: {viewer.error!r}')
        entry['viewer_messages'] = {channel['topic']: len(viewer.received(channel['topic']))
                                    for channel in viewer.channels.values()}
    return entry


def summary(runs):
    """Return the medians of the runs' missed-period rate and p99 figures."""
    return {'runs': len(runs),
            'missed_percent_median': statistics.median(r['missed_percent'] for r in runs),
            'period_error_p99_ms_median': statistics.median(r['period_error_p99_ms']
                                                            for r in runs),
            'command_age_p99_periods_median': statistics.median(
                r['command_age_p99_periods'] for r in runs)}


def main():
    """Run the benchmark and write bench/results/foxglove.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=30.0, help='run length (s)')
    parser.add_argument('--repeats', type=int, default=5, help='runs of each kind')
    parser.add_argument('--composed', action='store_true', help='the composed servo')
    parser.add_argument('--domain', type=int, default=77, help='ROS_DOMAIN_ID of the runs')
    parser.add_argument('--output', default=os.path.join(RESULTS, 'foxglove.json'))
    opts = parser.parse_args()
    env = bench_env(opts.domain)
    runs = []
    with tempfile.TemporaryDirectory(prefix='bench_foxglove_') as workdir:
        for repeat in range(opts.repeats):
            for view in (False, True) if repeat % 2 == 0 else (True, False):
                runs.append(one_run(opts, env, workdir, view))
                print(f'bench_foxglove: run {len(runs)}/{2 * opts.repeats}: '
                      f"live view {'on' if view else 'off'}, "
                      f"{runs[-1]['missed_percent']:.3f} % missed", flush=True)
    off = summary([r for r in runs if not r['live_view']])
    on = summary([r for r in runs if r['live_view']])
    added = on['missed_percent_median'] - off['missed_percent_median']
    result = {'duration_s': opts.duration, 'composed': opts.composed,
              'without_live_view': off, 'with_live_view': on,
              'added_missed_percent': added, 'tolerance_percent': TOLERANCE_PERCENT,
              'raises_missed_rate': added > TOLERANCE_PERCENT, 'runs': runs}
    write_result(opts.output, result)
    without, with_view = off['missed_percent_median'], on['missed_percent_median']
    print(f'bench_foxglove: missed periods {without:.3f} % without the '
          f'live view, {with_view:.3f} % with it (medians); wrote '
          f'{opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
