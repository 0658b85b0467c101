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

from .errors import ConfigError

__all__ = ['dt_to_ns', 'ns_to_step', 'ns_to_time', 'step_ns', 'step_time']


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


def ns_to_step(ns: int, dt: float) -> int:
    """Return the sample index of a time in nanoseconds (nearest step)."""
    dt_ns = dt_to_ns(dt)
    return (int(ns) + dt_ns // 2) // dt_ns
