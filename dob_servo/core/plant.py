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
Plant simulator: a transfer function discretised exactly (ZOH) for a held input.

The input is held constant over each step `dt`; with `substeps` > 1 the step is
split into equal ZOH sub-steps (the same exact result for a held input; useful
to sample the state inside a step).
"""

import math
import numbers
from typing import Any, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError
from .lti import DiscreteStateSpace, StateSpaceFilter
from .xferfcn import TransferFunction

__all__ = ['MeasurementNoise', 'Plant']


class Plant:
    """
    Simulated servo: position y (rad) driven by the total input u + d (V).

    Parameters
    ----------
    model : TransferFunction
        The actual plant P(s), strictly proper.
    dt : float
        Step (s).
    substeps : int, optional
        ZOH sub-steps per step (>= 1).
    x0 : array_like, shape (n,), optional
        Initial state of the controllable-canonical realisation
        (:func:`scipy.signal.tf2ss`); zeros by default.

    """

    def __init__(self, model: TransferFunction, dt: float, substeps: int = 1,
                 x0: Optional[ArrayLike] = None) -> None:
        if model.relative_degree < 1:
            raise ConfigError(
                f'the plant must be strictly proper (relative degree {model.relative_degree})')
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ConfigError(f'plant substeps must be an integer >= 1, got {substeps!r}')
        self.model = model
        self.dt = float(dt)
        self.substeps = int(substeps)
        discrete = DiscreteStateSpace.from_tf(model, self.dt / self.substeps, 'zoh')
        self._filter = StateSpaceFilter(discrete, x0)
        a, b, c, _ = model.to_state_space()
        self._c_a = (c @ a).ravel()
        self._c_b = float((c @ b).ravel()[0])
        self.last_input = 0.0

    def reset(self, x0: Optional[ArrayLike] = None) -> None:
        """Return to the initial state `x0` (zeros if None)."""
        self._filter.reset(x0)
        self.last_input = 0.0

    @property
    def state(self) -> NDArray[np.float64]:
        """Return the current state, shape (n,)."""
        return self._filter.state

    def position(self) -> float:
        """Return the output y = C x (rad) at the current sample."""
        return self._filter.free_output()

    def velocity(self) -> float:
        """Return dy/dt = C (A x + B u) (rad/s) with the last applied input."""
        return float(self._c_a @ self._filter.state) + self._c_b * self.last_input

    def step(self, u_total: float) -> float:
        """
        Advance one step `dt` with the input held at `u_total` (V).

        Raises
        ------
        ConfigError
            If `u_total` is not finite (the state is left unchanged).

        """
        u_total = float(u_total)
        if not math.isfinite(u_total):
            raise ConfigError(f'plant input must be finite, got {u_total!r}')
        for _ in range(self.substeps):
            self._filter.advance(u_total)
        self.last_input = u_total
        return self.position()


class MeasurementNoise:
    """
    The position sensor: seeded Gaussian noise zeta, then an encoder's quantisation.

    The measured position is ``y_true + zeta_k``, rounded to the nearest whole
    count of ``q = 2 pi / counts_per_rev`` rad when `counts_per_rev` > 0 (a
    mid-tread quantiser: the error is within +-q/2). Sample k of the noise
    depends only on (seed, k), so a node and the offline simulator draw the
    same values whatever order they ask in.

    Parameters
    ----------
    stddev : float
        Standard deviation of zeta (rad), >= 0; 0 disables the noise.
    seed : int
        Seed of the generator.
    counts_per_rev : int
        Encoder counts per revolution, >= 0; 0 disables the quantisation.

    """

    BLOCK = 4096

    def __init__(self, stddev: float = 0.0, seed: int = 0, counts_per_rev: int = 0) -> None:
        stddev = float(stddev)
        if not (stddev >= 0.0 and math.isfinite(stddev)):
            raise ConfigError(f'noise standard deviation must be >= 0 and finite, got {stddev!r}')
        counts: Any = counts_per_rev
        if (isinstance(counts, bool) or not isinstance(counts, numbers.Real)
                or not float(counts).is_integer() or counts < 0):
            raise ConfigError(f'encoder counts_per_rev must be an integer >= 0, got {counts!r}')
        self.stddev = stddev
        self.seed = int(seed)
        self.counts_per_rev = int(counts_per_rev)
        #: One count (rad); 0 without quantisation.
        self.quantum = 2.0 * math.pi / self.counts_per_rev if self.counts_per_rev else 0.0
        self._block_index: Optional[int] = None
        self._block: Any = None

    def _standard_block(self, block_index: int) -> NDArray[np.float64]:
        """Return the unit-variance draws of samples ``BLOCK * block_index`` onwards."""
        return np.random.default_rng([self.seed, block_index]).standard_normal(self.BLOCK)

    def sample(self, k: int) -> float:
        """Return the noise zeta of sample `k` (rad)."""
        if self.stddev == 0.0:
            return 0.0
        block_index, offset = divmod(int(k), self.BLOCK)
        if block_index != self._block_index:
            self._block = self._standard_block(block_index)
            self._block_index = block_index
        return self.stddev * float(self._block[offset])

    def samples(self, count: int) -> NDArray[np.float64]:
        """Return zeta of samples 0 .. `count` - 1 (rad), the values :meth:`sample` gives."""
        if self.stddev == 0.0 or count <= 0:
            return np.zeros(max(count, 0))
        blocks = [self._standard_block(i) for i in range(-(-count // self.BLOCK))]
        return self.stddev * np.concatenate(blocks)[:count]

    def measure(self, y_true: float, k: int) -> float:
        """Return the measured position of sample `k` for the true one `y_true` (rad)."""
        y = y_true + self.sample(k)
        if not self.quantum:
            return y
        return self.quantum * math.floor(y / self.quantum + 0.5)
