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
Robustness: the multiplicative uncertainty and the small-gain test of eq. (12).

The small-gain test of eq. (12) uses Delta = P/Pn - 1. For the paper's models
P has no integrator while Pn has one, so |Delta(0)| = 1 and |Delta| peaks at
about 18.3 near 0.026 rad/s: ||Delta Q||_inf <= 1 fails for every practical
tau although the closed loop is stable (the test is only sufficient).
:func:`smallest_tau` reports that instead of inventing a tau.
"""

from dataclasses import dataclass
import math
from typing import Any, NamedTuple, Optional

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from .errors import ConfigError
from .paper import PAPER_ORDER, PAPER_RELATIVE_DEGREE
from .qfilter import umeno_hori
from .xferfcn import cancel_origin, poly_mul, poly_sub, TransferFunction

__all__ = ['hinf_norm', 'hinf_norm_delta_q', 'HinfNorm', 'multiplicative_uncertainty',
           'smallest_tau', 'SmallGainResult']


def multiplicative_uncertainty(plant: Any, nominal: Any) -> TransferFunction:
    """
    Return Delta = P/Pn - 1 = (Np Dn - Nn Dp) / (Nn Dp), eq. (11), ``strict=False``.

    Only a common factor s^k is cancelled (exactly, see :func:`cancel_origin`),
    so that integrators shared by P and Pn do not show up as poles of Delta on
    the imaginary axis; any other common factor stays.
    """
    p, pn = TransferFunction.of(plant), TransferFunction.of(nominal)
    num, den = cancel_origin(poly_sub(poly_mul(p.num, pn.den), poly_mul(pn.num, p.den)),
                             poly_mul(pn.num, p.den))
    return TransferFunction(num, den, name='Delta', strict=False)


class HinfNorm(NamedTuple):
    """
    Peak gain over frequency.

    Attributes
    ----------
    norm : float
        sup_omega |G(j omega)| (absolute); ``inf`` for a pole on the imaginary
        axis or an improper G.
    omega : float
        Angular frequency of the peak (rad/s); 0 or ``inf`` for a limit.

    """

    norm: float
    omega: float


def _corner_frequencies(model: TransferFunction) -> NDArray[np.float64]:
    roots = np.concatenate((model.poles(), model.zeros()))
    mags = np.abs(roots)
    return mags[mags > 0.0]


def hinf_norm(model: Any, omega: Optional[ArrayLike] = None,
              points_per_decade: int = 200) -> HinfNorm:
    """
    Return the peak of |G(j omega)| with its frequency (dense log grid + bounded refinement).

    Parameters
    ----------
    model : TransferFunction
        The model G.
    omega : array_like, shape (k,), optional
        Grid (rad/s). By default 200 points per decade from 1e-4 times the
        smallest to 1e4 times the largest pole/zero magnitude; the limits at
        omega = 0 and omega -> inf are always included.
    points_per_decade : int, optional
        Density of the default grid.

    Returns
    -------
    HinfNorm

    Notes
    -----
    This is the L-infinity norm on the imaginary axis; it is the H-infinity
    norm only for a stable model (check the poles separately).

    """
    g = TransferFunction.of(model)
    if not g.is_proper:
        return HinfNorm(math.inf, math.inf)
    poles = g.poles()
    if poles.size and np.any(np.abs(poles.real) <= 1e-12 * np.maximum(1.0, np.abs(poles))):
        on_axis = poles[np.argmin(np.abs(poles.real))]
        return HinfNorm(math.inf, float(abs(on_axis.imag)))
    if omega is None:
        corners = _corner_frequencies(g)
        lo = corners.min() if corners.size else 1.0
        hi = corners.max() if corners.size else 1.0
        decades = math.log10(hi / lo) + 8.0
        omega = np.logspace(math.log10(lo) - 4.0, math.log10(hi) + 4.0,
                            int(decades * points_per_decade) + 1)
    omega = np.asarray(omega, dtype=float)
    omega = omega[omega > 0.0]
    if omega.size == 0:
        raise ConfigError('hinf_norm needs positive frequencies (rad/s)')
    mag = np.abs(g.frequency_response(omega))
    k = int(np.argmax(mag))
    best = HinfNorm(float(mag[k]), float(omega[k]))
    if omega.size >= 3:
        lo = math.log(omega[max(k - 1, 0)])
        hi = math.log(omega[min(k + 1, omega.size - 1)])
        res = optimize.minimize_scalar(lambda x: -abs(g.evaluate(1j * math.exp(x))),
                                       bounds=(lo, hi), method='bounded',
                                       options={'xatol': 1e-10})
        if -res.fun > best.norm:
            best = HinfNorm(float(-res.fun), float(math.exp(res.x)))
    dc = abs(g.evaluate(0.0))
    if dc > best.norm:
        best = HinfNorm(float(dc), 0.0)
    if g.relative_degree == 0:
        high = abs(g.num[0] / g.den[0])
        if high > best.norm:
            best = HinfNorm(float(high), math.inf)
    return best


def hinf_norm_delta_q(plant: Any, nominal: Any, q: Any,
                      omega: Optional[ArrayLike] = None) -> HinfNorm:
    """
    Return ||Delta Q||_inf of eq. (12), Delta = P/Pn - 1, and the frequency of the peak.

    Parameters
    ----------
    plant, nominal, q : TransferFunction
        P(s), Pn(s), Q(s).
    omega : array_like, optional
        Frequency grid (rad/s); see :func:`hinf_norm` for the default.

    Returns
    -------
    HinfNorm
        ``(norm, omega)``: the peak gain (absolute) and where it occurs (rad/s).

    """
    return hinf_norm(multiplicative_uncertainty(plant, nominal) * TransferFunction.of(q), omega)


@dataclass(frozen=True)
class SmallGainResult:
    """
    Outcome of the search for the smallest Q time constant that meets eq. (12).

    Attributes
    ----------
    tau : float or None
        Smallest tau (s) found with ||Delta Q||_inf <= 1, None if none in range.
    norm : float
        ||Delta Q||_inf at `tau`, or the smallest value seen in the scan when `tau` is None.
    omega : float
        Frequency of that peak (rad/s).
    tau_at_norm : float
        The tau (s) at which `norm` was evaluated.
    delta_stable : bool
        Whether Delta has all poles in the open left half plane (the small-gain
        theorem needs it).
    delta_dc : float
        |Delta(0)|, a lower bound of ||Delta Q||_inf for any Q with Q(0) = 1.
    reason : str
        Human-readable explanation.

    """

    tau: Optional[float]
    norm: float
    omega: float
    tau_at_norm: float
    delta_stable: bool
    delta_dc: float
    reason: str


def smallest_tau(plant: Any, nominal: Any, order: int = PAPER_ORDER,
                 relative_degree: int = PAPER_RELATIVE_DEGREE, tau_min: float = 1e-6,
                 tau_max: float = 10.0, coefficients: Optional[ArrayLike] = None,
                 points_per_decade: int = 10, tolerance: float = 1e-9,
                 rtol: float = 1e-6) -> SmallGainResult:
    """
    Find the smallest Umeno-Hori tau for which ||Delta Q||_inf <= 1, eq. (12).

    Parameters
    ----------
    plant, nominal : TransferFunction
        P(s) and Pn(s).
    order, relative_degree : int
        N and r of eq. (5).
    tau_min, tau_max : float
        Search range (s).
    coefficients : array_like, shape (N,), optional
        a_k of eq. (5) (binomial by default).
    points_per_decade : int
        Scan density in tau before the bisection.
    tolerance : float
        The test accepts ``norm <= 1 + tolerance`` (round-off at |Delta(0)| = 1).
    rtol : float
        Relative precision of the returned tau.

    Returns
    -------
    SmallGainResult
        ``tau`` is None when no tau in the range meets the test; ``reason`` says why.

    Notes
    -----
    The scan assumes the set of admissible tau is an interval reaching up to
    `tau_max` (true when larger tau only shrinks Q); a narrow admissible
    window between two scan points could be missed.

    """
    if not (0.0 < tau_min < tau_max and math.isfinite(tau_max)):
        raise ConfigError(f'need 0 < tau_min < tau_max < inf, got {tau_min!r}, {tau_max!r} s')
    delta = multiplicative_uncertainty(plant, nominal)
    poles = delta.poles()
    delta_stable = bool(np.all(poles.real < 0.0)) if poles.size else True
    delta_dc = float(abs(delta.evaluate(0.0))) if delta.den[-1] != 0.0 else math.inf

    def norm_at(tau: float) -> HinfNorm:
        q = umeno_hori(order, relative_degree, tau, coefficients)
        return hinf_norm(delta * TransferFunction.of(q))

    count = int(math.ceil(math.log10(tau_max / tau_min) * points_per_decade)) + 1
    taus = np.logspace(math.log10(tau_min), math.log10(tau_max), max(2, count))
    best = None
    previous = None
    for tau in taus:
        result = norm_at(tau)
        if best is None or result.norm < best[1].norm:
            best = (tau, result)
        if result.norm <= 1.0 + tolerance:
            if previous is None:
                tau_found, found = float(tau), result
                note = f'already met at tau_min = {tau_min:g} s'
            else:
                lo, hi = math.log(previous), math.log(tau)
                found = result
                while hi - lo > rtol:
                    mid = 0.5 * (lo + hi)
                    mid_result = norm_at(math.exp(mid))
                    if mid_result.norm <= 1.0 + tolerance:
                        hi, found = mid, mid_result
                    else:
                        lo = mid
                tau_found = math.exp(hi)
                note = f'smallest tau in [{tau_min:g}, {tau_max:g}] s'
            reason = (f'||Delta Q||_inf = {found.norm:.6g} <= 1 at tau = {tau_found:.6g} s '
                      f'({note})')
            if not delta_stable:
                reason += '; Delta is unstable, so the small-gain theorem does not apply'
            return SmallGainResult(tau_found, found.norm, found.omega, tau_found, delta_stable,
                                   delta_dc, reason)
        previous = tau
    assert best is not None, 'the scan has at least two points'
    tau_best, result = best
    reason = (f'no tau in [{tau_min:g}, {tau_max:g}] s gives ||Delta Q||_inf <= 1; the smallest '
              f'norm seen is {result.norm:.6g} at tau = {tau_best:.6g} s '
              f'(peak at {result.omega:.6g} rad/s).')
    if delta_dc > 1.0 + tolerance:
        reason += (f' |Delta(0)| = {delta_dc:.6g} > 1 and Q(0) = 1, so no tau can meet it.')
    else:
        reason += (f' |Delta(0)| = {delta_dc:.6g} with Q(0) = 1, so the norm is at least that;'
                   ' |Delta(j omega)| rises above 1 at frequencies where Q is still close to 1,'
                   ' only a very slow Q (tau beyond the range) could pass.')
    reason += (' The test of eq. (12) is sufficient, not necessary: check the closed-loop'
               ' poles for stability.')
    if not delta_stable:
        reason += ' Delta is unstable, so the small-gain theorem does not apply anyway.'
    return SmallGainResult(None, result.norm, result.omega, float(tau_best), delta_stable,
                           delta_dc, reason)
