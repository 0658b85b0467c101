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
Numeric core speed: one controller step and one offline experiment.

``ServoController.step`` of the paper's PID + DOB (and PID alone) is timed
over ``--steps`` calls with a precomputed measured position, repeated
``--repeats`` times (the per-step figure includes the Python loop, about
0.05 us). The wall time of ``simulate()`` of each 8 s paper experiment at
1 kHz (8000 steps, plant + profiles + controller + result arrays; the params
files are parsed beforehand) is repeated likewise; the first, cold run (lazy
imports, first discretisations) is reported apart. Medians and minima go to
``bench/results/core.json``, with the targets (step < 20 us, experiment
< 0.25 s).

Run: ``python bench/bench_core.py`` (inside the .venv).
"""

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from provenance import provenance  # noqa: E402, I100
sys.path.insert(0, os.path.dirname(HERE))

STEP_TARGET_US = 20.0
EXPERIMENT_TARGET_S = 0.25


def time_steps(config, steps, repeats):
    """Return per-step times (us) of ServoController.step, one per repeat."""
    from dob_servo.core.controller import ServoController
    ys = [0.5 * math.sin(2.0 * math.pi * k * 1e-3) for k in range(steps)]
    results = []
    for _ in range(repeats):
        controller = ServoController(config)
        for y in ys[:1000]:  # warm-up
            controller.step(1.0, y)
        controller.reset()
        step = controller.step
        start = time.perf_counter()
        for y in ys:
            step(1.0, y)
        results.append((time.perf_counter() - start) / steps * 1e6)
    return results


def time_experiment(experiment, repeats):
    """Return the first (cold) wall time (s) and the repeated ones of simulate(experiment)."""
    from dob_servo.core.simulate import simulate
    start = time.perf_counter()
    simulate(experiment)  # warm-up, reported separately
    cold = time.perf_counter() - start
    results = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulate(experiment)
        results.append(time.perf_counter() - start)
    return cold, results


def summary(values, unit, target):
    """Median / min / max of a list of timings, with the target and the verdict."""
    median = statistics.median(values)
    return {f'median_{unit}': round(median, 4), f'min_{unit}': round(min(values), 4),
            f'max_{unit}': round(max(values), 4), f'target_{unit}': target,
            'meets_target': median < target, 'repeats': len(values)}


def main():
    """Time the core and write bench/results/core.json."""
    from dob_servo.core.config import EXPERIMENTS, paper_experiment
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--steps', type=int, default=50000, help='controller steps per repeat')
    parser.add_argument('--repeats', type=int, default=7)
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'core.json'))
    options = parser.parse_args()

    base = paper_experiment('step_disturbance', 'pid_dob').controller
    step = {
        'pid_dob': summary(time_steps(base, options.steps, options.repeats), 'us',
                           STEP_TARGET_US),
        'pid': summary(time_steps(base.with_changes(dob_enabled=False), options.steps,
                                  options.repeats), 'us', STEP_TARGET_US),
    }
    print(json.dumps({'controller_step': step}), flush=True)
    experiments = {}
    for name in EXPERIMENTS:
        for variant in ('pid', 'pid_dob'):
            experiment = paper_experiment(name, variant)
            n = experiment.plant.steps()
            cold, warm = time_experiment(experiment, options.repeats)
            result = summary(warm, 's', EXPERIMENT_TARGET_S)
            result.update(first_run_s=round(cold, 4), steps=n,
                          duration_s=experiment.plant.duration,
                          sample_time_s=experiment.plant.sample_time)
            experiments[f'{name}/{variant}'] = result
            print(json.dumps({f'{name}/{variant}': result}), flush=True)
    report = {
        'benchmark': 'numeric core: ServoController.step and simulate() of the paper runs',
        'controller_step': step,
        'controller_step_calls_per_repeat': options.steps,
        'experiment': experiments,
        'all_meet_targets': all(r['meets_target']
                                for r in (*step.values(), *experiments.values())),
        'host': {'python': platform.python_version(), 'machine': platform.machine(),
                 'cpus': os.cpu_count()},
        'provenance': provenance(),
    }
    os.makedirs(os.path.dirname(options.output), exist_ok=True)
    with open(options.output, 'w') as stream:
        json.dump(report, stream, indent=2)
        stream.write('\n')
    print(f'wrote {options.output}')


if __name__ == '__main__':
    main()
