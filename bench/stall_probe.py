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
A witness of CPU stalls and the floor in the same run: one process per CPU, 1-kHz deadlines.

Pinned to one CPU, it wakes at the absolute deadlines start + k ms with the
plant's own ``wait_for_deadline`` (sleeping only, no spin: it must not take the
CPU from the loop it watches), at SCHED_FIFO just under the plant's stepping
thread when permitted, so no ordinary process can hold it off. An interval
longer than ``--threshold-ms`` means that this CPU ran nothing of this guest's
user space (the hypervisor descheduled the vCPU, or the kernel was busy there).
``bench_realtime`` and the tests start one per CPU beside the nodes
(:class:`StallWitnesses`): a stall that a witness saw too is the host's, one no
witness saw is the loop's own (``dob_servo.core.timing_rules.host_stall``); and
the witnesses' missed periods, sum(max(round(interval / 1 ms) - 1, 0)) as for
the plant and ``bench_timer_floor``, are the machine's floor measured during the
run itself, under the same host stalls.

Run: ``python bench/stall_probe.py --cpu 0`` (inside the .venv); on SIGTERM or
SIGINT it prints ``{"cpu": ..., "scheduling": ..., "gaps": [[end_ns, ms], ...],
"periods": ..., "missed_periods": ..., "missed_percent": ...}`` (CLOCK_MONOTONIC
ends) as one JSON line and exits 0.
"""

import argparse
from array import array
import json
import os
import signal
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from dob_servo.core.timing_rules import host_stall, timer_floor_statistics  # noqa: E402
from dob_servo.runtime.realtime import REALTIME_PRIORITY, realtime_scheduling  # noqa: E402
from dob_servo.runtime.realtime import wait_for_deadline  # noqa: E402

#: Below the plant's stepping thread, above every other thread of the nodes.
PROBE_PRIORITY = REALTIME_PRIORITY - 1
PERIOD_NS = 1_000_000


class StallWitnesses:
    """
    One stall probe process per CPU this process may use, for the length of a run.

    Their gaps (intervals over 2 ms in which a SCHED_FIFO process on that CPU did
    not run) tell a stall of the host from one of the loop's own (:meth:`host_stall`).

    Parameters
    ----------
    env : dict, optional
        The probes' environment (this process's by default).

    """

    def __init__(self, env=None):
        self.procs = [subprocess.Popen([sys.executable, os.path.abspath(__file__),
                                        '--cpu', str(cpu)], env=env, stdout=subprocess.PIPE,
                                       stdin=subprocess.DEVNULL, text=True)
                      for cpu in sorted(os.sched_getaffinity(0))]
        self.gaps = {}
        self.scheduling = {}
        self.floors = {}

    def stop(self):
        """Stop every witness (SIGTERM, by PID) and collect its gaps."""
        for proc in self.procs:
            proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                out, _ = proc.communicate(timeout=10.0)
                report = json.loads(out)
            except (subprocess.TimeoutExpired, ValueError):
                proc.kill()
                proc.communicate()
                continue
            self.gaps[report['cpu']] = report['gaps']
            self.scheduling[report['cpu']] = report['scheduling']
            self.floors[report['cpu']] = {key: report[key] for key in (
                'periods', 'missed_periods', 'missed_percent')}

    def floor_missed_percent(self):
        """Return the witnesses' mean missed-period rate (%): the floor during the run."""
        rates = [floor['missed_percent'] for floor in self.floors.values()]
        return sum(rates) / len(rates) if rates else None

    def longest_gap_ms(self, start_ns, end_ns):
        """Return ``{cpu: the longest gap overlapping start_ns..end_ns (ms), 0 if none}``."""
        return {cpu: max([ms for end, ms in gaps
                          if end > start_ns and end - ms * 1e6 < end_ns], default=0.0)
                for cpu, gaps in self.gaps.items()}

    def host_stall(self, start_ns, end_ns):
        """Return whether a witness saw the stall `start_ns`..`end_ns` (monotonic ns)."""
        return host_stall(self.gaps, start_ns, end_ns)


def main(argv=None):
    """Watch one CPU until SIGTERM or SIGINT, then print the gaps and missed periods as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--cpu', type=int, required=True, help='CPU to pin to')
    parser.add_argument('--threshold-ms', type=float, default=2.0,
                        help='record intervals longer than this (ms)')
    opts = parser.parse_args(argv)
    stop = []
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: stop.append(True))
    os.sched_setaffinity(0, {opts.cpu})
    scheduling = realtime_scheduling(PROBE_PRIORITY)
    threshold_ns = int(opts.threshold_ms * 1e6)
    gaps = []
    intervals = array('q')
    deadline = last = time.monotonic_ns()
    while not stop:
        now, deadline, _ = wait_for_deadline(deadline + PERIOD_NS, PERIOD_NS, spin_ns=0)
        intervals.append(now - last)
        if now - last > threshold_ns:
            gaps.append([now, (now - last) / 1e6])
        last = now
    # The floor's own statistics (missed = sum(max(round(interval / dt) - 1, 0))).
    floor = timer_floor_statistics(intervals, PERIOD_NS) if intervals else \
        {'periods': 0, 'missed_periods': 0, 'missed_percent': 0.0}
    print(json.dumps({'cpu': opts.cpu, 'scheduling': scheduling, 'gaps': gaps,
                      'periods': floor['periods'], 'missed_periods': floor['missed_periods'],
                      'missed_percent': floor['missed_percent']}), flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
