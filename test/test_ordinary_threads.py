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
Threads left out of the loop's realtime set-up (the live view's) keep their CPUs and policy.

Each check runs in a child process (pinning and SCHED_FIFO act on the whole
process): two idle threads, one named to :func:`keep_ordinary`, then
:func:`pin_to_cpu` and :func:`middleware_scheduling`; the kernel's own view of
each thread (``os.sched_getaffinity``, ``os.sched_getscheduler``) is compared.
"""

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import json, os, sys, threading
from dob_servo.runtime import realtime
action = sys.argv[1]
stop = threading.Event()
threads = [threading.Thread(target=stop.wait) for _ in range(2)]
for thread in threads:
    thread.start()
kept, other = (thread.native_id for thread in threads)
realtime.keep_ordinary([kept])
before = sorted(os.sched_getaffinity(kept))
if action == 'pin':
    cpu = max(os.sched_getaffinity(0))
    pinned, status = realtime.pin_to_cpu(cpu)
    result = {'ok': pinned, 'status': status, 'cpu': cpu, 'before': before,
              'kept': sorted(os.sched_getaffinity(kept)),
              'other': sorted(os.sched_getaffinity(other))}
else:
    status = realtime.middleware_scheduling(1)
    result = {'ok': 'SCHED_FIFO 1' in status, 'status': status,
              'kept': os.sched_getscheduler(kept), 'other': os.sched_getscheduler(other)}
stop.set()
print(json.dumps(result))
"""


def run_child(action):
    """Run the child with `action`; return its JSON line."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run(['nice', '-n', '19', sys.executable, '-c', CHILD, action],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 0, f'child failed:\n{proc.stdout}{proc.stderr}'
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_pinning_leaves_the_kept_thread_on_its_cpus():
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip('one CPU: pinning changes nothing')
    result = run_child('pin')
    assert result['ok'], f"not pinned: {result['status']}"
    assert result['other'] == [result['cpu']], 'the other thread is on ' + str(result['other'])
    assert result['kept'] == result['before'], \
        f"the kept thread moved from {result['before']} to {result['kept']}"


def test_middleware_scheduling_leaves_the_kept_thread_ordinary():
    result = run_child('raise')
    if not result['ok']:
        pytest.skip(f"SCHED_FIFO not permitted here: {result['status']}")
    assert result['other'] == os.SCHED_FIFO, f"the other thread's policy {result['other']}"
    assert result['kept'] == os.SCHED_OTHER, f"the kept thread's policy {result['kept']}"
