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
Realtime stepping: thread scheduling and the wait for an absolute deadline (no ROS).

The plant's stepping thread and ``bench/bench_timer_floor.py`` share this code,
so the benchmark measures the very loop the plant runs.
"""

import ctypes
import os
import time

__all__ = ['lock_memory', 'MCL_CURRENT', 'MCL_FUTURE', 'middleware_scheduling', 'pin_to_cpu',
           'REALTIME_CONTROLLER_PRIORITY', 'REALTIME_EXECUTOR_PRIORITY',
           'REALTIME_MIDDLEWARE_NICE', 'REALTIME_PRIORITY', 'realtime_scheduling',
           'REALTIME_SPIN_NS', 'REALTIME_SWITCH_INTERVAL', 'wait_for_deadline']

#: SCHED_FIFO priority of the stepping thread (when permitted).
REALTIME_PRIORITY = 80
#: The executor thread shares the GIL with the stepping thread: preempted by
#: ordinary load while it holds the GIL, it would stall the stepping thread.
REALTIME_EXECUTOR_PRIORITY = 70
#: The controller's executor thread in realtime runs (``realtime_priority``; set by
#: scripts/run_experiment.sh and bench_realtime): below the plant's threads.
REALTIME_CONTROLLER_PRIORITY = 60
#: The middleware's threads (Fast DDS receive, event, discovery) of the plant and the
#: controller once the loop runs (``middleware_scheduling``): every sample of the
#: control path passes a receive thread, which ordinary load (two CPU hogs, other
#: jobs) would otherwise hold up for hundreds of ms. Not from the start: under
#: SCHED_FIFO, Fast DDS start-up spins and starved this 2-CPU machine.
REALTIME_MIDDLEWARE_NICE = -20
#: Busy-wait this long before each deadline (ns): sleeping closer overshoots by
#: the timer slack.
REALTIME_SPIN_NS = 100_000
#: The interpreter's thread switch interval (s); the default 5 ms would let the
#: executor thread hold the GIL for that long.
REALTIME_SWITCH_INTERVAL = 1e-4


#: mlockall(2) flags: the pages mapped now, and those mapped later.
MCL_CURRENT = 1
MCL_FUTURE = 2


def lock_memory():
    """
    Lock the process's pages in RAM (``mlockall(MCL_CURRENT | MCL_FUTURE)``).

    A page the kernel reclaims (page cache, or ``pageout`` by DAMON, which this
    machine runs) costs a major fault of milliseconds when next touched, in any
    thread. Needs root or a large enough RLIMIT_MEMLOCK.

    Returns
    -------
    locked : bool
        Whether the pages are locked.
    status : str
        What happened, for the log and the statistics.

    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            return True, 'memory locked (mlockall)'
        return False, f'memory not locked: {os.strerror(ctypes.get_errno())}'
    except (AttributeError, OSError) as error:
        return False, f'memory not locked: {error}'


def pin_to_cpu(cpu):
    """
    Pin every thread of the process to one CPU; the threads it starts later inherit it.

    Each vCPU of a shared VM stalls on its own now and then (the host runs something
    else there); a thread that may run on any CPU, or waits for the GIL held by one
    that may, suffers the stalls of all of them. On this machine CPU 0 also takes
    every device interrupt.

    Parameters
    ----------
    cpu : int
        The CPU, one of ``os.sched_getaffinity(0)``.

    Returns
    -------
    pinned : bool
        Whether the threads are pinned.
    status : str
        What happened, for the log and the statistics.

    """
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        return False, f'not pinned: CPU {cpu} is not available (allowed: {allowed})'
    for tid in os.listdir('/proc/self/task'):
        try:
            os.sched_setaffinity(int(tid), {cpu})
        except ProcessLookupError:  # the thread ended meanwhile
            pass
        except OSError as error:
            return False, f'not pinned: {error}'
    return True, f'pinned to CPU {cpu}'


def realtime_scheduling(priority, tid=0):
    """Make a thread (0: the calling one) SCHED_FIFO if permitted; return the policy's name."""
    try:
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError):
        return 'SCHED_OTHER (SCHED_FIFO not permitted)'
    return f'SCHED_FIFO {priority}'


def middleware_scheduling(nice=REALTIME_MIDDLEWARE_NICE):
    """
    Give every SCHED_OTHER thread of the process the nice value `nice` if permitted.

    Called once the loop runs (after discovery) by a thread already raised: the
    threads left at ordinary scheduling are the middleware's, and those it starts
    later inherit it from their creator. They stay SCHED_OTHER: their time does
    not count against the kernel's realtime budget (``sched_rt_runtime_us``, 95 %
    of each CPU), which the stepping and executor threads need. As SCHED_FIFO 50
    they pushed a slow host past it, and the kernel stopped every realtime thread
    for the rest of its second: stalls of 30-57 ms, the command zeroed by the
    plant's watchdog. At nice -20 they still run first among ordinary threads
    (86 times the weight of a CPU hog's nice 0).

    Returns
    -------
    str
        What happened, for the log and the statistics.

    """
    raised = 0
    for tid in os.listdir('/proc/self/task'):
        try:
            if os.sched_getscheduler(int(tid)) != os.SCHED_OTHER:
                continue
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)
            raised += 1
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except (AttributeError, OSError) as error:
            return f'middleware threads at their nice value (nice {nice} not permitted: {error})'
    return f'{raised} middleware thread(s) SCHED_OTHER nice {nice}'


def wait_for_deadline(deadline, period, spin_ns=REALTIME_SPIN_NS, clock=time.monotonic_ns):
    """
    Sleep, then spin, until the monotonic clock reaches `deadline`.

    Parameters
    ----------
    deadline : int
        Absolute time to wake, ``time.monotonic_ns`` scale (ns).
    period : int
        The step period (ns).
    spin_ns : int
        Busy-wait this long before the deadline instead of sleeping (ns).
    clock : callable
        The clock (ns).

    Returns
    -------
    now : int
        The time of waking (ns), >= `deadline`.
    deadline : int
        The deadline of this step: `deadline`, moved on by the periods skipped
        when waking more than a period late (one late step, no burst).
    skipped : int
        The whole periods skipped.

    """
    remaining = deadline - spin_ns - clock()
    if remaining > 0:
        time.sleep(remaining * 1e-9)
    now = clock()
    while now < deadline:
        now = clock()
    skipped = (now - deadline) // period
    return now, deadline + skipped * period, skipped
