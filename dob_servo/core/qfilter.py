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
Q filters of the disturbance observer.

The general low-pass form of Umeno and Hori, eq. (5) of the paper::

    Q(s) = (1 + sum_{k=1}^{N-r} a_k (tau s)^k) / (1 + sum_{k=1}^{N} a_k (tau s)^k)

with binomial coefficients a_k = C(N, k) by default; Kim and Chung's minimal
filters, eqs. (9) and (10). The paper's eq. (13) is
:func:`dob_servo.core.paper.paper_q`.
"""

import math
from typing import Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import positive_number
from .errors import ConfigError
from .xferfcn import TransferFunction

__all__ = ['balanced_relative_degree', 'binomial_coefficients', 'check_realizable',
           'kim_chung_first', 'kim_chung_second', 'umeno_hori']


def binomial_coefficients(order: int) -> NDArray[np.float64]:
    """Return a_1..a_N = C(N, k), shape (N,)."""
    return np.array([math.comb(order, k) for k in range(1, order + 1)], dtype=float)


def umeno_hori(order: int, relative_degree: int, tau: float,
               coefficients: Optional[ArrayLike] = None) -> TransferFunction:
    """
    Build the Umeno-Hori low-pass Q filter, eq. (5).

    Parameters
    ----------
    order : int
        N, the degree of the denominator (>= 1).
    relative_degree : int
        r, denominator degree minus numerator degree (1 <= r <= N).
    tau : float
        Filter time constant (s), positive.
    coefficients : array_like, shape (N,), optional
        a_1..a_N; binomial C(N, k) when omitted (all poles at -1/tau).

    Returns
    -------
    TransferFunction
        Q(s) with unit DC gain.

    Raises
    ------
    ConfigError
        For a non-integer or out-of-range order or relative degree, a bad tau,
        or coefficients of the wrong length or sign.

    """
    tau = positive_number('Q filter time constant tau', tau, 's')
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ConfigError(f'Q filter order N must be an integer >= 1, got {order!r}')
    if (isinstance(relative_degree, bool) or int(relative_degree) != relative_degree
            or not 1 <= relative_degree <= order):
        raise ConfigError(
            f'Q filter relative degree r must be an integer in [1, N={order}], '
            f'got {relative_degree!r}')
    order = int(order)
    relative_degree = int(relative_degree)
    if coefficients is None:
        a = binomial_coefficients(order)
    else:
        a = np.asarray(coefficients, dtype=float).ravel()
        if a.size != order or not np.all(np.isfinite(a)) or np.any(a <= 0.0):
            raise ConfigError(
                f'Q filter needs {order} positive finite coefficients a_1..a_N, got {a.tolist()}')
    # Ascending powers of s: a_k tau^k s^k.
    den_ascending = np.concatenate(([1.0], a * tau ** np.arange(1, order + 1)))
    num_ascending = den_ascending[:order - relative_degree + 1]
    return TransferFunction(num_ascending[::-1], den_ascending[::-1], name='Q')


def kim_chung_first(tau: float) -> TransferFunction:
    """Return eq. (9): Q(s) = 1 / (tau s + 1), the smallest filter for a first-order plant."""
    return umeno_hori(1, 1, tau)


def kim_chung_second(tau: float) -> TransferFunction:
    """Return eq. (10): Q(s) = (3 tau s + 1) / ((tau s)^3 + 3 (tau s)^2 + 3 tau s + 1)."""
    return umeno_hori(3, 2, tau)


def balanced_relative_degree(order: int) -> float:
    """
    Return r = (N + 1) / 2, eq. (8).

    The relative degree at which the low-frequency slope of |1 - Q| equals the
    high-frequency slope of |Q| (eqs. 6-7). May be fractional: then no filter of
    that order balances exactly.
    """
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ConfigError(f'Q filter order N must be an integer >= 1, got {order!r}')
    return (order + 1) / 2


def check_realizable(q: TransferFunction, nominal: TransferFunction) -> None:
    """
    Check that Q Pn^-1 is proper, i.e. r(Q) >= r(Pn).

    Raises
    ------
    ConfigError
        If the relative degree of `q` is smaller than that of `nominal`.

    """
    if q.relative_degree < nominal.relative_degree:
        raise ConfigError(
            f'Q filter relative degree r={q.relative_degree} is smaller than the nominal '
            f"model's relative degree {nominal.relative_degree}: Q*Pn^-1 would be improper")
