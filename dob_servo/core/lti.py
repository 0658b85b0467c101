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
Linear time-invariant models: transfer functions, discretisation, runtime filters.

A :class:`TransferFunction` is validated on construction; :class:`DiscreteStateSpace`
discretises it exactly (``zoh``) or with ``tustin``/``foh`` through
:func:`scipy.signal.cont2discrete`; :class:`StateSpaceFilter` runs a discrete
SISO model one sample at a time with plain floats (fast for the low orders here).
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy import signal

from .errors import ModelError

DISCRETISATION_METHODS = ('zoh', 'tustin', 'foh')


def coefficients_array(values, what):
    """
    Return polynomial coefficients as a finite float array, shape (n,).

    Raises
    ------
    ModelError
        Naming `what`, for non-numbers, an empty list or non-finite values.

    """
    try:
        array = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    except (TypeError, ValueError):
        raise ModelError(f'{what} coefficients must be numbers, got {values!r}') from None
    if array.size == 0:
        raise ModelError(f'{what} has no coefficients')
    if not np.all(np.isfinite(array)):
        raise ModelError(f'{what} coefficients must be finite, got {array.tolist()}')
    return array


class TransferFunction:
    """
    Continuous-time SISO transfer function num(s)/den(s).

    Parameters
    ----------
    num, den : array_like, shape (m+1,), (n+1,)
        Polynomial coefficients in descending powers of s.
    name : str, optional
        Used in error messages.

    Raises
    ------
    ModelError
        Non-finite coefficients, a zero leading denominator coefficient, an
        all-zero numerator, or an improper model (deg num > deg den).

    """

    def __init__(self, num, den, name='model'):
        self.name = name
        num = coefficients_array(num, f'{name} numerator')
        den = coefficients_array(den, f'{name} denominator')
        if den[0] == 0.0:
            raise ModelError(
                f'{name}: leading denominator coefficient is zero ({den.tolist()}); '
                'write the polynomial without leading zeros')
        nonzero = np.flatnonzero(num)
        if nonzero.size == 0:
            raise ModelError(f'{name}: numerator is identically zero')
        num = num[nonzero[0]:]
        if num.size > den.size:
            raise ModelError(
                f'{name} is improper: numerator degree {num.size - 1} exceeds '
                f'denominator degree {den.size - 1}')
        self.num = num
        self.den = den

    @property
    def order(self):
        """Denominator degree n."""
        return self.den.size - 1

    @property
    def relative_degree(self):
        """Denominator degree minus numerator degree."""
        return self.den.size - self.num.size

    def evaluate(self, s):
        """
        Evaluate the transfer function at complex frequencies.

        Parameters
        ----------
        s : complex or array_like of complex, shape (k,)
            Laplace variable (rad/s).

        Returns
        -------
        complex or ndarray of complex, shape (k,)

        """
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def frequency_response(self, omega):
        """Return G(j omega) for angular frequencies `omega` (rad/s), shape (k,)."""
        return self.evaluate(1j * np.asarray(omega, dtype=float))

    def dc_gain(self):
        """Return G(0); ``inf`` for a model with a pole at s = 0."""
        if self.den[-1] == 0.0:
            return math.inf
        return float(self.num[-1] / self.den[-1])

    def poles(self):
        """Return the roots of the denominator, shape (n,)."""
        return np.roots(self.den)

    def zeros(self):
        """Return the roots of the numerator, shape (m,)."""
        return np.roots(self.num)

    def to_state_space(self):
        """
        Return a controllable-canonical realisation (A, B, C, D).

        Returns
        -------
        tuple of ndarray
            A (n, n), B (n, 1), C (1, n), D (1, 1).

        """
        return signal.tf2ss(self.num, self.den)

    def __mul__(self, other):
        """Series connection ``self * other``."""
        return TransferFunction(np.polymul(self.num, other.num),
                                np.polymul(self.den, other.den),
                                name=f'{self.name}*{other.name}')

    def inverse_times(self, other):
        """Return ``other / self`` (for example Q * Pn^-1), checked for properness."""
        return TransferFunction(np.polymul(other.num, self.den),
                                np.polymul(other.den, self.num),
                                name=f'{other.name}/{self.name}')

    def __repr__(self):
        """Short text form."""
        return f'TransferFunction(num={self.num.tolist()}, den={self.den.tolist()})'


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

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    method: str

    @classmethod
    def from_tf(cls, tf, dt, method='zoh'):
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
        A, B, C, D = tf.to_state_space()
        scipy_method = 'bilinear' if method == 'tustin' else method
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), dt, method=scipy_method)
        return cls(np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd),
                   float(dt), method)

    @property
    def order(self):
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

    def __init__(self, model, x0=None):
        self.model = model
        n = model.order
        self._a = [[float(v) for v in row] for row in model.A]
        self._b = [float(v) for v in model.B[:, 0]] if n else []
        self._c = [float(v) for v in model.C[0, :]] if n else []
        self.feedthrough = float(model.D[0, 0])
        self._n = n
        self.reset(x0)

    def reset(self, x0=None):
        """Set the state to `x0` (zeros if None)."""
        if x0 is None:
            self._x = [0.0] * self._n
        else:
            x0 = np.asarray(x0, dtype=float).ravel()
            if x0.size != self._n or not np.all(np.isfinite(x0)):
                raise ModelError(f'initial state must be {self._n} finite values, got {x0}')
            self._x = [float(v) for v in x0]

    @property
    def state(self):
        """Return the current state, shape (n,)."""
        return np.array(self._x)

    def free_output(self):
        """Return C x, the output without the input's feed-through."""
        return sum(c * x for c, x in zip(self._c, self._x))

    def output(self, u):
        """Return y = C x + D u without changing the state."""
        return self.free_output() + self.feedthrough * u

    def advance(self, u):
        """Move the state one sample forward with input `u`."""
        x = self._x
        b = self._b
        self._x = [sum(a * xj for a, xj in zip(row, x)) + bi * u for row, bi in zip(self._a, b)]

    def step(self, u):
        """Return the output for input `u`, then advance the state."""
        y = self.output(u)
        self.advance(u)
        return y
