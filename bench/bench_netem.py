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
``scripts/netns_loop.sh`` runs the 8-s sine disturbance (3 V at 1 Hz) in realtime,
``--repeats`` times (default 3) with pid and with pid_dob (``dob.input: applied``)
in turn, the controller in the other namespace, the sources publishing 0.5 s ahead
(``bench/netem_sources.yaml``). The delay is tc netem on the veth
where the kernel has sch_netem, otherwise ``--link tun`` (scripts/tun_delay.py, in
user space). Every run keeps: the amplitude of y at 1 Hz (``core.metrics.fit_sine``,
whole periods after 4 s) and the sanity fields of ``bench/run_sanity.py`` (the
applied disturbance's fitted amplitude, plant states against steps, fit residual,
max |y|, the plant's and controller's fault counters), the plant's command age
p5/p50/p99 (periods of 1 ms, its stats_file), the host's load average before and
after, and the offline amplitude of the same controller (``core.simulate``, the
applied-input DOB) at a constant delay of the run's median command age. Each cell
keeps the median and range of its repeats. Run as root, inside the .venv:
``python bench/bench_netem.py``; writes ``bench/results/netem.json``, whose tables
``bench/tables.py`` makes (and refuses where a run fails a plausibility rule).
Runs in a scratch directory it removes.
"""

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)

__all__ = ['age_percentile', 'measure', 'main', 'offline_amplitude', 'run_once']

FREQUENCY_HZ = 1.0
T_MIN = 4.0
DISTURBANCE_V = 3.0  # config/experiments/sine_disturbance.yaml
STEPS = 8000  # 8 s at 1 kHz
#: Fields of a run printed as it ends.
SHOWN = ('amplitude_rad', 'disturbance_amplitude_V', 'plant_states', 'steps',
         'command_age_p50_periods', 'missed_percent', 'offline_amplitude_rad')
NETNS_LOOP = os.path.join(REPO, 'scripts', 'netns_loop.sh')
#: The sources' lookahead for these runs (0.5 s).
SOURCES_PARAMS = os.path.join(HERE, 'netem_sources.yaml')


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


def run_once(scratch, delay_ms, link, controller, repeat):
    """Run one 8-s experiment; return its record: timing, link, load and sanity fields."""
    from provenance import load_average
    from run_sanity import run_sanity
    from dob_servo.core.errors import DobServoError
    out = os.path.join(scratch, f'{link}_{delay_ms}ms_{controller}_{repeat}')
    load_before = load_average()
    proc = subprocess.run(['bash', NETNS_LOOP, '--delay-ms', str(delay_ms), '--link', link,
                           '--params-file', SOURCES_PARAMS, 'sine_disturbance', controller,
                           out],
                          capture_output=True, text=True)
    if proc.returncode != 0 and not os.path.exists(f'{out}.stats.json'):
        raise SystemExit(f'bench_netem: {link} {delay_ms} ms {controller} failed '
                         f'({proc.returncode}):\n{proc.stdout}\n{proc.stderr}')
    with open(f'{out}.stats.json', encoding='utf-8') as handle:
        stats = json.load(handle)
    with open(f'{out}.netns.json', encoding='utf-8') as handle:
        link_report = json.load(handle)
    with open(f'{out}.log', encoding='utf-8') as handle:
        log_text = handle.read()
    counts = stats.get('command_age_counts', {})
    record = {'repeat': repeat, 'load_average_before': load_before,
              'load_average_after': load_average(),
              'command_age_p5_periods': age_percentile(counts, 5),
              'command_age_p50_periods': stats.get('command_age_p50_periods'),
              'command_age_p99_periods': stats.get('command_age_p99_periods'),
              'command_age_counts': counts,
              'missed_percent': stats.get('missed_percent'),
              'tun_delay': link_report.get('tun_delay'),
              'link_packets': [link_report.get('plant_link_tx_packets'),
                               link_report.get('plant_link_rx_packets')]}
    record['exit_code'] = proc.returncode  # 1: e.g. the recorder lost messages (in the log)
    try:
        record.update(run_sanity(out, stats, log_text, FREQUENCY_HZ, T_MIN, DISTURBANCE_V,
                                 STEPS))
    except DobServoError as error:  # a bag without the states: the rules refuse the run
        record['sanity_error'] = str(error)
        return record
    median_age = int(round(min(record['command_age_p50_periods'], 50)))
    record['offline_delay_steps'] = median_age
    record['offline_amplitude_rad'] = offline_amplitude(controller, median_age)
    if controller == 'pid_dob':  # both controllers at this run's median age
        record['offline_attenuation'] = (offline_amplitude('pid', median_age)
                                         / record['offline_amplitude_rad'])
    return record


def offline_amplitude(controller, delay_steps):
    """Return the offline 1-Hz amplitude (rad) of `controller` (applied-input DOB) at a delay."""
    from dob_servo.core.config import paper_experiment
    from dob_servo.core.simulate import steady_sine_amplitude
    base = paper_experiment('sine_disturbance', controller)
    if controller == 'pid_dob':
        base = dataclasses.replace(base, controller=dataclasses.replace(
            base.controller, dob_input='applied'))
    return steady_sine_amplitude(dataclasses.replace(base, delay_steps=delay_steps),
                                 FREQUENCY_HZ, T_MIN)


def measure(delays_ms, link, scratch, repeats):
    """Return the cells, one per delay: `repeats` runs of pid and of pid_dob, interleaved."""
    from tables import netem_cell_summary
    cells = []
    for delay_ms in delays_ms:
        cell = {'delay_ms_one_way': delay_ms, 'round_trip_ms': 2 * delay_ms, 'link': link,
                'runs': {'pid': [], 'pid_dob': []}}
        for repeat in range(repeats):
            for controller in ('pid', 'pid_dob'):
                record = run_once(scratch, delay_ms, link, controller, repeat)
                cell['runs'][controller].append(record)
                shown = {k: record.get(k) for k in SHOWN + ('sanity_error',)}
                print(json.dumps({'delay_ms': delay_ms, 'controller': controller,
                                  'repeat': repeat, **shown}), flush=True)
        cell['summary'] = netem_cell_summary(cell)
        cells.append(cell)
    return cells


def main():
    """Measure and write bench/results/netem.json."""
    from provenance import provenance, write_result_json
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--delays-ms', type=float, nargs='*', default=[0, 1, 2, 5])
    parser.add_argument('--repeats', type=int, default=3,
                        help='runs of each controller per delay (default 3)')
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'netem.json'))
    args = parser.parse_args()
    if args.repeats < 1:
        raise SystemExit(f'bench_netem: --repeats must be >= 1, got {args.repeats}')
    if os.geteuid() != 0:
        raise SystemExit('bench_netem: needs root (network namespaces)')
    meta = provenance()
    with tempfile.TemporaryDirectory(prefix='bench_netem_') as scratch:
        link = 'veth' if netem_available(scratch) else 'tun'
        cells = measure([int(d) if d == int(d) else d for d in args.delays_ms], link, scratch,
                        args.repeats)
    results = {'benchmark': 'realtime loop across two network namespaces with a delay',
               'provenance': meta, 'experiment': 'sine_disturbance', 'mode': 'realtime',
               'dob_input': 'applied', 'frequency_hz': FREQUENCY_HZ, 'fit_after_s': T_MIN,
               'disturbance_amplitude_V': DISTURBANCE_V, 'steps': STEPS,
               'repeats': args.repeats,
               'offline_dob_zero_delay_amplitude_rad': offline_amplitude('pid_dob', 0),
               'delay': ('tc netem on the veth, each way' if link == 'veth' else
                         'scripts/tun_delay.py (user space; no sch_netem in this kernel), '
                         'each way'),
               'cells': cells}
    write_result_json(args.output, results, 'bench_netem')


if __name__ == '__main__':
    main()
