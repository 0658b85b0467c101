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
recorder) ``--repeats`` times in each of three arms, interleaved in a rotating
order so that they share the host's conditions:

- ``off``: no live view;
- ``idle viewer``: ``foxglove_port`` set on the plant and a viewer subscribed to
  every servo topic (:mod:`foxglove_client`, as the Foxglove app with the
  shipped layout is) in a process of its own under ``SCHED_IDLE``: the view's
  own cost, as with a viewer on another machine;
- ``viewer``: the same viewer at normal priority, as a viewer app on this host
  competing for its CPUs.

Each run's figures come from the plant's ``stats_file``: missed periods (the
larger of ``missed_periods`` and ``lost_periods``, as ``bench_realtime.py``
counts them) in percent of the periods, the period error p99 and the command
age p99; a run with the view adds the messages the viewer received per topic.
The view does not raise the missed-period rate when the median of the idle
viewer arm is at most the median without the view plus
:data:`TOLERANCE_PERCENT` (percentage points: the scatter of that median
between sets of runs on a quiet host); the one-sided Mann-Whitney p-value of
each arm against ``off`` is kept beside it. Results go to
``bench/results/foxglove.json``.

Run (inside the .venv, on a quiet machine):
``python bench/bench_foxglove.py [--duration 30] [--repeats 5] [--composed] [--domain N]``.
"""

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import bench_env, RESULTS, run_loop, write_result  # noqa: E402, I100
from dob_servo.runtime.live_view import lowest_priority  # noqa: E402
from scipy.stats import mannwhitneyu  # noqa: E402

#: The arms: (name, live view on, viewer scheduling or None).
ARMS = (('off', False, None), ('idle viewer', True, 'idle'), ('viewer', True, 'normal'))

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


def start_viewer(port, scheduling):
    """Start the viewer process on `port`, under ``SCHED_IDLE`` if `scheduling` is 'idle'."""
    client = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'foxglove_client.py')
    return subprocess.Popen([sys.executable, client, '--port', str(port)],
                            stdout=subprocess.PIPE, text=True,
                            preexec_fn=lowest_priority if scheduling == 'idle' else None)


def stop_viewer(viewer):
    """Stop the viewer process; return ``{topic: messages received}``."""
    viewer.send_signal(signal.SIGTERM)
    out, _ = viewer.communicate(timeout=30.0)
    received = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    if viewer.returncode != 0 or 'error' in received:
        raise SystemExit(f'bench_foxglove: the viewer failed ({viewer.returncode}): {out}')
    return received


def one_run(opts, env, workdir, arm):
    """Run the realtime loop once in `arm` (an entry of :data:`ARMS`); return its entry."""
    name, view, scheduling = arm
    params = ['mode:=realtime', f'duration:={opts.duration}']
    viewer = None
    if view:
        port = free_port()
        params.append(f'foxglove_port:={port}')
        viewer = start_viewer(port, scheduling)
    try:
        code, stats, log = run_loop(params, env, workdir, timeout=60.0 + 3.0 * opts.duration,
                                    composed=opts.composed)
    finally:
        received = stop_viewer(viewer) if viewer is not None else None
    if code != 0 or 'missed_periods' not in stats:
        raise SystemExit(f'bench_foxglove: plant exited with {code}:\n{log[-3000:]}')
    missed = max(stats['missed_periods'], stats['lost_periods'])
    entry = {'arm': name, 'live_view': view, 'viewer_scheduling': scheduling,
             'steps': stats['steps'],
             'missed_percent': 100.0 * missed / (stats['steps'] + stats['lost_periods']),
             **{key: stats.get(key) for key in PLANT_KEYS}}
    if received is not None:
        if not received:
            raise SystemExit(f'bench_foxglove: the {name} received no channel')
        entry['viewer_messages'] = received
    return entry


def summary(runs, off=None):
    """Return the medians of the runs' figures and, against `off`, the one-sided p-value."""
    result = {'runs': len(runs),
              'missed_percent_median': statistics.median(r['missed_percent'] for r in runs),
              'period_error_p99_ms_median': statistics.median(r['period_error_p99_ms']
                                                              for r in runs),
              'command_age_p99_periods_median': statistics.median(
                  r['command_age_p99_periods'] for r in runs)}
    if off is not None:
        result['p_value_above_off'] = float(mannwhitneyu(
            [r['missed_percent'] for r in runs], [r['missed_percent'] for r in off],
            alternative='greater').pvalue)
    return result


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
            for arm in ARMS[repeat % len(ARMS):] + ARMS[:repeat % len(ARMS)]:
                runs.append(one_run(opts, env, workdir, arm))
                print(f'bench_foxglove: run {len(runs)}/{len(ARMS) * opts.repeats}: '
                      f"{arm[0]}, {runs[-1]['missed_percent']:.3f} % missed", flush=True)
    off_runs = [r for r in runs if r['arm'] == 'off']
    off = summary(off_runs)
    on = summary([r for r in runs if r['arm'] == 'idle viewer'], off_runs)
    competing = summary([r for r in runs if r['arm'] == 'viewer'], off_runs)
    added = on['missed_percent_median'] - off['missed_percent_median']
    result = {'duration_s': opts.duration, 'composed': opts.composed,
              'without_live_view': off, 'with_live_view': on,
              'with_live_view_viewer_competing': competing,
              'added_missed_percent': added,
              'viewer_added_missed_percent':
                  competing['missed_percent_median'] - off['missed_percent_median'],
              'tolerance_percent': TOLERANCE_PERCENT,
              'raises_missed_rate': added > TOLERANCE_PERCENT, 'runs': runs}
    write_result(opts.output, result)
    print(f"bench_foxglove: missed periods (medians) {off['missed_percent_median']:.3f} % "
          f"without the live view, {on['missed_percent_median']:.3f} % with it and an idle "
          f"viewer, {competing['missed_percent_median']:.3f} % with a viewer at normal "
          f'priority; wrote {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
