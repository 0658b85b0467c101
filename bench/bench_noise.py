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
Measurement noise and encoder quantisation, offline: PID + DOB against PID, and the supervisor.

The paper's three experiments (8 s, 1 kHz, the params files of ``config/``) are
run by the offline simulator for PID alone and PID + DOB, with the
supervisor on as a user runs them, at each sensor case: white noise
``noise.stddev`` of 1e-5 and 1e-4 rad, an encoder of 4096 counts per turn
(``encoder.counts_per_rev``, 1.534 mrad a count), and both; each with
seeds 0..9 (``noise.seed``; the encoder case without white noise is
deterministic, so its seeds repeat one run). The figures are of the true
position y_true (what the axis did), not of the measured one:

- step: peak of y_true (the unit step);
- sine disturbance: amplitude of y_true at 1 Hz after 4 s
  (``core.metrics.fit_sine``) and the attenuation PID / PID + DOB;
- sine tracking: rms of r - y_true after 4 s.

For the supervisor each run gives whether it tripped, and the margin of
its growth test (PID + DOB): the largest ratio of |delta_k - delta_k-1| to
the floor in use (``Supervisor.delta_step_floor``) after the first 100
steps (the unit step's derivative kick, 107 V, comes first and decays; no
growth test can pass it), and its noise estimate (``Supervisor.noise``) at
the end of the run. Median and range over the seeds.

Run: ``python bench/bench_noise.py`` (inside the .venv, about 10 minutes);
writes ``bench/results/noise.json``.
"""

import argparse
import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

#: Sensor cases: name -> (noise.stddev in rad, encoder.counts_per_rev).
CASES = {'none': (0.0, 0), 'white_1e-5': (1e-5, 0), 'white_1e-4': (1e-4, 0),
         'encoder_4096': (0.0, 4096), 'white_1e-4_encoder_4096': (1e-4, 4096)}
T_MIN = 4.0
KICK_STEPS = 100


def cpu_model():
    """Return the CPU model name from /proc/cpuinfo ('' if unknown)."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as stream:
            for line in stream:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return ''


def git_commit():
    """Return the commit of the working tree ('' outside git)."""
    try:
        return subprocess.run(['git', 'rev-parse', 'HEAD'], cwd=HERE, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ''


def run(experiment, variant, stddev, counts, seed):
    """Return the figures of one sensor case and seed (module docstring)."""
    import numpy as np
    from dob_servo.core.config import paper_experiment
    from dob_servo.core.metrics import fit_sine
    from dob_servo.core.simulate import simulate
    base = paper_experiment(experiment, variant)
    config = dataclasses.replace(base, plant=dataclasses.replace(
        base.plant, noise_stddev=stddev, noise_seed=seed, encoder_counts_per_rev=counts))
    floors, estimate = [], []

    def watch(k, loop):
        supervisor = loop.controller.supervisor
        floors.append(supervisor.delta_step_floor())
        estimate[:] = [supervisor.noise.stddev]
    result = simulate(config, on_step=watch)
    late = result.t >= T_MIN
    figures = {'tripped': bool(np.any(result.supervisor_fault > 0)),
               'noise_estimate_rad': estimate[0]}
    if variant == 'pid_dob':
        # floors[k] is the floor before step k; the difference of step k is judged
        # against the floor after it, which the next entry holds.
        floor = np.append(floors[1:], floors[-1])
        steps = np.abs(np.diff(result.delta, prepend=0.0))
        figures['growth_margin'] = float(np.max(steps[KICK_STEPS:] / floor[KICK_STEPS:]))
    if experiment == 'step_disturbance':
        figures['peak_rad'] = float(np.max(result.y_true))
    elif experiment == 'sine_disturbance':
        figures['amplitude_rad'] = fit_sine(result.t, result.y_true, 1.0,
                                            t_min=T_MIN).amplitude
    else:
        error = result.r[late] - result.y_true[late]
        figures['rms_error_rad'] = float(np.sqrt(np.mean(error * error)))
    return figures


def spread(values):
    """Return median, min and max of `values`."""
    import numpy as np
    return {'median': float(np.median(values)), 'min': float(np.min(values)),
            'max': float(np.max(values))}


def measure(seeds):
    """Return the results dict."""
    from dob_servo.core.config import EXPERIMENTS
    cases = {}
    for case, (stddev, counts) in CASES.items():
        rows = {}
        for experiment in EXPERIMENTS:
            runs = {variant: [run(experiment, variant, stddev, counts, seed) for seed in seeds]
                    for variant in ('pid', 'pid_dob')}
            row = {}
            for variant, results in runs.items():
                keys = [k for k in results[0] if k != 'tripped']
                row[variant] = {key: spread([r[key] for r in results]) for key in keys}
                row[variant]['trips'] = sum(r['tripped'] for r in results)
            if experiment == 'sine_disturbance':
                row['attenuation'] = spread(
                    [p['amplitude_rad'] / d['amplitude_rad']
                     for p, d in zip(runs['pid'], runs['pid_dob'])])
            rows[experiment] = row
            print(json.dumps({case: {experiment: row}}), flush=True)
        cases[case] = {'noise_stddev_rad': stddev, 'encoder_counts_per_rev': counts,
                       'experiments': rows}
    return cases


def main():
    """Measure and write bench/results/noise.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'noise.json'))
    args = parser.parse_args()
    seeds = list(range(args.seeds))
    cases = measure(seeds)
    report = {
        'benchmark': 'PID + DOB against PID with measurement noise and encoder quantisation '
                     '(offline core, supervisor on); figures of the true position',
        'seeds': seeds, 'fit_after_s': T_MIN, 'margin_after_steps': KICK_STEPS,
        'cases': cases,
        'trips_pid_dob': sum(c['experiments'][e]['pid_dob']['trips']
                             for c in cases.values() for e in c['experiments']),
        'host': {'node': platform.node(), 'kernel': platform.release(), 'cpu': cpu_model(),
                 'cpus': os.cpu_count(), 'python': platform.python_version(),
                 'machine': platform.machine()},
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'commit': git_commit(),
        'note': 'offline simulator: deterministic, independent of the host',
    }
    os.makedirs(os.path.dirname(args.output), exist_ok=True)
    with open(args.output, 'w', encoding='utf-8') as handle:
        json.dump(report, handle, indent=2)
        handle.write('\n')
    print(f'wrote {args.output}')


if __name__ == '__main__':
    main()
