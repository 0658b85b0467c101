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
Command delay line between the controller and the plant (simulator, lockstep plant).

Command u_k, computed at step k, is delayed by d_k >= 0 whole steps: it
arrives at step k + d_k. Over [t_j, t_j+1] the plant applies the newest
command that has arrived (the highest index i with i + d_i <= j), so commands
never go back in time; before the first arrival it applies 0 V. With a
constant delay D the applied input is u_{j-D}. A random delay draws d_k
uniformly from 0..max_delay with a seeded generator, one draw per step, so a
run is deterministic.
"""

import collections
from typing import Deque, List, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError

__all__ = ['CommandDelay']

#: Steps drawn at a time by a random delay line.
_BLOCK = 4096


def _steps(name: str, value: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < 0:
        raise ConfigError(f'{name} must be an integer number of steps >= 0, got {value!r}')
    return int(value)


class CommandDelay:
    """
    Deliver commands to the plant late: a constant or a seeded random delay.

    Parameters
    ----------
    delay_steps : int
        Constant delay D (steps), >= 0.
    max_random_delay : int, optional
        If > 0, each command gets a random delay drawn from D..D + max_random_delay
        steps instead (uniform, integer).
    seed : int
        Seed of the random delays.

    Attributes
    ----------
    last_applied : float
        The input applied over the last step, [t_k-1, t_k] (V): what a servo
        amplifier reports at step k.

    """

    def __init__(self, delay_steps: int = 0, max_random_delay: int = 0, seed: int = 0) -> None:
        self.delay_steps = _steps('delay_steps', delay_steps)
        self.max_random_delay = _steps('random delay bound', max_random_delay)
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Empty the line: nothing in flight, 0 V applied."""
        # A constant line starts full of 0 V commands (steps -D..-1), so its state has D + 1
        # values from the first step on.
        count = 0 if self.max_random_delay else self.delay_steps
        self._pending: Deque[Tuple[int, int, float]] = collections.deque(
            (i, i - count, 0.0) for i in range(count))
        self._current: Tuple[int, float] = (-count - 1, 0.0)
        self.last_applied = 0.0
        self._draws: Optional[NDArray[np.int64]] = None
        self._block_index = -1

    def delay_of(self, k: int) -> int:
        """Return the delay (steps) of the command of step `k`."""
        if self.max_random_delay == 0:
            return self.delay_steps
        block_index, offset = divmod(int(k), _BLOCK)
        if block_index != self._block_index or self._draws is None:
            rng = np.random.default_rng([self.seed, block_index])
            self._draws = rng.integers(0, self.max_random_delay + 1, _BLOCK)
            self._block_index = block_index
        return self.delay_steps + int(self._draws[offset])

    def apply(self, k: int, command: float) -> float:
        """
        Send the command of step `k` and return the input applied over [t_k, t_k+1] (V).

        Call once per step, in order; :attr:`last_applied` becomes the result.
        """
        arrival = k + self.delay_of(k)
        pending = self._pending
        pending.append((arrival, k, float(command)))
        still: List[Tuple[int, int, float]] = []
        while pending:
            item = pending.popleft()
            if item[0] <= k:
                if item[1] > self._current[0]:
                    self._current = (item[1], item[2])
            else:
                still.append(item)
        pending.extend(still)
        self.last_applied = self._current[1]
        return self.last_applied

    @property
    def last_applied_step(self) -> int:
        """Return the step whose command is :attr:`last_applied` (< 0: none yet, 0 V)."""
        return self._current[0]

    # -- linear state of a constant delay (stability analysis) -------------------------------
    def state(self) -> NDArray[np.float64]:
        """
        Return the commands in flight and the last applied input, shape (D + 1,) (V).

        Only for a constant delay.
        """
        self._require_constant()
        values = [item[2] for item in self._pending] + [self.last_applied]
        return np.array(values, dtype=float)

    def set_state(self, values: ArrayLike, k: int) -> None:
        """
        Set the D commands in flight (oldest first) and the last applied input (V).

        `k` is the step the next :meth:`apply` call will have.
        """
        self._require_constant()
        values = np.asarray(values, dtype=float).ravel()
        if values.size != self.delay_steps + 1:
            raise ConfigError(
                f'a {self.delay_steps}-step delay line has {self.delay_steps + 1} states, '
                f'got {values.size}')
        count = self.delay_steps
        self._pending = collections.deque(
            (k - count + i + self.delay_steps, k - count + i, float(values[i]))
            for i in range(count))
        self._current = (k - count - 1, float(values[-1]))
        self.last_applied = float(values[-1])

    def _require_constant(self) -> None:
        if self.max_random_delay:
            raise ConfigError('a random delay has no fixed linear state')
