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
Sample-index to time conversions shared by the simulator and the nodes.

Time is carried as integer nanoseconds, so a ROS stamp and the offline loop map
to the very same float for the same step.
"""

from typing import Optional

from .errors import ConfigError

__all__ = ['dt_to_ns', 'JITTERED_TOLERANCE', 'LockstepCheck', 'ns_to_time',
           'REALTIME_CHECK_INTERVALS',
           'SampleTimeCheck', 'step_ns', 'step_time']


def dt_to_ns(dt: float) -> int:
    """
    Return the step `dt` (s) as whole nanoseconds.

    Raises
    ------
    ConfigError
        If `dt` is not a positive finite number of at least 1 ns.

    """
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ConfigError(f'sample time must be a number, got {dt!r}') from None
    if not (dt > 0.0) or dt == float('inf'):
        raise ConfigError(f'sample time must be positive and finite, got {dt!r} s')
    dt_ns = int(round(dt * 1e9))
    if dt_ns < 1:
        raise ConfigError(f'sample time {dt!r} s is below 1 ns')
    return dt_ns


def step_ns(k: int, dt: float) -> int:
    """Return the time of sample `k` in integer nanoseconds."""
    return int(k) * dt_to_ns(dt)


def step_time(k: int, dt: float) -> float:
    """Return the time (s) of sample `k` for step `dt` (s): ``k * dt_ns / 1e9``."""
    return ns_to_time(step_ns(k, dt))


def ns_to_time(ns: int) -> float:
    """Return integer nanoseconds as seconds (float)."""
    return int(ns) / 1e9


#: Intervals a reader of only the newest sample (realtime) sees before the
#: sample-time check decides: it skips samples, a whole run of them at start-up.
REALTIME_CHECK_INTERVALS = 200

#: Relative difference of a jittered mean period from the node's dt still taken as
#: equal (``SampleTimeCheck(jittered=True)``): the sum of the intervals telescopes, so
#: 200 intervals of stamps jittered by 20 % of a step give a mean within 0.2 % of it.
JITTERED_TOLERANCE = 0.02


class SampleTimeCheck:
    """
    Check a node's own sample time against the stamps of the plant's steps.

    The plant stamps step k with k * dt_plant exactly, in lockstep and in
    realtime (its grid, not the wall clock), so the smallest interval between
    consecutive stamps is dt_plant; a skipped or lost sample only makes one
    interval a multiple of it. The check takes the smallest of the first
    `intervals` intervals: one shorter than the node's dt refuses at once, and
    after `intervals` intervals the smallest must equal the node's dt (within
    `tolerance`, relative). A realtime reader that keeps only the newest
    sample skips some: it looks at more intervals before it decides. Stamps
    that go back (a new run) start the interval over.

    Hardware stamps (``jittered``: a ros2_control joint_state_broadcaster stamps
    from the controller manager's clock, which jitters) vary around the period,
    so the smallest interval says nothing: the mean period, the intervals' sum
    over the steps they span (each rounded to whole node steps, skips included),
    must equal the node's dt within :data:`JITTERED_TOLERANCE`; without one
    interval of a single step the period is a multiple of dt, and an interval
    shorter than half a step refuses at once.

    Parameters
    ----------
    node : str
        Name of the checking node, for the message.
    sample_time : float
        The node's `sample_time` (s).
    topic : str
        Topic of the stamps, for the message.
    intervals : int
        Intervals to see before accepting.
    tolerance : float
        Relative difference still taken as equal.
    stamped_by : str
        Who stamps the topic, for the message (``'the plant'``; the plant and
        the controller also check the sources' stamps: one sample per step).
    jittered : bool
        Judge the mean period, not the smallest interval (hardware stamps).

    """

    def __init__(self, node: str, sample_time: float, topic: str, intervals: int = 10,
                 tolerance: float = 1e-3, stamped_by: str = 'the plant',
                 jittered: bool = False) -> None:
        self.node = node
        self.jittered = jittered
        # Jittered: the intervals' sum (ns), the steps they span, those of one step.
        self._span_ns = 0
        self._span_steps = 0
        self._single_steps = 0
        self.stamped_by = stamped_by
        self.sample_time = sample_time
        self.dt_ns = dt_to_ns(sample_time)
        self.topic = topic
        self.intervals = intervals
        self.tolerance = tolerance
        self.done = False
        self.seen = 0
        self.smallest: Optional[int] = None
        self._last: Optional[int] = None

    def observe(self, ns: int) -> None:
        """
        Take the stamp (ns) of one more plant step.

        Raises
        ------
        ConfigError
            If the stamps advance by another step than the node's sample time;
            the message names both.

        """
        if self.done:
            return
        last, self._last = self._last, int(ns)
        if last is None or ns <= last:
            return
        interval = int(ns) - last
        self.smallest = interval if self.smallest is None else min(self.smallest, interval)
        self.seen += 1
        if self.jittered:
            self._observe_jittered(interval)
            return
        slack = self.tolerance * self.dt_ns
        if self.smallest < self.dt_ns - slack or self.seen >= self.intervals:
            self.done = True
            if abs(self.smallest - self.dt_ns) > slack:
                raise ConfigError(
                    f'{self.node} sample_time {self.sample_time:g} s but {self.topic} stamps '
                    f'advance by {self.smallest / 1e9:g} s ({self.stamped_by}\'s '
                    f'sample_time); set '
                    f'sample_time once, in the params file\'s /** section')

    def _observe_jittered(self, interval: int) -> None:
        """Take one interval (ns) of jittered stamps; decide on their mean period."""
        if 2 * interval < self.dt_ns:
            period = float(interval)  # shorter than half a step: refused at once
        else:
            # The steps it spans, skipped ones included: the stamps' sum telescopes.
            steps = max(1, (interval + self.dt_ns // 2) // self.dt_ns)
            self._span_ns += interval
            self._span_steps += steps
            self._single_steps += steps == 1
            if self.seen < self.intervals:
                return
            # No interval of one step: the period is a multiple of dt (or all skipped).
            period = (self._span_ns / self._span_steps if self._single_steps
                      else float(self.smallest or interval))
        self.done = True
        if abs(period - self.dt_ns) > JITTERED_TOLERANCE * self.dt_ns:
            raise ConfigError(
                f'{self.node} sample_time {self.sample_time:g} s but {self.topic} stamps '
                f'advance by {period / 1e9:g} s on average ({self.stamped_by}\'s period, '
                f'over {self.seen} intervals); set sample_time to it')


class LockstepCheck:
    """
    Check that the plant waits for the commands, as a lockstep controller expects.

    A lockstep plant publishes the joint state of step k + 1 only once it holds
    the command of step k, so that joint state's source time (the wall clock
    when the plant sent it) comes after the controller sent command k. A plant
    in realtime does not wait: once the controller falls behind, every joint
    state in its queue was sent before the command of the step before it, and
    the command age grows with the queue (180 ms within 0.5 s under two CPU
    hogs, the loop oscillating at 0.6 rad). The check counts those samples and
    refuses after `limit` of them; one clock step of the host's wall clock
    cannot reach it.

    Parameters
    ----------
    node : str
        Name of the checking node, for the message.
    sample_time : float
        The node's `sample_time` (s): step k + 1 is stamped one of it after step k.
    limit : int
        Joint states sent before the previous step's command that are refused.

    """

    def __init__(self, node: str, sample_time: float, limit: int = 10) -> None:
        self.node = node
        self.dt_ns = dt_to_ns(sample_time)
        self.limit = limit
        self.early = 0
        self.worst_ns = 0
        self._command: Optional[tuple] = None

    def command_sent(self, stamp_ns: int, wall_ns: int) -> None:
        """Take the stamp (ns) of a command and the wall time (ns) just before it was sent."""
        self._command = (int(stamp_ns), int(wall_ns))

    def joint_state_sent(self, stamp_ns: int, source_ns: int) -> None:
        """
        Take a joint state's stamp (ns) and its source time (wall clock, ns).

        Raises
        ------
        ConfigError
            On the `limit`-th joint state sent before the command of the step
            before it; the message names how early and how often.

        """
        if self._command is None or source_ns <= 0:
            return
        stamp, wall = self._command
        if int(stamp_ns) != stamp + self.dt_ns or source_ns >= wall:
            return
        self.early += 1
        self.worst_ns = max(self.worst_ns, wall - int(source_ns))
        if self.early >= self.limit:
            raise ConfigError(
                f'{self.node} mode lockstep, but the plant does not wait for its commands: '
                f'{self.early} joint states were sent before the command of the step '
                f'before them (up to {self.worst_ns / 1e6:.1f} ms before, last at '
                f't={stamp_ns / 1e9:.3f} s), so the plant runs in realtime; set mode:=realtime '
                f'on the controller too (or mode once, in the params file\'s /** section)')
