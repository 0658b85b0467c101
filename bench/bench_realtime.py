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
Realtime mode at 1 kHz: period error, missed periods and command age of the plant.

Runs the four real executables (``sine_disturbance/pid_dob``, no recorder; the
sources at nice 19, as ``scripts/run_experiment.sh`` starts them without one) with
``-p mode:=realtime -p duration:=60 -p stats_file:=...`` on the plant, then the
plant alone, and reads the plant's statistics (``RealtimeStepper.stats``, in the
``stats_file``): the error |period - dt| of the intervals between steps (p50, p99, max),
``missed_periods`` = sum(max(round(period / dt) - 1, 0)), ``late_periods``
(intervals > 1.5 dt), ``lost_periods`` = round(wall / dt) - steps (the plant
stops after ``duration / dt`` steps, so every skipped deadline lengthens the
run), and the age of the command each step used, in periods (0: the answer to
that step's joint state; the paper's DOB with tau = 1 ms tolerates 1, not 2).
The target uses the larger of missed and lost. ``step_work`` is the stepping
thread's time per step (it takes the inputs itself), ``host_steal_ms`` the
steal time /proc/stat counted during the run (the hypervisor running other
guests on these CPUs), sampled every 10 ms, and ``stalls_over_5_ms`` the
plant's intervals longer than 5 ms with the largest steal time of one CPU
during each (10-ms ticks, so +-10 ms). ``witness_gap_ms`` of a stall is, for
each CPU, the longest gap its :mod:`stall_probe` (a SCHED_FIFO process pinned
there, waking every 1 ms) saw during the stall: a stall every witness saw too
(over half its length) is the host's, counted in
``stalls_over_5_ms_every_witness_saw``, as :mod:`stall_probe` defines it.
``missed_in_gaps_every_witness_saw`` counts the missed periods of the late
intervals (over 1.5 dt) that are such host stalls, ``missed_in_witness_gaps``
those that overlap a gap of any one witness (a looser count), against
``missed_in_late_intervals`` of them all, and
``witness_gap_time_percent`` is the share of the run each witness spent in gaps
(what chance alone would give). The controller's ``non_finite``
fault count (diverged loop: reset and hold) comes from its closing summary.
Targets: p99 period error < 0.2 ms, < 0.1 % missed, on the medians of
``--repeats`` runs of the full loop (stalls of the shared host make single runs
scatter). Results go to ``bench/results/realtime.json``.

The nodes run under ordinary scheduling; the plant raises its own stepping and
executor threads to SCHED_FIFO when permitted, and holds the CPU latency request
``cpu_latency_us`` of ``config/paper.yaml`` (0 us: idle CPUs poll; its status is in
``plant_stats.cpu_latency``); the controller gets ``realtime_priority`` 60, as
``scripts/run_experiment.sh`` gives it in realtime. ``bench_timer_floor.py``
measures the machine's floor: the same stepping loop without ROS, with and
without that request. (Running every node under SCHED_FIFO, inherited from this
process, was tried and removed: the nodes spun at ~95 % CPU in start-up and
starved the 2-CPU machine for minutes.)

With ``--composed`` the full loop is the composed ``servo`` (the four nodes in one
process, the control path by direct calls). The targets are then a command age
p99 <= 1 period and a median missed-period rate <= 2x the median of the floor
measured during each run: the witnesses' own missed periods (:mod:`stall_probe`,
the floor's absolute-deadline loop on each CPU, sleeping only; the mean of the
CPUs), under the same host stalls as the loop. Before each repeat this process
also runs ``bench_timer_floor``'s loop (holding the CPU latency request at 0 us)
for as long, reported beside it as ``floor_before``: its window sees other host
stalls than the loop's (``bench/results/realtime_composed.json``).

``--hogs N`` runs N CPU-bound processes beside each full-loop run (results in
``realtime[_composed]_Nhogs.json``); ``round_trip`` sets each run's command age p99
against the round trip the plant's self-check measured in that run (target for
separate processes: at most 2 periods above it).

