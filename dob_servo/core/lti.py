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
Discrete-time state-space models: discretisation and runtime filters.

:class:`DiscreteStateSpace` discretises a
:class:`~dob_servo.core.xferfcn.TransferFunction` exactly (``zoh``) or with
``tustin``/``foh`` through :func:`scipy.signal.cont2discrete`;
:class:`StateSpaceFilter` runs a discrete SISO model one sample at a time with
plain floats (fast for the low orders here).
"""

from dataclasses import dataclass
import functools
import math
from typing import Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ModelError
from .xferfcn import TransferFunction

__all__ = ['DISCRETISATION_METHODS', 'DISCRETISED_CACHE_SIZE', 'DiscreteStateSpace',
           'StateSpaceFilter']

DISCRETISATION_METHODS = ('zoh', 'tustin', 'foh')

#: Discretisations kept (a sweep builds the same Q and Pn for many cases).
DISCRETISED_CACHE_SIZE = 1024


@functools.lru_cache(maxsize=DISCRETISED_CACHE_SIZE)
def _discretised(num: Tuple[float, ...], den: Tuple[float, ...], dt: float,
                 method: str) -> Tuple[NDArray[np.float64], NDArray[np.float64],
                                       NDArray[np.float64], NDArray[np.float64]]:
    """Return (Ad, Bd, Cd, Dd) of num/den, read-only (a pure function of its arguments)."""
    from scipy import signal  # where used: a --help starts without scipy
    A, B, C, D = signal.tf2ss(np.array(num), np.array(den))
    scipy_method = 'bilinear' if method == 'tustin' else method
    Ad, Bd, Cd, Dd = (np.array(m, dtype=float) for m in
                      signal.cont2discrete((A, B, C, D), dt, method=scipy_method)[:4])
    for matrix in (Ad, Bd, Cd, Dd):
        matrix.setflags(write=False)
    return Ad, Bd, Cd, Dd


@dataclass(frozen=True)
class DiscreteStateSpace:
    """
    Discrete-time SISO state-space model x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k].

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, 1)
    C : ndarray, shape (1, n)
    D : ndarray, shape (1, 1)
    dt : float
        Sample time (s).
    method : str
        Discretisation method used (``zoh``, ``tustin`` or ``foh``).

    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    dt: float
    method: str

    @classmethod
    def from_tf(cls, tf: TransferFunction, dt: float,
                method: str = 'zoh') -> 'DiscreteStateSpace':
        """
        Discretise a transfer function.

        Parameters
        ----------
        tf : TransferFunction
            The continuous model.
        dt : float
            Sample time (s), positive.
        method : {'zoh', 'tustin', 'foh'}
            ``zoh`` is exact for a piecewise-constant input.

        """
        if method not in DISCRETISATION_METHODS:
            raise ModelError(
                f'unknown discretisation method {method!r}; use one of {DISCRETISATION_METHODS}')
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ModelError(f'sample time must be positive and finite, got {dt!r}')
        if not tf.is_proper:
            tf.to_state_space()  # raises, naming the model
        matrices = _discretised(tuple(tf.num), tuple(tf.den), float(dt), method)
        return cls(*matrices, float(dt), method)

    @property
    def order(self) -> int:
        """Return the number of states n."""
        return self.A.shape[0]


class StateSpaceFilter:
    """
    Run a discrete SISO state-space model one sample at a time.

    `output(u)` is pure (no state change); `advance(u)` moves the state to the
    next sample. Plain Python floats keep a step at about a microsecond for the
    orders used here.

    Parameters
    ----------
    model : DiscreteStateSpace
    x0 : array_like, shape (n,), optional
        Initial state, zeros by default.

    """

    def __init__(self, model: DiscreteStateSpace, x0: Optional[ArrayLike] = None) -> None:
        self.model = model
        n = model.order
        self._a = [[float(v) for v in row] for row in model.A]
        self._b = [float(v) for v in model.B[:, 0]] if n else []
        self._c = [float(v) for v in model.C[0, :]] if n else []
        self.feedthrough = float(model.D[0, 0])
        self._n = n
        self.reset(x0)

    def reset(self, x0: Optional[ArrayLike] = None) -> None:
        """Set the state to `x0` (zeros if None)."""
        if x0 is None:
            self._x = [0.0] * self._n
        else:
            x0 = np.asarray(x0, dtype=float).ravel()
            if x0.size != self._n or not np.all(np.isfinite(x0)):
                raise ModelError(f'initial state must be {self._n} finite values, got {x0}')
            self._x = [float(v) for v in x0]

    @property
    def state(self) -> NDArray[np.float64]:
        """Return the current state, shape (n,)."""
        return np.array(self._x)

    def free_output(self) -> float:
        """Return C x, the output without the input's feed-through."""
        return sum(c * x for c, x in zip(self._c, self._x))

    def output(self, u: float) -> float:
        """Return y = C x + D u without changing the state."""
        return self.free_output() + self.feedthrough * u

    def advance(self, u: float) -> None:
        """Move the state one sample forward with input `u`."""
        x = self._x
        b = self._b
        self._x = [sum(a * xj for a, xj in zip(row, x)) + bi * u for row, bi in zip(self._a, b)]

    def step(self, u: float) -> float:
        """Return the output for input `u`, then advance the state."""
        y = self.output(u)
        self.advance(u)
        return y
