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
The realtime plant's start-up self-check: what this host allows, measured before and as it runs.

Three measurements, each what the run itself will meet:

- the **timer floor**: a burst of the stepping thread's own absolute-deadline
  wait (``wait_for_deadline``, SCHED_FIFO 80 when permitted), nothing else;
  ``bench/bench_timer_floor.py`` runs the same :func:`timer_floor_loop`;
- the **round trip to the controller**: over the run's first joint state ->
  command pairs, the command's arrival (the middleware's receive time) minus the
  joint state's publication (its source time), matched on the stamp the command
  answers; the plant reads both topics through its own best-effort readers, created
  once the run starts and left out of the executor's wait set once done (they stay
  until the node ends: ``LeanExecutor`` keeps the handles of its cached wait set, so
  an entity is not destroyed in a callback), so the stepping thread is untouched;
- whether the **CPU latency request** is held.

:class:`HostSelfCheck` runs them, warns once in plain words when the period cannot
be met (``dob_servo.core.timing_rules.period_problems``) and hands the result on.
"""

import os
import socket
import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .executor import poll_subscription
from .realtime import REALTIME_PRIORITY, realtime_scheduling, wait_for_deadline
from ..core.timing_rules import period_problems, round_trip_statistics, timer_floor_statistics
from ..wire.cdr import decode_joint_state
from ..wire.errors import WireError
from ..wire.topics import COMMAND, JOINT_STATES, relative

__all__ = ['host_description', 'HostSelfCheck', 'PLANT_STATS_QOS', 'ROUND_TRIP_PAIRS',
           'ROUND_TRIP_TIMEOUT', 'RoundTripMonitor', 'TIMER_FLOOR_PERIODS',
           'timer_floor_loop', 'timer_floor_in_thread']

#: Periods of the start-up timer-floor burst.
TIMER_FLOOR_PERIODS = 200
#: Joint state -> command pairs the round trip is measured over.
ROUND_TRIP_PAIRS = 200
#: Give up the round-trip measurement after this long (s) with what it has.
ROUND_TRIP_TIMEOUT = 3.0
#: The statistics topic: latched (transient-local, reliable), the self-check and the run's end.
PLANT_STATS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=4,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)


def timer_floor_loop(steps, period_ns):
    """
    Wake `steps` times at absolute deadlines `period_ns` apart, doing nothing else.

    The calling thread goes SCHED_FIFO ``REALTIME_PRIORITY`` when permitted and
    back to SCHED_OTHER at the end.

    Returns
    -------
    periods : list of int
        The intervals between successive wake-ups (ns).
    policy : str
        The scheduling it ran with.

    """
    policy = realtime_scheduling(REALTIME_PRIORITY)
    periods = [0] * steps
    deadline = last = time.monotonic_ns()
    for k in range(steps):
        now, deadline, _ = wait_for_deadline(deadline + period_ns, period_ns)
        periods[k] = now - last
        last = now
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    return periods, policy


def timer_floor_in_thread(steps, period_ns):
    """Run :func:`timer_floor_loop` on a thread of its own; return its statistics (dict)."""
    result = {}

    def measure():
        periods, policy = timer_floor_loop(steps, period_ns)
        result.update(timer_floor_statistics(periods, period_ns), scheduling=policy)

    thread = threading.Thread(target=measure, name='timer_floor')
    thread.start()
    thread.join()
    return result


def host_description():
    """Return the host's name, its CPU count and load averages (dict)."""
    try:
        load = [round(value, 2) for value in os.getloadavg()]
    except OSError:
        load = None
    return {'host': socket.gethostname(), 'nproc': os.cpu_count(), 'load_average': load}