Run: ``python bench/bench_realtime.py [--duration 60] [--repeats 3] [--hogs N]
[--domain N] [--composed]`` (inside the .venv).
"""

import argparse
import ast
import bisect
from operator import itemgetter
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_lockstep import bench_env, RESULTS, run_loop, write_result  # noqa: E402
from bench_timer_floor import DT_NS  # noqa: E402
from dob_servo.core.timing_rules import timer_floor_statistics, witness_saw  # noqa: E402
from dob_servo.runtime.cpu_latency import CpuLatencyRequest  # noqa: E402
from dob_servo.runtime.host_probe import timer_floor_loop  # noqa: E402
from dob_servo.runtime.realtime import REALTIME_CONTROLLER_PRIORITY  # noqa: E402
from stall_probe import StallWitnesses  # noqa: E402

TARGET_P99_MS = 0.2
TARGET_MISSED_PERCENT = 0.1
#: Composed loop, idle host: command age p99 (periods) and missed periods over the floor's.
TARGET_COMPOSED_AGE_P99 = 1
TARGET_COMPOSED_MISSED_OVER_FLOOR = 2.0
DT = 1e-3
PLANT_KEYS = ('period_error_p50_ms', 'period_error_p99_ms', 'period_error_max_ms',
              'deadline_lateness_p99_ms', 'deadline_lateness_max_ms', 'late_periods',
              'missed_periods', 'lost_periods', 'command_age_p50_periods',
              'command_age_p99_periods', 'command_age_max_periods',
              'steps_command_older_than_1_period', 'command_age_counts', 'step_work_p99_ms',
              'step_work_max_ms', 'scheduling')


def controller_faults(log):
    """Return the controller's closing fault counters from the loop log ({} if none)."""
    match = re.search(r'\[controller\] (\d+) steps; faults (\{[^}]*\})', log)
    if not match:
        return {}
    faults = ast.literal_eval(match.group(2))
    faults['steps'] = int(match.group(1))
    return faults


def cpu_steal_ms():
    """
    Return the steal time of each CPU, the hypervisor running other guests on it (ms).

    Returns
    -------
    list of float or None
        ``[total, cpu0, cpu1, ...]`` from ``/proc/stat`` (10-ms ticks), None if
        unreadable.

    """
    try:
        with open('/proc/stat', encoding='ascii') as handle:
            lines = [line.split() for line in handle if line.startswith('cpu')]
        tick_ms = 1e3 / os.sysconf('SC_CLK_TCK')
        return [int(fields[8]) * tick_ms for fields in lines]
    except (OSError, IndexError, ValueError):
        return None


class StealSampler(threading.Thread):
    """Sample :func:`cpu_steal_ms` every `interval` s with CLOCK_MONOTONIC stamps (ns)."""

    def __init__(self, interval=0.01):
        super().__init__(name='steal_sampler', daemon=True)
        self.interval = interval
        self.samples = []
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            steal = cpu_steal_ms()
            if steal is None:
                return
            self.samples.append((time.monotonic_ns(), steal))
            self.stop.wait(self.interval)

    def total_ms(self):
        """Return the steal time of all CPUs over the samples (ms), None if none."""
        if len(self.samples) < 2:
            return None
        return self.samples[-1][1][0] - self.samples[0][1][0]

    def worst_cpu_ms(self, start_ns, end_ns):
        """Return the largest steal of one CPU from `start_ns` to `end_ns` (ms, +-1 sample)."""
        margin = self.interval * 1e9
        first = bisect.bisect_left(self.samples, start_ns - margin, key=itemgetter(0))
        last = bisect.bisect_right(self.samples, end_ns + margin, key=itemgetter(0))
        inside = [steal for _, steal in self.samples[first:last]]
        if len(inside) < 2:
            return None
        return max(b - a for a, b in zip(inside[0][1:], inside[-1][1:]))


def start_ns(interval):
    """Return where a late interval (``{'end_monotonic_ns', 'period_ms'}``) began (ns)."""
    return interval['end_monotonic_ns'] - interval['period_ms'] * 1e6


def missed_in(interval):
    """Return the periods a late interval (``{'period_ms': ...}``) missed."""
    return max(round(interval['period_ms'] / (DT * 1e3)) - 1, 0)


def timer_floor(duration):
    """Run the bare stepping loop (no ROS, CPU latency request 0 us); return its statistics."""
    with CpuLatencyRequest(0) as request:
        periods, policy = timer_floor_loop(int(duration * 1e9 / DT_NS), DT_NS)
    stats = timer_floor_statistics(periods, DT_NS)
    stats.update(scheduling=policy, cpu_latency=request.status)
    return stats


