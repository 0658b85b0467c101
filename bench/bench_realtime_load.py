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
Realtime under load: the DOB's attenuation against a PID run under the same two CPU hogs.

Each repeat runs ``scripts/run_experiment.sh sine_disturbance pid_dob OUT realtime``
and then the same with ``pid`` (separate processes, the recorder included), while
two CPU-bound processes of this benchmark (``while 1: pass``) compete for both
CPUs; ``--idle`` adds the same pair of runs without them. Per run: the 1-Hz
amplitude of the plant's true position (``core.metrics.fit_sine`` past 1 s, from
the bag), max |y| past 1 s, the plant's statistics (``stats_file``: missed
periods, command age p50/p99) and the controller's closing counts (joint states
skipped because it answers the newest, late references, non-finite commands).
Attenuation = pid amplitude / pid_dob amplitude of the same repeat; target: the
median over the repeats >= 30x (issue 10, requirement 3). The host is named: uname,
CPUs, load average before and after, and a bare two-process rclpy round trip
(``bench/ping.py``/``pong.py``, as ``bench_lockstep``) measured idle before the runs.
Results go to ``bench/results/realtime_load.json``.

Run: ``python bench/bench_realtime_load.py [--repeats 5] [--duration 8] [--idle]
[--domain N]`` (inside the .venv).
"""

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import bench_env, ping_pong, REPO, RESULTS, write_result  # noqa: E402
from bench_realtime import controller_faults  # noqa: E402

TARGET_ATTENUATION = 30.0
#: The plant's statistics kept per run (RealtimeStepper.stats).
PLANT_KEYS = ('missed_periods', 'missed_percent', 'lost_periods', 'command_age_p50_periods',
              'command_age_p99_periods', 'command_age_max_periods', 'period_error_p99_ms',
              'steps_without_command', 'faults')
#: The controller's closing counts kept per run.
CONTROLLER_KEYS = ('steps', 'skipped_joint_states', 'late_reference', 'non_finite',
                   'no_applied_input')


def load_average():
    """Return the 1-, 5- and 15-minute load averages."""
    return list(os.getloadavg())


def start_hogs(count):
    """Start `count` CPU-bound processes; return their Popen objects."""
    return [subprocess.Popen([sys.executable, '-c', 'while 1: pass'], stdin=subprocess.DEVNULL)
            for _ in range(count)]


def stop_hogs(hogs):
    """SIGKILL the hogs by their PIDs and reap them."""
    for hog in hogs:
        try:
            os.kill(hog.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        hog.wait()


def realtime_run(controller, workdir, env, duration):
    """
    Run one realtime sine_disturbance experiment; return its entry.

    Raises
    ------
    SystemExit
        When the script fails: a run that goes wrong is never a number.

    """
    from dob_servo.bag.series import load_run
    from dob_servo.core.metrics import fit_sine
    import numpy as np
    out = os.path.join(workdir, f'{controller}_{len(os.listdir(workdir))}')
    stats_path = f'{out}.stats.json'
    run_env = dict(env, DOB_SERVO_PLANT_ARGS=f'-p stats_file:={stats_path} '
                   f'-p duration:={duration}', XDG_RUNTIME_DIR=workdir)
    script = os.path.join(REPO, 'scripts', 'run_experiment.sh')
    done = subprocess.run(['bash', script, 'sine_disturbance', controller, out, 'realtime'],
                          env=run_env, capture_output=True, text=True, timeout=300,
                          start_new_session=True)
    with open(f'{out}.log', encoding='utf-8', errors='replace') as handle:
        log = handle.read()
    if done.returncode != 0:
        raise SystemExit(f'bench_realtime_load: {controller} run failed ({done.returncode}):\n'
                         f'{done.stderr}\n{log[-3000:]}')
    run = load_run(out)
    t, y = run.plant['t'], run.plant['y_true']
    late = t > 1.0
    finite = bool(np.all(np.isfinite(y)) and np.all(np.isfinite(run.controller['u'])))
    entry = {'controller': controller, 'finite': finite,
             'amplitude_1hz_rad': fit_sine(t[late], y[late], 1.0, t_min=1.0).amplitude
             if finite else float('inf'),
             'max_abs_y_past_1s_rad': float(np.max(np.abs(y[late]))),
             'plant_states': int(t.size)}
    with open(stats_path, encoding='utf-8') as handle:
        stats = json.load(handle)
    entry['plant'] = {key: stats.get(key) for key in PLANT_KEYS}
    faults = controller_faults(log)
    entry['controller_counts'] = {key: faults.get(key) for key in CONTROLLER_KEYS}
    amplitude, worst = entry['amplitude_1hz_rad'], entry['max_abs_y_past_1s_rad']
    age, missed = stats.get('command_age_p99_periods'), stats.get('missed_periods')
    skipped = faults.get('skipped_joint_states')
    print(f'  {controller}: amplitude {amplitude:.4g} rad, max |y| {worst:.4g} rad, command '
          f'age p99 {age}, missed {missed}, skipped {skipped}', flush=True)
    return entry


def series(opts, env, workdir, hogs):
    """Run the repeats with `hogs` CPU hogs; return the runs and the median attenuation."""
    repeats = []
    for index in range(opts.repeats):
        print(f'{hogs} hog(s), repeat {index + 1}/{opts.repeats}', flush=True)
        procs = start_hogs(hogs)
        try:
            dob = realtime_run('pid_dob', workdir, env, opts.duration)
            pid = realtime_run('pid', workdir, env, opts.duration)
        finally:
            stop_hogs(procs)
        repeats.append({'pid_dob': dob, 'pid': pid,
                        'attenuation': pid['amplitude_1hz_rad'] / dob['amplitude_1hz_rad']})
    ratios = [r['attenuation'] for r in repeats]
    return {'cpu_hogs': hogs, 'repeats': repeats, 'attenuations': ratios,
            'median_attenuation': statistics.median(ratios),
            'all_bounded': all(r['pid_dob']['max_abs_y_past_1s_rad'] < 0.1 for r in repeats),
            'meets_target': statistics.median(ratios) >= TARGET_ATTENUATION}


def main():
    """Run the benchmark and write bench/results/realtime_load.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--duration', type=float, default=8.0, help='run length (s)')
    parser.add_argument('--idle', action='store_true', help='also run without the hogs')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 97)))
    parser.add_argument('--output', default=os.path.join(RESULTS, 'realtime_load.json'))
    opts = parser.parse_args()
    env = bench_env(opts.domain)
    with tempfile.TemporaryDirectory(prefix='bench_realtime_load_') as workdir:
        host = {'uname': ' '.join(os.uname()), 'nproc': os.cpu_count(),
                'load_average_before': load_average(),
                'round_trip': ping_pong(env, workdir, 2000)}
        result = {'experiment': 'sine_disturbance', 'mode': 'realtime',
                  'duration_s': opts.duration, 'target_median_attenuation': TARGET_ATTENUATION,
                  'host': host, 'loaded': series(opts, env, workdir, 2)}
        if opts.idle:
            result['idle'] = series(opts, env, workdir, 0)
        host['load_average_after'] = load_average()
    write_result(opts.output, result)
    loaded = result['loaded']
    median, bounded = loaded['median_attenuation'], loaded['all_bounded']
    print(f'median attenuation under two CPU hogs {median:.1f}x (target >= '
          f'{TARGET_ATTENUATION}x); every DOB run bounded: {bounded}')
    return 0 if loaded['meets_target'] and loaded['all_bounded'] else 1


if __name__ == '__main__':
    raise SystemExit(main())
