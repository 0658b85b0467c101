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
Speed of ``dob-servo sweep`` against ``scipy.signal.lsim`` of the same closed loops.

The grid: the paper's sine-disturbance experiment (8 s at 1 kHz) over
``dob.tau`` x ``dob.order`` x ``kp`` (:data:`GRID`, 80 cases), run by
:func:`dob_servo.core.sweep.sweep` as ``dob-servo sweep`` runs it (params
files parsed, every case's loop model identified and its stability checked,
the DOB-off runs of the attenuation included, all runs stepped, figures
computed). Its figure is simulated seconds per wall second, and per CPU
second of the process (the same on a shared host whose load takes the CPUs).

The reference, in the same run and on the same runs (each stable case and the
DOB-off runs, :func:`dob_servo.core.sweep.plan_sweep`): :func:`scipy.signal.lsim`
of the continuous closed loop of the same blocks (plant P, PID with its
derivative filter, Q and Q/Pn of the DOB, interconnected by python-control),
with the run's own r and d on the same time grid. Timed is lsim alone;
building the loop is reported apart (``lsim_build_s``). The amplitude of y
after 4 s of lsim against the sweep's (the continuous loop against the
sampled one) is kept as a check that the two are the same loop.

A single case: the paper's pid_dob run as ``dob-servo simulate`` runs it
(:func:`dob_servo.core.sweep.simulate_case`: the stability check and the loop
model), as ``dob-servo simulate --exact`` runs it (the step objects), and lsim
of it.

Each figure is repeated ``--repeats`` times (median and range); the ratios
are per repeat, measured in the same repeat. Writes
``bench/results/sweep.json``, whose table ``bench/tables.py`` makes.

