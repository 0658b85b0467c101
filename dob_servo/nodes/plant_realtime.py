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
The plant's realtime stepping: a thread that steps at absolute wall-clock deadlines.

:class:`RealtimeStepper` owns the stepping thread, the command and disturbance
inputs it takes itself (as CDR bytes, from subscriptions the executor leaves
alone) and the timing statistics written to the plant's ``stats_file``.
"""

from array import array
from collections import deque
import gc
import resource
import sys
import threading
import time

from ..runtime.executor import poll_subscription, take_messages
from ..runtime.realtime import lock_memory, middleware_scheduling, pin_to_cpu
from ..runtime.realtime import REALTIME_EXECUTOR_PRIORITY, REALTIME_PRIORITY
from ..runtime.realtime import realtime_scheduling
from ..runtime.realtime import REALTIME_SPIN_NS, REALTIME_SWITCH_INTERVAL, wait_for_deadline

__all__ = ['RealtimeStepper', 'STALLS_KEPT']

#: Realtime statistics keep this many of the longest step intervals (longer than
#: 1.5 periods): every late one in an ordinary run.
STALLS_KEPT = 1000


class RealtimeStepper:
    """
    Step a :class:`~dob_servo.nodes.plant.PlantNode` at the deadlines start + k dt.

    The stepping thread sleeps until ``REALTIME_SPIN_NS`` before each deadline
    and spins the rest (SCHED_FIFO when permitted). The last command is held,
    and zeroed after the plant's ``command_timeout`` s without one (the core
    plant side's watchdog).
    A deadline missed by more than a period is counted and the grid moves on to
    the next deadline after now: one late step, no burst.

    Parameters
    ----------
    plant : dob_servo.nodes.plant.PlantNode
        The node stepped: its ``k``, ``steps``, ``dt_ns``, ``faults``, ``side``,
        ``read_raw_input``, ``apply``, ``publish_step``, ``publish_applied``.
    command_sub, disturbance_sub : rclpy.subscription.Subscription
        Raw subscriptions of the command and the disturbance; left out of the
        executor's wait set from here on, this thread takes their messages.

    Attributes
    ----------
    error : Exception or None
        What ended the stepping thread, if it failed.
    start_ns, last_ns : int
        Monotonic times of the start and of the last step (ns).

    """

    def __init__(self, plant, command_sub, disturbance_sub):
        self.plant = plant
        self.command_sub = poll_subscription(command_sub)
        self.disturbance_sub = poll_subscription(disturbance_sub)
        self.held_command = (0.0, None, None)  # (u, received ns, stamp ns)
        self.held_disturbance = 0.0
        self.early_disturbances = deque(maxlen=10_000)  # (stamp ns, d) not yet due
        self.thread = None
        self.error = None

    def start(self, memory_lock, cpu, on_done):
        """
        Prepare the process and start the stepping thread.

        Parameters
        ----------
        memory_lock : bool
            Lock the process's pages in RAM first (``mlockall``).
        cpu : int
            Pin every thread to this CPU first (-1: any CPU).
        on_done : callable
            Called in the executor thread once the stepping thread has ended.

        """
        plant = self.plant
        sys.setswitchinterval(REALTIME_SWITCH_INTERVAL)
        gc.freeze()  # start-up objects out of the collector's way (shorter pauses)
        self.memory = 'not asked'
        if memory_lock:
            self.memory = plant.log_outcome(*lock_memory())
        self.affinity = 'any CPU'
        if cpu >= 0:
            self.affinity = plant.log_outcome(*pin_to_cpu(cpu))
        self.major_faults = resource.getrusage(resource.RUSAGE_SELF).ru_majflt
        self.executor_policy = realtime_scheduling(REALTIME_EXECUTOR_PRIORITY)
        self.middleware_policy = middleware_scheduling()
        plant.get_logger().info(f'executor thread: {self.executor_policy}; '
                                f'{self.middleware_policy}')
        self.periods = array('q')  # ns between successive steps
        self.lateness = array('q')  # ns after the step's deadline
        self.ages = array('q')  # command age at each step (periods)
        self.work = array('q')  # ns from waking to the end of the step's work
        self.skipped = 0
        self.policy = None
        self.stop_event = threading.Event()
        self.done = plant.create_guard_condition(on_done)
        self.start_ns = time.monotonic_ns()
        self.last_ns = self.start_ns
        self.thread = threading.Thread(target=self.loop, name='plant_realtime', daemon=True)
        self.thread.start()

    def stop(self, timeout=None):
        """Ask the stepping thread to end; with a `timeout` (s), wait for it that long."""
        if self.thread is None:
            return
        self.stop_event.set()
        if timeout is not None:
            self.thread.join(timeout=timeout)

    def loop(self):
        """Step at the absolute deadlines start + k dt (the stepping thread)."""
        plant = self.plant
        try:
            self.policy = realtime_scheduling(REALTIME_PRIORITY)
            dt = plant.dt_ns
            deadline = self.start_ns
            last = self.start_ns
            while not self.stop_event.is_set():
                now, deadline, skipped = wait_for_deadline(deadline + dt, dt)
                self.skipped += skipped
                self.periods.append(now - last)
                self.lateness.append(now - deadline)
                last = now
                self.last_ns = now
                self.step(now)
                self.work.append(time.monotonic_ns() - now)
                if plant.k >= plant.steps:
                    break
        except Exception as error:  # noqa: BLE001 - handed to the executor thread
            self.error = error
        try:
            self.done.trigger()
        except Exception:  # noqa: BLE001 - context already shut down (SIGINT/SIGTERM)
            pass

    def take_inputs(self, now):
        """
        Take the commands and disturbances queued since the last step.

        The stepping thread takes them itself, as CDR bytes (the executor leaves
        these two subscriptions alone), so no other thread holds the GIL at a
        deadline, and decodes only what it needs. The newest command is held,
        received at `now` (the watchdog's clock, within a period of its
        arrival), unless it is stamped before the held one (counted ``stale``);
        each disturbance waits for its step.
        """
        read = self.plant.read_raw_input
        for data in take_messages(self.command_sub):
            entry = read(data, 'bad_command')
            if entry is None:
                continue
            held_stamp = self.held_command[2]
            if held_stamp is not None and entry[1] is not None and entry[1] < held_stamp:
                self.plant.faults['stale'] += 1
            else:
                self.held_command = (entry[0], now, entry[1])
        for data in take_messages(self.disturbance_sub):
            entry = read(data, 'bad_disturbance')
            if entry is not None:
                self.early_disturbances.append((entry[1], entry[0]))

    def hold_command(self, u, stamp_ns, received_ns):
        """
        Hold command `u` (V), stamped `stamp_ns`, received at `received_ns` (monotonic ns).

        Callable from any thread (one tuple assignment): the composed ``servo``
        hands the controller's commands in here directly.
        """
        self.held_command = (u, received_ns, stamp_ns)

    def add_disturbance(self, d, stamp_ns):
        """Queue disturbance `d` (V) for the step stamped `stamp_ns`; from any thread."""
        self.early_disturbances.append((stamp_ns, d))

    def step(self, now):
        """
        Apply step k with the held command (the core's watchdog zeroes a stale one), publish.

        The plant state names the stamp of the command applied (none when zeroed).
        """
        plant = self.plant
        self.take_inputs(now)
        u, received, stamp = self.held_command
        silent_for = 0.0
        if received is None:
            u = None  # the core counts steps_without_command
        else:
            if stamp is not None:  # a Float64MultiArray command has none
                # Command age in periods: 0 = the answer to the joint state of this step.
                self.ages.append(plant.k - stamp // plant.dt_ns)
            silent_for = (now - received) / 1e9
        # The disturbance of this step: the newest one stamped at or before t_k
        # (a source publishing ahead sends some early).
        due = plant.k * plant.dt_ns
        early = self.early_disturbances
        while early and early[0][0] <= due:
            self.held_disturbance = early.popleft()[1]
        plant.apply(u, self.held_disturbance, stamp, silent_for)
        if plant.k >= plant.steps:
            plant.publish_applied()
            return
        plant.publish_step()

    def wall(self):
        """Return the time from the start to the last step (s)."""
        return (self.last_ns - self.start_ns) / 1e9

    def stats(self, sample_time, steps, wall=None):
        """
        Return the realtime timing and command-age statistics (a JSON-able dict).

        Period error is |period - dt| of the intervals between steps (ms).
        ``missed_periods`` counts the periods an interval spans beyond its own,
        sum(max(round(period / dt) - 1, 0)); ``late_periods`` the intervals longer
        than 1.5 dt; ``lost_periods`` round(wall / dt) - steps. ``step_work`` is
        the stepping thread's time from waking to the end of the step (taking the
        inputs, stepping, publishing). The command age of a step is k minus the
        step its command answers (0: no delay).

        Parameters
        ----------
        sample_time : float
            The step period dt (s).
        steps : int
            Steps applied.
        wall : float, optional
            The run's wall time (s); default :meth:`wall`.

        """
        import numpy as np
        dt = sample_time
        period_ns = np.frombuffer(self.periods, dtype=np.int64)
        periods = period_ns / 1e9
        n = len(periods)
        if wall is None:
            wall = self.wall()
        lost = max(0, int(round(wall / dt)) - steps)
        faults = resource.getrusage(resource.RUSAGE_SELF).ru_majflt - self.major_faults
        stats = {'scheduling': self.policy, 'executor_scheduling': self.executor_policy,
                 'middleware_scheduling': self.middleware_policy,
                 'memory': self.memory, 'cpu_affinity': self.affinity,
                 'major_page_faults': faults,
                 'spin_us': REALTIME_SPIN_NS / 1e3,
                 'periods': n, 'lost_periods': lost, 'skipped_deadlines': int(self.skipped)}
        if n:
            err = np.abs(periods - dt)
            late = np.frombuffer(self.lateness, dtype=np.int64) / 1e6
            missed = int(np.maximum(np.rint(periods / dt) - 1, 0).sum())
            stats.update({
                'period_error_p50_ms': float(np.percentile(err, 50) * 1e3),
                'period_error_p99_ms': float(np.percentile(err, 99) * 1e3),
                'period_error_max_ms': float(err.max() * 1e3),
                'deadline_lateness_p50_ms': float(np.percentile(late, 50)),
                'deadline_lateness_p99_ms': float(np.percentile(late, 99)),
                'deadline_lateness_max_ms': float(late.max()),
                'late_periods': int(np.sum(periods > 1.5 * dt)),
                'missed_periods': missed,
                'missed_percent': 100.0 * max(missed, lost) / (steps + lost)})
            # The longest intervals, where they ended (CLOCK_MONOTONIC, comparable
            # across processes, e.g. with the host's steal time).
            ends = self.start_ns + np.cumsum(period_ns)
            longest = np.argsort(periods)[::-1][:STALLS_KEPT]
            stats['longest_periods'] = [
                {'end_monotonic_ns': int(ends[i]), 'period_ms': float(periods[i] * 1e3)}
                for i in sorted(longest) if periods[i] > 1.5 * dt]
        work = np.frombuffer(self.work, dtype=np.int64) / 1e6
        if work.size:  # the stepping thread's own time per step
            stats.update({'step_work_p50_ms': float(np.percentile(work, 50)),
                          'step_work_p99_ms': float(np.percentile(work, 99)),
                          'step_work_max_ms': float(work.max())})
        ages = np.frombuffer(self.ages, dtype=np.int64)
        stats['steps_without_command'] = int(self.plant.side.steps_without_command)
        if ages.size:
            counts = {str(a): int(c) for a, c in zip(*np.unique(np.minimum(ages, 10),
                                                                return_counts=True))}
            if '10' in counts:
                counts['10+'] = counts.pop('10')
            stats.update({
                'command_age_p50_periods': float(np.percentile(ages, 50)),
                'command_age_p99_periods': float(np.percentile(ages, 99)),
                'command_age_max_periods': int(ages.max()),
                'command_age_counts': counts,
                'steps_command_older_than_1_period': int(np.sum(ages > 1))})
        return stats
