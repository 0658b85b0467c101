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
Continuous time responses: scipy's lsim, exact step values, step peaks, sine amplitudes.

Every function takes a proper :class:`~dob_servo.core.xferfcn.TransferFunction`
(or anything :meth:`TransferFunction.of` accepts) and starts from a zero state.
"""

import math
from typing import Any, Callable, NamedTuple, Optional, Tuple, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, optimize, signal

from .errors import ConfigError, ModelError
from .freqresp import hz_to_rad_s
from .loops import ClosedLoop
from .xferfcn import TransferFunction

__all__ = ['attenuation_ratio', 'lsim', 'simulate_closed_loop', 'sine_amplitude', 'step_peak',
           'step_value', 'StepPrediction']

#: A signal given as samples on the time grid or as a function of t (s).
SignalLike = Union[ArrayLike, Callable[[float], float], None]
Matrices = Tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                 NDArray[np.float64]]


def _realisation(model: Any) -> Matrices:
    """Controllable-canonical realisation, balanced by a diagonal similarity (scipy)."""
    tf = TransferFunction.of(model)
    if not tf.is_proper:
        raise ModelError(f'{tf.name}: cannot simulate an improper transfer function')
    a, b, c, d = signal.tf2ss(tf.num, tf.den)
    if a.size:
        _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
        a = (a / scale[:, None]) * scale[None, :]
        b = b / scale[:, None]
        c = c * scale[None, :]
    return a, b, c, d


def _check_time(t: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ConfigError('time vector must be a finite 1-D array of at least 2 samples (s)')
    if np.any(np.diff(t) <= 0.0):
        raise ConfigError('time vector must be strictly increasing')
    return t


def _signal(values: SignalLike, t: NDArray[np.float64],
            what: str) -> Optional[NDArray[np.float64]]:
    if values is None:
        return None
    if callable(values):
        values = np.array([values(tk) for tk in t], dtype=float)
    values = np.broadcast_to(np.asarray(values, dtype=float), t.shape).copy()
    if not np.all(np.isfinite(values)):
        raise ConfigError(f'{what} signal has non-finite samples')
    return values


def lsim(model: Any, t: ArrayLike, u: SignalLike) -> NDArray[np.float64]:
    """
    Simulate a continuous SISO model with :func:`scipy.signal.lsim` (zero initial state).

    Parameters
    ----------
    model : TransferFunction
        Proper model.
    t : array_like, shape (n,)
        Strictly increasing times (s), starting at the initial instant.
    u : array_like or callable, shape (n,)
        Input samples (linearly interpolated between samples by scipy), or u(t).

    Returns
    -------
    ndarray, shape (n,)

    """
    t = _check_time(t)
    u = _signal(u, t, 'input')
    a, b, c, d = _realisation(model)
    if a.size == 0:
        return d[0, 0] * u
    _, y, _ = signal.lsim((a, b, c, d), u, t - t[0])
    return np.asarray(y, dtype=float)


def simulate_closed_loop(loop: ClosedLoop, t: ArrayLike, r: SignalLike = None,
                         d: SignalLike = None, noise: SignalLike = None) -> NDArray[np.float64]:
    """
    Continuous response y(t) of a :class:`ClosedLoop` to r(t), d(t) and zeta(t).

    Parameters
    ----------
    loop : ClosedLoop
        The loop, from :func:`closed_loop`.
    t : array_like, shape (n,)
        Times (s).
    r, d, noise : array_like or callable, optional
        Reference (rad), input disturbance (V) and measurement noise (rad),
        sampled on `t` (or functions of t); omitted signals are zero.

    Returns
    -------
    ndarray, shape (n,)
        True output y (rad), by superposition of the three paths.

    """
    t = _check_time(t)
    y = np.zeros_like(t)
    for model, values, what in ((loop.t_ry, r, 'reference'), (loop.t_yd, d, 'disturbance'),
                                (loop.t_yn, noise, 'noise')):
        values = _signal(values, t, what)
        if values is not None and np.any(values):
            y += lsim(model, t, values)
    return y


def _step_augmented(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n:] = b
    return m


def step_value(model: Any, t: ArrayLike) -> Union[float, NDArray[np.float64]]:
    """
    Return the exact unit-step response at times `t` (matrix exponential, no time grid).

    Parameters
    ----------
    model : TransferFunction
        Proper model.
    t : float or array_like, shape (k,)
        Times (s) >= 0.

    Returns
    -------
    float or ndarray, shape (k,)

    """
    a, b, c, d = _realisation(model)
    times = np.atleast_1d(np.asarray(t, dtype=float))
    if a.size == 0:
        out = np.full(times.shape, d[0, 0])
    else:
        m = _step_augmented(a, b)
        n = a.shape[0]
        out = np.array([(c @ linalg.expm(m * tk)[:n, n])[0] + d[0, 0] for tk in times])
    return out if np.ndim(t) else float(out[0])


def _impulse_value(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64],
                   t: float) -> float:
    return float((c @ linalg.expm(a * t) @ b)[0, 0])


def _default_horizon(model: Any) -> float:
    poles = TransferFunction.of(model).poles()
    slowest = np.min(np.abs(poles.real[poles.real < 0.0]), initial=np.inf)
    if not np.isfinite(slowest):
        return 10.0
    return float(min(max(10.0 / slowest, 1.0), 1e4))


class StepPrediction(NamedTuple):
    """
    Peak of a continuous unit-step response.

    Attributes
    ----------
    peak : float
        Largest output value (output units per unit step).
    peak_time : float
        Time of the peak (s).
    final_value : float
        DC gain G(0).
    overshoot_percent : float
        ``100 (peak - final) / |final|`` (%), 0 when the response does not exceed the final value.

    """

    peak: float
    peak_time: float
    final_value: float
    overshoot_percent: float


def step_peak(model: Any, t_final: Optional[float] = None,
              samples: int = 20001) -> StepPrediction:
    """
    Predict the step peak: dense grid, then the zero of the impulse response (brentq).

    Parameters
    ----------
    model : TransferFunction
        Strictly proper model (a feed-through only shifts the response by D).
    t_final : float, optional
        Search horizon (s); by default 10 times the slowest time constant.
    samples : int, optional
        Grid points used to bracket the peak.

    Returns
    -------
    StepPrediction

    """
    tf = TransferFunction.of(model)
    horizon = _default_horizon(tf) if t_final is None else float(t_final)
    if not (horizon > 0.0 and math.isfinite(horizon)):
        raise ConfigError(f'step peak horizon must be positive, got {t_final!r} s')
    t = np.linspace(0.0, horizon, int(samples))
    y = lsim(tf, t, np.ones_like(t))
    k = int(np.argmax(y))
    peak_time = float(t[k])
    a, b, c, _ = _realisation(tf)
    if 0 < k < t.size - 1 and a.size:
        lo, hi = t[k - 1], t[k + 1]
        f_lo, f_hi = _impulse_value(a, b, c, lo), _impulse_value(a, b, c, hi)
        if f_lo > 0.0 > f_hi:
            peak_time = optimize.brentq(lambda x: _impulse_value(a, b, c, x), lo, hi,
                                        xtol=1e-13, rtol=1e-13)
    peak = float(step_value(tf, peak_time))
    final = float(np.polyval(tf.num, 0.0) / np.polyval(tf.den, 0.0)) if tf.den[-1] else math.inf
    if math.isfinite(final) and final != 0.0:
        overshoot = max(0.0, 100.0 * (peak - final) / abs(final))
    else:
        overshoot = math.nan
    return StepPrediction(float(peak), float(peak_time), final, overshoot)


def sine_amplitude(model: Any, amplitude: float, frequency_hz: float) -> float:
    """
    Steady-state output amplitude for a sine input ``amplitude sin(2 pi f t)``.

    Returns
    -------
    float
        ``amplitude |G(j 2 pi f)|`` (output units).

    """
    gain = abs(TransferFunction.of(model).evaluate(1j * hz_to_rad_s(frequency_hz)))
    return float(abs(amplitude) * gain)


def attenuation_ratio(without: Any, with_: Any,
                      frequency_hz: float) -> Tuple[float, float]:
    """
    Ratio of the sine-disturbance amplitudes |T_yd,without| / |T_yd,with| at one frequency.

    Returns
    -------
    ratio : float
        Attenuation factor (> 1 means the second model attenuates more).
    ratio_db : float
        ``20 log10(ratio)`` (dB).

    """
    ratio = sine_amplitude(without, 1.0, frequency_hz) / sine_amplitude(with_, 1.0, frequency_hz)
    return ratio, 20.0 * math.log10(ratio)
