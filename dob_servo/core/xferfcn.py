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
The one continuous-time SISO transfer function of the package, with its polynomial arithmetic.

A :class:`TransferFunction` built from user settings (a plant, a nominal model,
a Q filter) is validated (``strict=True``, the default): finite coefficients, a
nonzero leading denominator coefficient, a nonzero numerator, proper. The
results of the arithmetic (``+``, ``-``, ``*``, ``/``, :meth:`~TransferFunction.feedback`)
and an ideal PID are any rational function (``strict=False``): improper is
allowed, leading zeros are trimmed. Polynomials are coefficient arrays in
descending powers of s; nothing cancels common factors except
:func:`cancel_origin` (exact factors s^k).
"""

import math
from typing import Any, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ModelError

__all__ = ['cancel_origin', 'coefficients_array', 'degree', 'poly_add', 'poly_mul', 'poly_sub',
           'TransferFunction']

_EPS = np.finfo(float).eps


def coefficients_array(values: ArrayLike, what: str) -> NDArray[np.float64]:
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


def _trim(p: NDArray[np.float64]) -> NDArray[np.float64]:
    nonzero = np.flatnonzero(p)
    if nonzero.size == 0:
        return np.zeros(1)
    return p[nonzero[0]:]


def degree(p: ArrayLike) -> int:
    """Return the degree of a coefficient array (its length minus one)."""
    return int(np.asarray(p).size - 1)


def poly_add(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """
    Add two polynomials in descending powers of s.

    A coefficient that cancels to within rounding of its two operands
    (``|a_k + b_k| <= 8 eps (|a_k| + |b_k|)``) is set to exactly zero, so an
    exact cancellation of the leading terms lowers the degree.

    Parameters
    ----------
    a : array_like, shape (m+1,)
        First polynomial.
    b : array_like, shape (n+1,)
        Second polynomial.

    Returns
    -------
    ndarray, shape (max(m, n)+1,) or shorter

    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = max(a.size, b.size)
    a = np.concatenate((np.zeros(n - a.size), a))
    b = np.concatenate((np.zeros(n - b.size), b))
    c = a + b
    c[np.abs(c) <= 8.0 * _EPS * (np.abs(a) + np.abs(b))] = 0.0
    return _trim(c)