def measure(duration, env, peers, composed=False):
    """Run the realtime loop (or the plant alone; `composed`: ``servo``) once; return it."""
    workdir = tempfile.mkdtemp(prefix='bench_realtime_')
    sampler = StealSampler()
    sampler.start()
    witnesses = StallWitnesses(env)
    try:
        code, stats, log = run_loop(['mode:=realtime', f'duration:={duration}'], env,
                                    workdir, timeout=120.0 + 3.0 * duration, peers=peers,
                                    composed=composed and peers)
    finally:
        witnesses.stop()
        sampler.stop.set()
        sampler.join()
    if code != 0 or 'period_error_p99_ms' not in stats:
        raise SystemExit(f'bench_realtime: plant exited with {code}:\n{log[-3000:]}')
    errors = [line for line in log.splitlines() if '] error:' in line]
    if errors:
        # A peer that stopped (e.g. a controller in another mode) leaves the plant's
        # figures meaningless: command ages of the last command it sent.
        raise SystemExit('bench_realtime: a node stopped with an error:\n' + '\n'.join(errors))
    steps = stats['steps']
    missed = max(stats['lost_periods'], stats['missed_periods'])
    missed_percent = 100.0 * missed / (steps + stats['lost_periods'])
    stalls = stats.get('longest_periods', [])
    for stall in stalls:
        end = stall['end_monotonic_ns']
        stall['worst_cpu_steal_ms'] = sampler.worst_cpu_ms(start_ns(stall), end)
        stall['witness_gap_ms'] = witnesses.longest_gap_ms(start_ns(stall), end)
    long_stalls = [s for s in stalls if s['period_ms'] > 5.0]
    # The host's stalls (core.timing_rules.witness_saw, as bench/stall_probe.py): one
    # witness saw a gap over half the stall's length; `hosts`: every witness did.
    witnessed = [s for s in stalls if witnesses.host_stall(start_ns(s), s['end_monotonic_ns'])]
    hosts = [s for s in stalls if witnesses.gaps and all(
        witness_saw(gaps, start_ns(s), s['end_monotonic_ns'])
        for gaps in witnesses.gaps.values())]
    nodes = 'plant, controller, reference, disturbance' if peers else 'plant alone'
    if composed and peers:
        nodes += ' (composed: one servo process)'
    result = {'nodes': nodes,
              'host_steal_ms': sampler.total_ms(),
              'stalls_over_5_ms': long_stalls,
              'stalls_over_5_ms_every_witness_saw': sum(1 for s in long_stalls if s in hosts),
              'missed_in_late_intervals': sum(map(missed_in, stalls)),
              'missed_in_witness_gaps': sum(map(missed_in, witnessed)),
              'missed_in_gaps_every_witness_saw': sum(map(missed_in, hosts)),
              'witness_gap_time_percent': {
                  cpu: 100.0 * sum(ms for _, ms in gaps) / (1e3 * duration)
                  for cpu, gaps in witnesses.gaps.items()},
              'witness_scheduling': witnesses.scheduling,
              'witness_gaps_over_5_ms': {cpu: [ms for _, ms in gaps if ms > 5.0]
                                         for cpu, gaps in witnesses.gaps.items()},
              'witness_floors': witnesses.floors,
              'floor_during_run_missed_percent': witnesses.floor_missed_percent()}
    result.update({key: stats[key] for key in PLANT_KEYS if key in stats})
    result.update({
        'missed_percent': missed_percent,
        'target_p99_ms': TARGET_P99_MS,
        'target_missed_percent': TARGET_MISSED_PERCENT,
        'meets_p99_target': stats['period_error_p99_ms'] < TARGET_P99_MS,
        'meets_missed_target': missed_percent < TARGET_MISSED_PERCENT,
        'controller_faults': controller_faults(log) if peers else None,
        'plant_stats': stats,
    })
    return result