Run: ``nice -n 19 python bench/bench_sweep.py [--repeats 5]`` (inside the .venv).
"""

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from provenance import load_average, provenance, write_result_json  # noqa: E402, I100
sys.path.insert(0, os.path.dirname(HERE))

EXPERIMENT = 'sine_disturbance'
GRID = ('dob.tau=0.0005:0.004:8', 'dob.order=2,3', 'kp=8:12:5')
#: Simulated seconds per wall second the sweep must reach on a 2-core host (issue 22).
TARGET_SIM_S_PER_WALL_S = 1000.0


def spread(values, digits=4):
    """Return the repeats with their median and range."""
    return {'runs': [round(v, digits) for v in values],
            'median': round(statistics.median(values), digits),
            'min': round(min(values), digits), 'max': round(max(values), digits)}


def case_runs(files, settings):
    """Return the experiments the sweep runs: each stable case and the DOB-off runs."""
    from dob_servo.core.sweep import plan_sweep
    _, plans = plan_sweep(files, settings, name=EXPERIMENT)
    return [plan.experiment for plan in plans]


def continuous_loop(experiment):
    """Return (A, B, C, D) of the continuous closed loop, inputs (r, d), outputs (y, u)."""
    import control
    c = experiment.controller
    plant = experiment.plant.model()
    q, nominal = c.q_filter(), c.nominal()
    tf = c.derivative_filter_time
    blocks = [
        control.tf(plant.num, plant.den, inputs='v', outputs='y', name='P'),
        control.tf([c.kd + c.kp * tf, c.kp + c.ki * tf, c.ki], [tf, 1.0, 0.0], inputs='e',
                   outputs='ur', name='C'),
        control.summing_junction(inputs=['r', '-y'], output='e', name='error'),
        control.summing_junction(inputs=['u', 'd'], output='v', name='input'),
    ]
    if c.dob_enabled:
        q_over_pn = (control.tf(q.num, q.den) * control.tf(nominal.den, nominal.num))
        blocks += [
            control.tf(q_over_pn.num[0][0], q_over_pn.den[0][0], inputs='y', outputs='a',
                       name='QPn^-1'),
            control.tf(q.num, q.den, inputs='u', outputs='b', name='Q'),
            control.summing_junction(inputs=['ur', '-a', 'b'], output='u', name='dob'),
        ]
    else:
        blocks.append(control.summing_junction(inputs=['ur'], output='u', name='dob'))
    loop = control.interconnect(blocks, inplist=['r', 'd'], outlist=['y', 'u'])
    return loop.A, loop.B, loop.C, loop.D


def lsim_runs(runs):
    """Return (build s, lsim s, amplitudes of y after 4 s) of lsim of every run."""
    import numpy as np
    from scipy import signal
    from dob_servo.core.loop_model import run_inputs
    from dob_servo.core.sweep import FIGURES_AFTER
    start = time.perf_counter()
    systems = [continuous_loop(run) for run in runs]
    inputs = [run_inputs(run)[:, :2] for run in runs]
    build = time.perf_counter() - start
    amplitudes = []
    start = time.perf_counter()
    for run, system, forcing in zip(runs, systems, inputs):
        t = np.arange(forcing.shape[0]) * run.plant.sample_time
        _, out, _ = signal.lsim(system, forcing, t)
        window = out[t >= FIGURES_AFTER, 0]
        amplitudes.append((window.max() - window.min()) / 2.0)
    return build, time.perf_counter() - start, amplitudes


def time_sweep(files, settings):
    """Return (wall s, CPU s, the sweep's result) of one sweep of the grid."""
    from dob_servo.core.sweep import sweep
    start, cpu = time.perf_counter(), time.process_time()
    result = sweep(files, settings, name=EXPERIMENT)
    return time.perf_counter() - start, time.process_time() - cpu, result


def time_single(experiment):
    """Return the wall s of ``dob-servo simulate``'s case, of its ``--exact`` and of lsim."""
    from dob_servo.core.sweep import simulate_case
    start = time.perf_counter()
    figures, _ = simulate_case(experiment)
    default = time.perf_counter() - start
    if figures['engine'] != 'vectorised':
        raise SystemExit(f"bench_sweep: the single case ran {figures['engine']} "
                         f"({figures['engine_reason']}), not as its loop model")
    start = time.perf_counter()
    simulate_case(experiment, exact=True)
    exact = time.perf_counter() - start
    _, lsim_s, _ = lsim_runs([experiment])
    return default, exact, lsim_s


def main():
    """Time the sweep, lsim and a single case; write bench/results/sweep.json."""
    from dob_servo.core.config import experiment_files, paper_experiment
    from dob_servo.core.sweep import parse_setting
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'sweep.json'))
    opts = parser.parse_args()
    if opts.repeats < 3:
        print('bench_sweep: --repeats must be >= 3', file=sys.stderr)
        return 2
    files = experiment_files(EXPERIMENT, 'pid_dob')
    settings = [parse_setting(text) for text in GRID]
    single = paper_experiment(EXPERIMENT, 'pid_dob')
    time_sweep(files, settings[:1])  # warm-up: imports, first discretisations
    time_single(single)
    load_before = load_average()
    sweep_wall, sweep_rate, sweep_cpu_rate, lsim_wall, build_wall, speedup = ([] for _ in range(6))
    single_simulate, single_exact, single_lsim = [], [], []
    for repeat in range(opts.repeats):
        wall, cpu, result = time_sweep(files, settings)
        runs = case_runs(files, settings)
        if len(runs) != result['runs']:
            raise SystemExit(f"bench_sweep: {len(runs)} lsim runs for {result['runs']} sweep runs")
        build, lsim_s, amplitudes = lsim_runs(runs)
        sweep_wall.append(wall)
        sweep_rate.append(result['sim_seconds'] / wall)
        sweep_cpu_rate.append(result['sim_seconds'] / cpu)
        lsim_wall.append(lsim_s)
        build_wall.append(build)
        speedup.append(lsim_s / wall)
        simulate_s, exact_s, lsim_one = time_single(single)
        single_simulate.append(simulate_s)
        single_exact.append(exact_s)
        single_lsim.append(lsim_one)
        print(f"repeat {repeat + 1}: sweep {result['runs']} runs ({result['sim_seconds']:.0f} "
              f'simulated s) in {wall:.2f} s = {sweep_rate[-1]:.0f} sim s/s; lsim {lsim_s:.2f} s '
              f'({lsim_s / wall:.1f}x the sweep); one case: simulate {simulate_s:.3f} s, '
              f'--exact {exact_s:.3f} s, lsim {lsim_one:.3f} s', flush=True)
    stable = [case for case in result['cases'] if not case['refused']]
    sampled = [case['amplitude_y_after_4s'] for case in stable]
    on_amplitudes = [a for run, a in zip(runs, amplitudes) if run.controller.dob_enabled]
    difference = [abs(c - s) / s for c, s in zip(on_amplitudes, sampled)]
    ratio_simulate = [s / lsim for s, lsim in zip(single_simulate, single_lsim)]
    ratio_exact = [e / lsim for e, lsim in zip(single_exact, single_lsim)]
    report = {
        'benchmark': 'dob-servo sweep (core.sweep.sweep) against scipy.signal.lsim of the same '
                     'closed loops, and one case: dob-servo simulate, its --exact, lsim',
        'experiment': EXPERIMENT, 'grid': list(GRID), 'cases': len(result['cases']),
        'cases_refused': len(result['cases']) - len(stable), 'runs': result['runs'],
        'runs_vectorised': result['runs_vectorised'], 'sim_seconds': result['sim_seconds'],
        'repeats': opts.repeats,
        'sweep_wall_s': spread(sweep_wall),
        'sweep_sim_s_per_wall_s': spread(sweep_rate, 1),
        'sweep_sim_s_per_cpu_s': spread(sweep_cpu_rate, 1),
        'target_sim_s_per_wall_s': TARGET_SIM_S_PER_WALL_S,
        'lsim_wall_s': spread(lsim_wall),
        'lsim_build_s': spread(build_wall),
        'lsim_over_sweep_per_repeat': spread(speedup, 2),
        'continuous_vs_sampled_amplitude_relative_difference': {
            'median': statistics.median(difference), 'max': max(difference)},
        'single_case': {
            'case': f'{EXPERIMENT}/pid_dob, the paper design',
            'simulate_s': spread(single_simulate), 'exact_s': spread(single_exact),
            'lsim_s': spread(single_lsim),
            'simulate_over_lsim_per_repeat': spread(ratio_simulate, 2),
            'exact_over_lsim_per_repeat': spread(ratio_exact, 2)},
        'meets': {
            'sim_s_per_wall_s': statistics.median(sweep_rate) >= TARGET_SIM_S_PER_WALL_S,
            'sweep_faster_than_lsim': max(sweep_wall) < min(lsim_wall),
            'single_simulate_no_slower_than_lsim': statistics.median(ratio_simulate) <= 1.0},
        'nice': os.nice(0),
        'load_average': {'before': load_before, 'after': load_average()},
        'provenance': provenance(),
    }
    os.makedirs(os.path.dirname(opts.output), exist_ok=True)
    write_result_json(opts.output, report, 'bench_sweep')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