def poly_sub(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Return a - b (see :func:`poly_add` for the cancellation rule)."""
    return poly_add(a, -np.asarray(b, dtype=float))


def poly_mul(*factors: ArrayLike) -> NDArray[np.float64]:
    """Return the product of polynomials (descending powers of s)."""
    result = np.ones(1)
    for factor in factors:
        result = np.polymul(result, np.asarray(factor, dtype=float))
    return _trim(np.atleast_1d(result))


def cancel_origin(num: ArrayLike,
                  den: ArrayLike) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Cancel the common factor s^k of two polynomials (exact trailing zeros only).

    Parameters
    ----------
    num : array_like, shape (m+1,)
        Numerator, descending powers of s.
    den : array_like, shape (n+1,)
        Denominator, descending powers of s.

    Returns
    -------
    tuple of ndarray
        ``(num / s^k, den / s^k)`` with k the largest power dividing both.

    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    k = 0
    while (k < num.size - 1 and k < den.size - 1 and num[num.size - 1 - k] == 0.0
           and den[den.size - 1 - k] == 0.0):
        k += 1
    return num[:num.size - k], den[:den.size - k]


class TransferFunction:
    """
    Continuous-time SISO transfer function num(s)/den(s).

    Parameters
    ----------
    num, den : array_like, shape (m+1,), (n+1,)
        Polynomial coefficients in descending powers of s.
    name : str, optional
        Used in error messages.
    strict : bool, optional
        True (default) for a model from settings: it must be proper, with a
        nonzero numerator and a nonzero leading denominator coefficient. False
        for any rational function (arithmetic results, an ideal PID): leading
        zeros of both polynomials are trimmed and only an identically zero
        denominator is rejected.

    Raises
    ------
    ModelError
        Non-finite coefficients; with `strict`, a zero leading denominator
        coefficient, an all-zero numerator, or an improper model (deg num > deg den).

    """

    def __init__(self, num: ArrayLike, den: ArrayLike, name: str = 'model',
                 strict: bool = True) -> None:
        self.name = name
        num = coefficients_array(num, f'{name} numerator')
        den = coefficients_array(den, f'{name} denominator')
        if not strict:
            num, den = _trim(num), _trim(den)
            if not np.any(den):
                raise ModelError(f'{name}: denominator is identically zero')
        elif den[0] == 0.0:
            raise ModelError(
                f'{name}: leading denominator coefficient is zero ({den.tolist()}); '
                'write the polynomial without leading zeros')
        else:
            nonzero = np.flatnonzero(num)
            if nonzero.size == 0:
                raise ModelError(f'{name}: numerator is identically zero')
            num = num[nonzero[0]:]
            if num.size > den.size:
                raise ModelError(
                    f'{name} is improper: numerator degree {num.size - 1} exceeds '
                    f'denominator degree {den.size - 1}')
        self.num: NDArray[np.float64] = num
        self.den: NDArray[np.float64] = den

    @classmethod
    def of(cls, model: Any, name: Optional[str] = None) -> 'TransferFunction':
        """
        Convert a model to a :class:`TransferFunction` (itself if it is one).

        Parameters
        ----------
        model : TransferFunction, tuple (num, den) or float
            Anything with ``.num``/``.den``, a pair of coefficient sequences,
            or a constant gain (converted with ``strict=False``).
        name : str, optional
            Name used in error messages.

        """
        if isinstance(model, TransferFunction):
            return model
        if hasattr(model, 'num') and hasattr(model, 'den'):
            return cls(model.num, model.den, str(name or getattr(model, 'name', 'model')),
                       strict=False)
        if isinstance(model, tuple) and len(model) == 2:
            return cls(model[0], model[1], name or 'model', strict=False)
        try:
            gain = float(model)
        except (TypeError, ValueError):
            raise ModelError(f'cannot use {model!r} as a transfer function') from None
        return cls([gain], [1.0], name or 'gain', strict=False)

    @property
    def order(self) -> int:
        """Denominator degree n."""
        return degree(self.den)

    @property
    def relative_degree(self) -> int:
        """Denominator degree minus numerator degree (negative if improper)."""
        return int(self.den.size - self.num.size)

    @property
    def is_proper(self) -> bool:
        """Tell whether deg num <= deg den."""
        return self.relative_degree >= 0

    def evaluate(self, s: Any) -> Any:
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

    def frequency_response(self, omega: ArrayLike) -> NDArray[np.complex128]:
        """Return G(j omega) for angular frequencies `omega` (rad/s), shape (k,)."""
        return self.evaluate(1j * np.asarray(omega, dtype=float))

    def dc_gain(self) -> float:
        """Return G(0); ``inf`` for a model with a pole at s = 0."""
        if self.den[-1] == 0.0:
            return math.inf
        return float(self.num[-1] / self.den[-1])

    def poles(self) -> NDArray[Any]:
        """Return the roots of the denominator (rad/s), shape (n,), real or complex."""
        return np.roots(self.den)

    def zeros(self) -> NDArray[Any]:
        """Return the roots of the numerator (rad/s), shape (m,), real or complex."""
        return np.roots(self.num)

    def to_state_space(self) -> Tuple[NDArray[np.float64], ...]:
        """
        Return a controllable-canonical realisation (A, B, C, D).

        Returns
        -------
        tuple of ndarray
            A (n, n), B (n, 1), C (1, n), D (1, 1).

        Raises
        ------
        ModelError
            For an improper transfer function.

        """
        if not self.is_proper:
            raise ModelError(f'{self.name}: an improper transfer function has no realisation')
        from scipy import signal  # where used: a --help starts without scipy
        return tuple(signal.tf2ss(self.num, self.den))

    def __add__(self, other: Any) -> 'TransferFunction':
        """Parallel connection."""
        other = TransferFunction.of(other)
        if np.array_equal(self.den, other.den):
            return TransferFunction(poly_add(self.num, other.num), self.den, strict=False)
        return TransferFunction(
            poly_add(poly_mul(self.num, other.den), poly_mul(other.num, self.den)),
            poly_mul(self.den, other.den), strict=False)

    __radd__ = __add__

    def __neg__(self) -> 'TransferFunction':
        """Sign change."""
        return TransferFunction(-self.num, self.den, strict=False)

    def __sub__(self, other: Any) -> 'TransferFunction':
        """Difference."""
        return self + (-TransferFunction.of(other))

    def __rsub__(self, other: Any) -> 'TransferFunction':
        """Difference with the operands swapped."""
        return TransferFunction.of(other) - self

    def __mul__(self, other: Any) -> 'TransferFunction':
        """Series connection ``self * other``."""
        other = TransferFunction.of(other)
        return TransferFunction(poly_mul(self.num, other.num), poly_mul(self.den, other.den),
                                name=f'{self.name}*{other.name}', strict=False)

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> 'TransferFunction':
        """Division; the divisor must not be identically zero."""
        other = TransferFunction.of(other)
        if not np.any(other.num):
            raise ModelError('division by an identically zero transfer function')
        return TransferFunction(poly_mul(self.num, other.den), poly_mul(self.den, other.num),
                                strict=False)

    def inverse_times(self, other: 'TransferFunction') -> 'TransferFunction':
        """Return ``other / self`` (for example Q * Pn^-1), checked for properness."""
        return TransferFunction(np.polymul(other.num, self.den),
                                np.polymul(other.den, self.num),
                                name=f'{other.name}/{self.name}')

    def __repr__(self) -> str:
        """Short text form."""
        return f'TransferFunction(num={self.num.tolist()}, den={self.den.tolist()})'
