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
Identification of the nominal model Pn(s) from a sampled record, by output error.

The model is ``Pn(s) = K / (s (T s + 1))`` (``order=2``, the paper's form) or
``K / (s (T1 s + 1) (T2 s + 1))`` (``order=3``), from the input u (V) to the
position y (rad). The fit simulates the model's position from the recorded
input (zero-order hold, as the plant applies it) and minimises the squared
position error: an output-error fit. An equation-error (ARX) fit on
differences of y is badly biased on encoder data, where one step moves less
than a count; the output error sees quantisation only as white noise on y.

For fixed time constants the simulated position is linear in K and in the
free response of the model (initial position and velocity), so those come
from linear least squares and only the time constants are searched
(variable projection): a log-spaced grid, then a refinement within its range (a
bounded scalar search for one time constant, trust-region least squares for two). The
input-to-output delay (0 to 2 samples, or the sample before: -1) is chosen
by the residual.

The fit refuses a record it cannot trust (:class:`IdentificationError`):
no input, and too little excitation, judged by the relative standard error
of K and of each T from the residual and the Jacobian (as if the residual
were white: a misfit of the model's form shows in ``nrmse`` instead).
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, signal

from .errors import DobServoError

__all__ = ['DOUBLE_LAG_RESIDUAL', 'excited_band', 'fit_nominal_model', 'IdentificationError',
           'IdentifiedModel', 'MAX_RELATIVE_ERROR', 'model_position']

#: Largest relative standard error (of K and of each T) the fit accepts.
MAX_RELATIVE_ERROR = 0.05
#: Share of the input's largest power spectral density that counts as excited.
BAND_FLOOR = 0.01
#: Residual (rad) of each sample that stands for two equal time constants in the search.
DOUBLE_LAG_RESIDUAL = 1e3
#: Input-to-output delays (samples) tried; -1: the input sample after the position.
DELAYS = (-1, 0, 1, 2)


class IdentificationError(DobServoError):
    """A record from which the model cannot be identified; the message says why."""


@dataclass
class IdentifiedModel:
    """
    A fitted nominal model and the evidence of the fit.

    Attributes
    ----------
    gain : float
        K (rad/(V s)).
    time_constants : tuple of float
        T, or (T1, T2) for order 3 (s), largest first.
    num, den : list of float
        Pn(s) in descending powers of s, the controller's ``nominal.num`` and
        ``nominal.den``.
    nrmse : float
        ||y - y_model|| / ||y - mean(y)|| of the fitted positions.
    samples : int
        Samples fitted.
    delay_steps : int
        The input-to-output delay chosen (samples).
    relative_errors : dict
        Relative standard error of ``K`` and of each ``T``.
    excited_band_hz : tuple of float
        Lowest and highest frequency (Hz) where the input's power spectral
        density is within 20 dB of its peak.

    """

    gain: float
    time_constants: tuple
    num: list
    den: list
    nrmse: float
    samples: int
    delay_steps: int
    relative_errors: dict
    excited_band_hz: tuple

    def as_dict(self) -> dict:
        """
        Return the JSON form (``K``, ``T``, ``nominal.num``, ``nominal.den``...).

        Returns
        -------
        dict
            Plain floats and lists.

        """
        out = {'K': self.gain, 'T': self.time_constants[0] if len(self.time_constants) == 1
               else list(self.time_constants),
               'nominal.num': self.num, 'nominal.den': self.den, 'nrmse': self.nrmse,
               'samples': self.samples, 'delay_steps': self.delay_steps,
               'relative_errors': dict(self.relative_errors),
               'excited_band_hz': list(self.excited_band_hz)}
        return out


def _denominator(time_constants: Sequence[float]) -> NDArray[np.float64]:
    den = np.array([1.0, 0.0])
    for tc in time_constants:
        den = np.polymul(den, [tc, 1.0])
    return np.asarray(den, dtype=float)


def _shift(u: NDArray[np.float64], delay: int) -> NDArray[np.float64]:
    if delay == 0:
        return u
    if delay > 0:
        return np.concatenate((np.full(delay, u[0]), u[:-delay]))
    return np.concatenate((u[-delay:], np.full(-delay, u[-1])))


def _basis(u: NDArray[np.float64], dt: float, time_constants: Sequence[float],
           delay: int) -> NDArray[np.float64]:
    """Columns: the zero-state position for K = 1, then the model's free responses."""
    shifted = _shift(u, delay)
    # 1 / (s prod(T_i s + 1)) = 1/s + sum_i c_i / (T_i s + 1) (distinct T_i), each part held
    # over dt in closed form: 1/s -> dt / (z - 1), 1/(T s + 1) -> (1 - a) / (z - a).
    forced = signal.lfilter([0.0, dt], [1.0, -1.0], shifted)
    for i, tc in enumerate(time_constants):
        others = [o for j, o in enumerate(time_constants) if j != i]
        residue = -tc * np.prod([tc / (tc - o) for o in others]) if others else -tc
        a = math.exp(-dt / tc)
        forced = forced + residue * signal.lfilter([0.0, 1.0 - a], [1.0, -a], shifted)
    t = np.arange(u.size) * dt
    columns = [forced, np.ones_like(t)]
    columns += [np.exp(-t / tc) for tc in time_constants]
    return np.column_stack(columns)


def _solve(y: NDArray[np.float64], basis: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    scale = np.linalg.norm(basis, axis=0)
    scale[scale == 0.0] = 1.0
    coef, *_ = np.linalg.lstsq(basis / scale, y, rcond=None)
    coef = coef / scale
    return coef, y - basis @ coef


def model_position(u: ArrayLike, dt: float, gain: float, time_constants: Sequence[float],
                   delay: int = 0) -> NDArray[np.float64]:
    """
    Return the position (rad) of K / (s prod(T s + 1)) from rest under the held input u.

    Parameters
    ----------
    u : array_like, shape (n,)
        Input (V), held over each sample.
    dt : float
        Sample time (s).
    gain : float
        K (rad/(V s)).
    time_constants : sequence of float
        T (s).
    delay : int
        Input-to-output delay (samples).

    Returns
    -------
    ndarray, shape (n,)
        Position (rad).

    """
    return gain * _basis(np.asarray(u, dtype=float), dt, time_constants, delay)[:, 0]


def excited_band(u: ArrayLike, dt: float) -> tuple[float, float]:
    """
    Return the band (Hz) where the input's power spectral density is within 20 dB of its peak.

    Parameters
    ----------
    u : array_like
        Input (V).
    dt : float
        Sample time (s).

    Returns
    -------
    tuple of float
        ``(lowest, highest)`` frequency (Hz); the mean is removed first.

    """
    values = np.asarray(u, dtype=float)
    freq, psd = signal.welch(values - values.mean(), fs=1.0 / dt,
                             nperseg=min(values.size, 4096))
    keep = (psd >= BAND_FLOOR * psd.max()) & (freq > 0.0)
    if not np.any(keep):
        return (0.0, 0.0)
    return (float(freq[keep].min()), float(freq[keep].max()))


def _residual(y: NDArray[np.float64], u: NDArray[np.float64], dt: float,
              log_tc: NDArray[np.float64], delay: int) -> Optional[NDArray[np.float64]]:
    """Return the position error (rad) of the best fit with these time constants, or None."""
    time_constants = sorted(np.exp(log_tc), reverse=True)
    if len(time_constants) > 1 and time_constants[1] > (1.0 - 1e-6) * time_constants[0]:
        return None  # a double lag: the partial fractions do not hold
    return _solve(y, _basis(u, dt, time_constants, delay))[1]


def _residual_norm(y: NDArray[np.float64], u: NDArray[np.float64], dt: float,
                   log_tc: NDArray[np.float64], delay: int) -> float:
    residual = _residual(y, u, dt, log_tc, delay)
    return math.inf if residual is None else float(residual @ residual)


def _search(y: NDArray[np.float64], u: NDArray[np.float64], dt: float, order: int,
            delay: int) -> tuple[NDArray[np.float64], float]:
    span = u.size * dt
    grid = np.linspace(math.log(0.5 * dt), math.log(max(10.0 * span, 1.0)), 40)
    if order == 2:
        costs = [_residual_norm(y, u, dt, np.array([g]), delay) for g in grid]
        best = int(np.argmin(costs))
        lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]
        found = optimize.minimize_scalar(
            lambda g: _residual_norm(y, u, dt, np.array([g]), delay), bounds=(lo, hi),
            method='bounded', options={'xatol': 1e-10})
        return np.array([found.x]), float(found.fun)
    coarse = grid[::2]
    pairs = [(a, b) for i, a in enumerate(coarse) for b in coarse[i + 1:]]
    costs = [_residual_norm(y, u, dt, np.array(p), delay) for p in pairs]
    start = np.array(pairs[int(np.argmin(costs))])

    def residual(log_tc: NDArray[np.float64]) -> NDArray[np.float64]:
        found = _residual(y, u, dt, log_tc, delay)
        return np.full(y.size, DOUBLE_LAG_RESIDUAL) if found is None else found

    # Trust-region least squares on the projected residual from the best pair of the grid,
    # within the grid's range: the optimum a Nelder-Mead search finds (to 1e-10 of K and T
    # here) in a few % of the calls. Its cost is half the sum of squares.
    found = optimize.least_squares(residual, start, method='trf', bounds=(grid[0], grid[-1]),
                                   xtol=1e-14, ftol=1e-15, gtol=1e-15)
    return np.asarray(found.x), 2.0 * float(found.cost)


def _relative_errors(u: NDArray[np.float64], dt: float, time_constants: Sequence[float],
                     delay: int, coef: NDArray[np.float64],
                     residual: NDArray[np.float64]) -> dict:
    """Relative standard errors of K and T from the Jacobian of the fitted model (`coef`)."""
    def positions(theta: NDArray[np.float64]) -> NDArray[np.float64]:
        k, tcs, free = theta[0], theta[1:1 + len(time_constants)], theta[1 + len(time_constants):]
        basis = _basis(u, dt, [float(v) for v in np.exp(tcs)], delay)
        return basis @ np.concatenate(([k], free))

    gain = float(coef[0])
    theta = np.concatenate(([gain], np.log(time_constants), coef[1:]))
    jac = np.empty((residual.size, theta.size))
    for j in range(theta.size):
        step = 1e-6 * max(abs(theta[j]), 1e-3)
        plus, minus = theta.copy(), theta.copy()
        plus[j] += step
        minus[j] -= step
        jac[:, j] = (positions(plus) - positions(minus)) / (2.0 * step)
    dof = max(residual.size - theta.size, 1)
    sigma2 = float(residual @ residual) / dof
    try:
        cov = sigma2 * np.linalg.pinv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return {'K': math.inf, 'T': [math.inf] * len(time_constants)}
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    t_errors = [float(s) for s in std[1:1 + len(time_constants)]]  # d log T = dT / T
    return {'K': float(std[0] / abs(gain)) if gain else math.inf,
            'T': t_errors[0] if len(t_errors) == 1 else t_errors}


def fit_nominal_model(y: ArrayLike, u: ArrayLike, dt: float, order: int = 2,
                      max_relative_error: float = MAX_RELATIVE_ERROR,
                      delays: Optional[Sequence[int]] = None) -> IdentifiedModel:
    """
    Fit Pn(s) = K / (s (T s + 1)) (or one order higher) to a record, by output error.

    Parameters
    ----------
    y : array_like, shape (n,)
        Measured position (rad), quantised or noisy.
    u : array_like, shape (n,)
        The input applied (V), held over each sample.
    dt : float
        Sample time (s).
    order : {2, 3}
        Model order (one integrator and order - 1 lags).
    max_relative_error : float
        Largest relative standard error of K and of each T accepted.
    delays : sequence of int, optional
        Input-to-output delays (samples) to try; default :data:`DELAYS`.

    Returns
    -------
    IdentifiedModel

    Raises
    ------
    IdentificationError
        Too few samples, no input, a non-finite sample, or too little
        excitation (a standard error above `max_relative_error`; the message
        names the excited band).

    """
    y = np.asarray(y, dtype=float)
    u = np.asarray(u, dtype=float)
    if order not in (2, 3):
        raise IdentificationError(f'order must be 2 or 3, got {order}')
    if y.shape != u.shape or y.ndim != 1:
        raise IdentificationError(f'position and input differ in shape: {y.shape}, {u.shape}')
    if y.size < 50:
        raise IdentificationError(f'{y.size} samples: too few to fit (at least 50)')
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(u))):
        raise IdentificationError('the record holds non-finite samples (NaN or inf)')
    if np.ptp(u) == 0.0:
        raise IdentificationError(f'no input signal: the input is constant ({u[0]:g} V)')
    band = excited_band(u, dt)
    searched = [(delay, *_search(y, u, dt, order, delay))
                for delay in (DELAYS if delays is None else delays)]
    delay, log_tc, _ = min(searched, key=lambda found: found[2])
    time_constants = sorted((float(v) for v in np.exp(log_tc)), reverse=True)
    coef, residual = _solve(y, _basis(u, dt, time_constants, delay))
    gain = float(coef[0])
    errors = _relative_errors(u, dt, time_constants, delay, coef, residual)
    t_errors = list(np.atleast_1d(errors['T']))
    worst = max([errors['K']] + t_errors)
    if not worst <= max_relative_error:
        # The corner of the least certain time constant (of T when K is the worst).
        uncertain = int(np.argmax(t_errors)) if max(t_errors) >= errors['K'] else 0
        raise IdentificationError(
            f'too little excitation: the input excites {band[0]:.3g}-{band[1]:.3g} Hz, which '
            f'leaves K or T uncertain by {100 * worst:.3g} % (at most '
            f'{100 * max_relative_error:.3g} % accepted); excite around the corner '
            f'1/(2 pi T) = {1.0 / (2 * math.pi * time_constants[uncertain]):.3g} Hz'
            + (' or fit one order lower' if order == 3 and uncertain == 1 else ''))
    spread = np.linalg.norm(y - y.mean())
    nrmse = float(np.linalg.norm(residual) / spread) if spread > 0 else math.inf
    den = _denominator(time_constants)
    return IdentifiedModel(
        gain=gain, time_constants=tuple(time_constants), num=[gain],
        den=[float(v) for v in den], nrmse=nrmse, samples=int(y.size), delay_steps=delay,
        relative_errors=errors, excited_band_hz=band)