def round_trip_summary(repeats):
    """
    Return the command age p99 against the round trip the plant measured in the same runs.

    The plant's start-up self-check times the joint state -> command round trip
    (median of 200 pairs); a command cannot be younger than that. Target
    (separate processes): command age p99 <= round trip in periods + 2.
    """
    def median(values):
        return sorted(values)[len(values) // 2] if values else None
    trips, excess = [], []
    for run in repeats:
        check = (run.get('plant_stats') or {}).get('self_check') or {}
        trip = (check.get('round_trip') or {}).get('round_trip_p50_ms')
        age = run.get('command_age_p99_periods')
        if trip is None or age is None:
            continue
        periods = trip / check.get('period_ms', 1.0)
        trips.append(periods)
        excess.append(age - periods)
    return {'round_trip_p50_periods': [round(t, 3) for t in trips],
            'command_age_p99_minus_round_trip_periods': [round(e, 3) for e in excess],
            'median_excess_periods': median(excess),
            'meets_separate_target': median(excess) is not None and median(excess) <= 2.0}


def _ratio(value, floor):
    return value / floor if floor > 0 else (0.0 if value == 0 else float('inf'))


def composed_summary(repeats, floors):
    """
    Return the composed loop's targets against the timer floors of the same run.

    The target compares the median missed-period rate of the repeats with the
    median of the floor measured during each run (``floor_during_run_missed_percent``:
    the witnesses' own missed periods, under the same host stalls). The floor of
    ``bench_timer_floor`` measured just before each repeat is reported beside it:
    on a VM its 60-s windows see different host stalls than the loop's (0.002 to
    0.14 % here in one series), so a ratio to it is mostly the host's noise.
    """
    def median(values):
        return sorted(values)[len(values) // 2]
    missed = median([run['missed_percent'] for run in repeats])
    floor_before = median([run['missed_percent'] for run in floors])
    during = [run['floor_during_run_missed_percent'] for run in repeats]
    floor = median(during)
    ages = [run.get('command_age_p99_periods', float('inf')) for run in repeats]
    over_floor = _ratio(missed, floor)
    return {'timer_floor_repeats': floors, 'floor_before_missed_percent_median': floor_before,
            'missed_over_floor_before': _ratio(missed, floor_before),
            'floor_during_run_missed_percent': during,
            'floor_missed_percent_median': floor,
            'missed_percent': [run['missed_percent'] for run in repeats],
            'missed_percent_median': missed, 'missed_over_floor': over_floor,
            'target_missed_over_floor': TARGET_COMPOSED_MISSED_OVER_FLOOR,
            'meets_missed_target': over_floor <= TARGET_COMPOSED_MISSED_OVER_FLOOR,
            'command_age_p99_periods': ages, 'command_age_p99_median': median(ages),
            'target_command_age_p99': TARGET_COMPOSED_AGE_P99,
            'meets_age_target': median(ages) <= TARGET_COMPOSED_AGE_P99,
            'skipped_joint_states': [(run['controller_faults'] or {}).get(
                'skipped_joint_states') for run in repeats]}


def main():
    """Run the benchmark and write bench/results/realtime.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--duration', type=float, default=60.0, help='run length (s)')
    parser.add_argument('--output', default=os.path.join(RESULTS, 'realtime.json'))
    parser.add_argument('--domain', type=int, default=190 + os.getpid() % 40,
                        help='ROS_DOMAIN_ID (Fast DDS: at most 232)')
    parser.add_argument('--repeats', type=int, default=3,
                        help='runs of the full loop; the targets use their medians')
    parser.add_argument('--skip-plant-only', action='store_true',
                        help='do not also time the plant alone (the timer without load)')
    parser.add_argument('--hogs', type=int, default=0,
                        help='CPU-bound processes competing during the full-loop runs')
    parser.add_argument('--composed', action='store_true',
                        help='the full loop as one servo process, against the timer floor '
                             'measured before each repeat')
    opts = parser.parse_args()
    if opts.output == parser.get_default('output'):
        name = 'realtime_composed' if opts.composed else 'realtime'
        opts.output = os.path.join(
            RESULTS, f'{name}_{opts.hogs}hogs.json' if opts.hogs else f'{name}.json')
    env = bench_env(opts.domain)
    repeats, floors = [], []
    for repeat in range(opts.repeats):
        if opts.composed:
            floors.append(timer_floor(opts.duration))
            print(f"timer floor {repeat + 1}/{opts.repeats}: "
                  f"{floors[-1]['missed_percent']:.3f} % missed", flush=True)
        hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                for _ in range(opts.hogs)]
        try:
            repeats.append(measure(opts.duration, env, peers=True, composed=opts.composed))
        finally:
            for hog in hogs:
                hog.kill()
                hog.wait()
        print(f"full loop {repeat + 1}/{opts.repeats}: p99 "
              f"{repeats[-1]['period_error_p99_ms']:.3f} ms, "
              f"{repeats[-1]['missed_percent']:.3f} % missed (floor during the run "
              f"{repeats[-1]['floor_during_run_missed_percent']:.3f} %), command age p99 "
              f"{repeats[-1].get('command_age_p99_periods')} periods", flush=True)
    by_missed = sorted(repeats, key=lambda run: run['missed_percent'])
    runs = {'full_loop': by_missed[len(by_missed) // 2]}  # the median run, in full
    if not opts.skip_plant_only:
        runs['plant_only'] = measure(opts.duration, env, peers=False)
    full = runs['full_loop']
    p99 = sorted(run['period_error_p99_ms'] for run in repeats)[len(repeats) // 2]
    missed = full['missed_percent']
    result = {
        'benchmark': 'realtime plant at 1 kHz (stepping thread, absolute deadlines) with '
                     'controller, reference and disturbance (no recorder); the plant alone '
                     'for comparison',
        'experiment': 'sine_disturbance/pid_dob',
        'duration_s': opts.duration,
        'node_scheduling': 'SCHED_OTHER (the plant: stepping thread SCHED_FIFO 80, executor '
                           'thread SCHED_FIFO 70; the controller: executor thread SCHED_FIFO '
                           f'{REALTIME_CONTROLLER_PRIORITY} from the first joint state; when '
                           'permitted)',
        'repeats': opts.repeats,
        'full_loop_repeats': [{key: run.get(key) for key in (
            'period_error_p99_ms', 'period_error_max_ms', 'missed_percent',
            'command_age_p99_periods', 'steps_command_older_than_1_period', 'step_work_p99_ms',
            'host_steal_ms', 'stalls_over_5_ms', 'stalls_over_5_ms_every_witness_saw',
            'missed_in_late_intervals', 'missed_in_witness_gaps',
            'missed_in_gaps_every_witness_saw', 'witness_gap_time_percent',
            'witness_gaps_over_5_ms', 'witness_floors', 'floor_during_run_missed_percent')}
            for run in repeats],
        'load_average_1min_at_end': os.getloadavg()[0],
        'period_error_p50_ms': full['period_error_p50_ms'],
        'period_error_p99_ms': p99,
        'period_error_max_ms': full['period_error_max_ms'],
        'missed_percent': missed,
        'meets_p99_target': p99 < TARGET_P99_MS,
        'meets_missed_target': missed < TARGET_MISSED_PERCENT,
        'command_age_p99_periods': full.get('command_age_p99_periods'),
        'steps_command_older_than_1_period': full.get('steps_command_older_than_1_period'),
        'runs': runs,
    }
    result['hogs'] = opts.hogs
    result['round_trip'] = round_trip_summary(repeats)
    if opts.composed:
        result['composed'] = composed_summary(repeats, floors)
        print(f"composed: {result['composed']}", flush=True)
    print(f"round trip: {result['round_trip']}", flush=True)
    write_result(opts.output, result)
    for name, run in runs.items():
        print(f"bench_realtime {name}: period error p50 {run['period_error_p50_ms']:.3f} ms, "
              f"p99 {run['period_error_p99_ms']:.3f} ms (target < {TARGET_P99_MS}), "
              f"max {run['period_error_max_ms']:.3f} ms; missed {run['missed_periods']}, "
              f"lost {run['lost_periods']} ({run['missed_percent']:.3f} %, "
              f"target < {TARGET_MISSED_PERCENT} %)")
        if 'command_age_p50_periods' in run:
            print(f"  command age p50 {run['command_age_p50_periods']:.0f}, p99 "
                  f"{run['command_age_p99_periods']:.0f} periods; "
                  f"{run['steps_command_older_than_1_period']} steps older than 1 period; "
                  f"controller faults {run['controller_faults']}")
    print(f'bench_realtime: -> {opts.output}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