class RoundTripMonitor:
    """
    Measure the joint state -> command round trip over the first `pairs` pairs.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant: its readers and timer are created on it.
    pairs : int
        Pairs to measure.
    timeout : float
        Stop after this long (s) with what was measured.
    on_done : callable
        Called (executor thread) with the list of round trips (ns).

    """

    def __init__(self, node, pairs, timeout, on_done):
        self.node = node
        self.pairs = pairs
        self.on_done = on_done
        self.published = {}  # joint-state stamp -> publication (source time, ns)
        self.arrived = {}  # answered stamp -> arrival of its first command (receive time, ns)
        self.deadline = time.monotonic() + timeout
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=pairs,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        self.subscriptions = [
            node.create_subscription(
                JointState, relative(JOINT_STATES), self.on_joint_state, qos, raw=True),
            node.create_subscription(
                JointState, relative(COMMAND), self.on_command, qos, raw=True)]
        self.timer = node.create_timer(0.05, self.check, clock=Clock(
            clock_type=ClockType.STEADY_TIME))

    @staticmethod
    def _stamp(data):
        try:
            return decode_joint_state(data)[0]
        except WireError:
            return None

    def on_joint_state(self, data, info):
        """Note when the joint state of a stamp was published."""
        stamp = self._stamp(data)
        if stamp is not None and len(self.published) < 4 * self.pairs:
            self.published.setdefault(stamp, info['source_timestamp'])

    def on_command(self, data, info):
        """Note when the first command answering a stamp arrived."""
        stamp = self._stamp(data)
        if stamp is not None and len(self.arrived) < 4 * self.pairs:
            self.arrived.setdefault(stamp, info['received_timestamp'])

    def round_trips(self):
        """Return the round trips (ns) of the stamps both seen, in stamp order."""
        return [self.arrived[s] - self.published[s]
                for s in sorted(self.arrived.keys() & self.published.keys())]

    def check(self):
        """Timer: end once enough pairs are in, or at the timeout."""
        trips = self.round_trips()
        if len(trips) < self.pairs and time.monotonic() < self.deadline:
            return
        self.close()
        self.on_done(trips[:self.pairs])

    def close(self):
        """Stop: cancel the timer, leave the readers out of the executor's wait (idempotent)."""
        if self.timer is None:
            return
        self.timer.cancel()
        for subscription in self.subscriptions:
            poll_subscription(subscription)
        executor = self.node.executor
        if executor is not None:
            executor.wake()  # rebuild the wait set without them
        self.timer = None


class HostSelfCheck:
    """
    The realtime plant's self-check: timer floor now, round trip as the run starts.

    Parameters
    ----------
    node : rclpy.node.Node
        The plant node (its logger, readers, timer).
    dt_ns : int
        The period (ns).
    cpu_latency : dob_servo.runtime.cpu_latency.CpuLatencyRequest
        The plant's CPU latency request.
    on_result : callable
        Called (executor thread) once with :attr:`result` when complete.

    Attributes
    ----------
    result : dict
        ``host``, ``timer_floor``, ``round_trip``, ``cpu_latency_held``,
        ``cpu_latency``, ``period_ms``, ``problems`` (the warning's sentences);
        ``round_trip`` is filled in when the monitor is done.

    """

    def __init__(self, node, dt_ns, cpu_latency, on_result):
        self.node = node
        self.dt_ns = dt_ns
        self.on_result = on_result
        self.monitor = None
        self.done = False
        self.result = {'host': host_description(), 'period_ms': dt_ns / 1e6,
                       'cpu_latency_held': cpu_latency.held, 'cpu_latency': cpu_latency.status,
                       'timer_floor': timer_floor_in_thread(TIMER_FLOOR_PERIODS, dt_ns),
                       'round_trip': None, 'problems': []}

    def start_round_trip(self):
        """Start measuring the round trip (just before the first joint state goes out)."""
        self.monitor = RoundTripMonitor(self.node, ROUND_TRIP_PAIRS, ROUND_TRIP_TIMEOUT,
                                        self.finish)

    def finish(self, round_trips=None):
        """Evaluate, warn once if the period cannot be met, hand the result on (once)."""
        if self.done:
            return
        self.done = True
        if round_trips is None:  # the run ended first
            round_trips = self.monitor.round_trips() if self.monitor else []
            if self.monitor is not None:
                self.monitor.close()
        result = self.result
        result['round_trip'] = round_trip_statistics(round_trips)
        result['problems'] = period_problems(result['timer_floor'], result['round_trip'],
                                             self.dt_ns)
        floor, trip = result['timer_floor'], result['round_trip']
        summary = (f"self-check on {result['host']['host']} ({result['host']['nproc']} CPUs, "
                   f"load {result['host']['load_average']}): timer floor p99 "
                   f"{floor['period_error_p99_ms']:.3f} ms over {floor['periods']} periods, "
                   + (f"round trip to the controller {trip['round_trip_p50_ms']:.3f} ms median "
                      f"(p99 {trip['round_trip_p99_ms']:.3f} ms, {trip['pairs']} pairs)"
                      if trip['pairs'] else 'round trip unknown')
                   + f", {result['cpu_latency']}")
        logger = self.node.get_logger()
        if result['problems']:
            logger.warn(f"the {self.dt_ns / 1e6:.2f} ms period cannot be met on this host: "
                        + '; '.join(result['problems']) + f' ({summary})')
        else:
            logger.info(summary)
        self.on_result(result)
