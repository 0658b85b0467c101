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
The DOB across two network namespaces with a network delay: attenuation and command age.

For each one-way delay (default 0, 1, 2 and 5 ms; the round trip is twice that),
``scripts/netns_loop.sh`` runs the 8-s sine disturbance (3 V at 1 Hz) in realtime
with pid and with pid_dob (``dob.input: applied``), the controller in the other
namespace. The delay is tc netem on the veth where the kernel has sch_netem,
otherwise ``--link tun`` (scripts/tun_delay.py, in user space). Per delay: the
amplitude of y at 1 Hz (``core.metrics.fit_sine``, whole periods after 4 s) of
each run, the attenuation (pid / pid_dob), the plant's command age p5/p50/p99
(periods of 1 ms, its stats_file), the host's load average, and the offline
prediction: ``core.simulate`` with the applied-input DOB at a constant delay of
the pid_dob run's median command age (docs/DELAY.md). Run as root, inside the
.venv: ``python bench/bench_netem.py``; writes ``bench/results/netem.json`` and
prints the Markdown table of the README (``--table``: only the table of an existing
result). Runs in a scratch directory it removes.
"""

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

__all__ = ['age_percentile', 'measure', 'markdown', 'main']

FREQUENCY_HZ = 1.0
T_MIN = 4.0
NETNS_LOOP = os.path.join(REPO, 'scripts', 'netns_loop.sh')


def age_percentile(counts, percent):
    """Return the `percent` percentile (periods) of a command age histogram (10+ as 10)."""
    ages = sorted((int(age.rstrip('+')), count) for age, count in counts.items())
    wanted, seen = percent / 100 * sum(counts.values()), 0
    for age, count in ages:
        seen += count
        if seen >= wanted:
            return age
    return math.nan


def netem_available(scratch):
    """Return whether netns_loop.sh can add netem delay here (a refused 1-ms run)."""
    proc = subprocess.run(['bash', NETNS_LOOP, '--delay-ms', '1', '--link', 'veth',
                           'no_such_experiment', 'pid', os.path.join(scratch, 'probe')],
                          capture_output=True, text=True)
    return 'netem is not available' not in proc.stderr


def run_once(scratch, delay_ms, link, controller):
    """Run one 8-s experiment; return its amplitude (rad), plant stats and link report."""
    from dob_servo.bag.series import load_run
    from dob_servo.core.metrics import fit_sine
    out = os.path.join(scratch, f'{link}_{delay_ms}ms_{controller}')
    proc = subprocess.run(['bash', NETNS_LOOP, '--delay-ms', str(delay_ms), '--link', link,
                           'sine_disturbance', controller, out],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f'bench_netem: {link} {delay_ms} ms {controller} failed '
                         f'({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    run = load_run(out)
    amplitude = fit_sine(run.plant['t'], run.plant['y_true'], FREQUENCY_HZ,
                         t_min=T_MIN).amplitude
    with open(f'{out}.stats.json', encoding='utf-8') as handle:
        stats = json.load(handle)
    with open(f'{out}.netns.json', encoding='utf-8') as handle:
        link_report = json.load(handle)
    return amplitude, stats, link_report


def predicted_attenuation(delay_steps):
    """Return the offline attenuation of the applied-input DOB at `delay_steps`."""
    from dob_servo.core.config import paper_experiment
    from dob_servo.core.simulate import steady_sine_amplitude
    pid = paper_experiment('sine_disturbance', 'pid')
    dob = paper_experiment('sine_disturbance', 'pid_dob')
    dob = dataclasses.replace(dob, controller=dataclasses.replace(dob.controller,
                                                                  dob_input='applied'))
    amplitudes = [steady_sine_amplitude(dataclasses.replace(base, delay_steps=delay_steps),
                                        FREQUENCY_HZ, T_MIN) for base in (pid, dob)]
    return amplitudes[0] / amplitudes[1] if math.isfinite(amplitudes[1]) else 0.0


def measure(delays_ms, link, scratch):
    """Return the rows of the runs, one per delay."""
    rows = []
    for delay_ms in delays_ms:
        row = {'delay_ms_one_way': delay_ms, 'round_trip_ms': 2 * delay_ms, 'link': link,
               'load_average_before': os.getloadavg()[0]}
        for controller in ('pid', 'pid_dob'):
            amplitude, stats, link_report = run_once(scratch, delay_ms, link, controller)
            counts = stats.get('command_age_counts', {})
            row[controller] = {
                'amplitude_rad': amplitude,
                'command_age_p5_periods': age_percentile(counts, 5),
                'command_age_p50_periods': stats.get('command_age_p50_periods'),
                'command_age_p99_periods': stats.get('command_age_p99_periods'),
                'command_age_counts': counts,
                'missed_percent': stats.get('missed_percent'),
                'tun_delay': link_report.get('tun_delay')}
        row['load_average_after'] = os.getloadavg()[0]
        row['attenuation'] = row['pid']['amplitude_rad'] / row['pid_dob']['amplitude_rad']
        median_age = int(round(min(row['pid_dob']['command_age_p50_periods'], 50)))
        row['offline_delay_steps'] = median_age
        row['offline_attenuation'] = predicted_attenuation(median_age)
        rows.append(row)
        print(json.dumps({k: v for k, v in row.items() if k not in ('pid', 'pid_dob')}),
              flush=True)
    return rows


def markdown(results):
    """Return the Markdown table of the README."""
    lines = ['| one-way delay (ms) | command age p5 / p50 / p99 (periods) | missed periods '
             '| amplitude pid / pid_dob (rad) | attenuation | offline at the median age '
             '| load avg |',
             '| --- | --- | --- | --- | --- | --- | --- |']
    for row in results['rows']:
        pid, dob = row['pid'], row['pid_dob']
        lines.append(
            f"| {row['delay_ms_one_way']} | {dob['command_age_p5_periods']} / "
            f"{dob['command_age_p50_periods']:.0f} / {dob['command_age_p99_periods']:.0f} | "
            f"{pid['missed_percent']:.0f} % / {dob['missed_percent']:.0f} % | "
            f"{pid['amplitude_rad']:.4g} / {dob['amplitude_rad']:.4g} | "
            f"{row['attenuation']:.3g}x | {row['offline_attenuation']:.1f}x "
            f"({row['offline_delay_steps']} steps) | {row['load_average_before']:.0f} |")
    return '\n'.join(lines)


def main():
    """Measure and write bench/results/netem.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--delays-ms', type=float, nargs='*', default=[0, 1, 2, 5])
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'netem.json'))
    parser.add_argument('--table', action='store_true',
                        help='only print the table of an existing --output')
    args = parser.parse_args()
    if args.table:
        with open(args.output, encoding='utf-8') as handle:
            print(markdown(json.load(handle)))
        return
    if os.geteuid() != 0:
        raise SystemExit('bench_netem: needs root (network namespaces)')
    with tempfile.TemporaryDirectory(prefix='bench_netem_') as scratch:
        link = 'veth' if netem_available(scratch) else 'tun'
        rows = measure([int(d) if d == int(d) else d for d in args.delays_ms], link, scratch)
    results = {'experiment': 'sine_disturbance', 'mode': 'realtime', 'dob_input': 'applied',
               'frequency_hz': FREQUENCY_HZ, 'fit_after_s': T_MIN, 'host': platform.node(),
               'cpus': os.cpu_count(), 'kernel': platform.release(),
               'delay': ('tc netem on the veth, each way' if link == 'veth' else
                         'scripts/tun_delay.py (user space; no sch_netem in this kernel), '
                         'each way'),
               'rows': rows}
    with open(args.output, 'w', encoding='utf-8') as handle:
        json.dump(results, handle, indent=2)
        handle.write('\n')
    print(markdown(results))


if __name__ == '__main__':
    main()
