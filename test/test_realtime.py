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

"""wait_for_deadline: never wakes early, and a late wake skips whole periods (no burst)."""

import time

from dob_servo.runtime.realtime import wait_for_deadline
import pytest


def scripted_clock(readings):
    """Return a clock that gives `readings` (ns) in turn."""
    values = iter(readings)
    return lambda: next(values)


@pytest.mark.parametrize('late, skipped', [(0, 0), (999, 0), (1000, 1), (2500, 2)])
def test_late_wake_moves_deadline_by_whole_periods(late, skipped):
    period, deadline = 1000, 10_000
    clock = scripted_clock([deadline + late, deadline + late])  # already past: no sleep
    now, new_deadline, got = wait_for_deadline(deadline, period, spin_ns=100, clock=clock)
    assert now == deadline + late, f'woke at {now}, the clock said {deadline + late}'
    assert got == skipped, f'{late} ns late must skip {skipped} periods, got {got}'
    assert new_deadline == deadline + skipped * period, \
        f'the deadline must move by the skipped periods: {new_deadline}'
    assert 0 <= now - new_deadline < period, 'lateness after the skip must be under a period'


def test_spins_until_the_deadline():
    deadline = 10_000
    clock = scripted_clock([deadline, deadline - 50, deadline - 10, deadline + 3])
    now, new_deadline, skipped = wait_for_deadline(deadline, 1000, spin_ns=100, clock=clock)
    assert (now, new_deadline, skipped) == (deadline + 3, deadline, 0), \
        f'must spin past the early readings: {(now, new_deadline, skipped)}'


def test_real_clock_never_wakes_early():
    deadline = time.monotonic_ns() + 2_000_000
    now, _, _ = wait_for_deadline(deadline, 1_000_000)
    assert now >= deadline, f'woke {deadline - now} ns early'


LOCK_AND_REPORT = """
from dob_servo.runtime.realtime import lock_memory
locked, status = lock_memory()
locked_kb = [line.split()[1] for line in open('/proc/self/status') if line.startswith('VmLck')]
print(locked)
print(status)
print(locked_kb[0] if locked_kb else 'none')
"""


def test_lock_memory_locks_pages_or_says_why_not():
    """mlockall: VmLck > 0 after 'memory locked'; otherwise a reason and nothing locked."""
    import subprocess
    import sys
    done = subprocess.run([sys.executable, '-c', LOCK_AND_REPORT], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, f'lock_memory raised: {done.stderr}'
    locked, status, locked_kb = done.stdout.strip().splitlines()[-3:]
    assert locked == str(status == 'memory locked (mlockall)'), \
        f'the flag ({locked}) must match the status {status!r}'
    if locked == 'True':
        assert locked_kb != 'none' and int(locked_kb) > 10_000, \
            f'reported locked, but VmLck is {locked_kb} kB'
    else:
        assert status.startswith('memory not locked: '), f'unexpected status {status!r}'
        assert locked_kb in ('none', '0'), f'not locked, yet VmLck is {locked_kb} kB'


PIN_AND_REPORT = """
import json, os, threading
from dob_servo.runtime.realtime import pin_to_cpu
cpu = max(os.sched_getaffinity(0))
before = sorted(os.sched_getaffinity(0))
refused = pin_to_cpu(4095)
after_refusal = sorted(os.sched_getaffinity(0))
release = threading.Event()
early = threading.Thread(target=release.wait)
early.start()
pinned = pin_to_cpu(cpu)
late = threading.Thread(target=release.wait)
late.start()
threads = {tid: sorted(os.sched_getaffinity(int(tid))) for tid in os.listdir('/proc/self/task')}
release.set()
print(json.dumps({'cpu': cpu, 'before': before, 'refused': refused,
                  'after_refusal': after_refusal, 'pinned': pinned, 'threads': threads}))
"""


def test_pin_to_cpu_pins_every_thread_and_refuses_a_missing_cpu():
    """pin_to_cpu: all threads, those started before and after, on the CPU; 4095 refused."""
    import json
    import subprocess
    import sys
    done = subprocess.run([sys.executable, '-c', PIN_AND_REPORT], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, f'pin_to_cpu raised: {done.stderr}'
    report = json.loads(done.stdout.strip().splitlines()[-1])
    refused, cpu, threads = report['refused'], report['cpu'], report['threads']
    assert refused[0] is False, f'CPU 4095 was accepted: {refused}'
    assert refused[1].startswith('not pinned: CPU 4095 is not available'), \
        f'unclear refusal: {refused[1]!r}'
    assert report['after_refusal'] == report['before'], 'a refused pin changed the affinity'
    assert report['pinned'] == [True, f'pinned to CPU {cpu}'], report['pinned']
    assert len(threads) >= 3, f'expected main, early and late: {threads}'
    assert all(cpus == [cpu] for cpus in threads.values()), \
        f'a thread is not on CPU {cpu}: {threads}'
