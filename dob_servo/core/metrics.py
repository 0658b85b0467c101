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
Performance metrics of sampled responses.

All functions take time stamps ``t`` (s), shape (n,), strictly increasing, and
samples of the same shape. Integrals use the trapezoid rule; crossing times are
interpolated linearly between samples. Durations (rise, peak, settling time)
are measured from the step instant ``t_step``. A quantity that the record does
not reach (a rise that never ends, a response that never settles) is ``inf``;
empty, mismatched or non-finite input raises :class:`ConfigError`.
"""

from dataclasses import asdict, dataclass
import math
from typing import Any, Dict, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import positive_number
from .errors import ConfigError

__all__ = ['attenuation', 'control_effort', 'deviation_after', 'disturbance_metrics',
           'DisturbanceMetrics', 'fit_sine', 'iae', 'ise', 'itae', 'overshoot', 'peak',
           'rise_time', 'rms', 'settling_time', 'SineFit', 'steady_state_error', 'step_metrics',
           'StepMetrics', 'time_in_saturation', 'tracking_metrics', 'TrackingMetrics']


# -- input checks -----------------------------------------------------------------------------

def _array(values: ArrayLike, what: str) -> NDArray[np.float64]:
    try:
        array = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f'{what} must be numeric samples, got {type(values).__name__}') from None
    if array.ndim != 1:
        raise ConfigError(f'{what} must be a 1-D array, got shape {array.shape}')
    if array.size == 0:
        raise ConfigError(f'{what} is empty')
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise ConfigError(
            f'{what} has {bad.size} non-finite sample(s), first at index {bad[0]} '
            f'({array[bad[0]]!r})')
    return array


def _series(t: ArrayLike, y: ArrayLike, what: str = 'y',
            minimum: int = 2) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = _array(t, 't')
    y = _array(y, what)
    if t.shape != y.shape:
        raise ConfigError(f't has shape {t.shape} but {what} has shape {y.shape}')
    if t.size < minimum:
        raise ConfigError(f'need at least {minimum} samples, got {t.size}')
    if np.any(np.diff(t) <= 0.0):
        raise ConfigError('t must be strictly increasing')
    return t, y


def _window(t: NDArray[np.float64], y: NDArray[np.float64], start: Optional[float],
            end: Optional[float], what: str) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
    start = t[0] if start is None else float(start)
    end = t[-1] if end is None else float(end)
    mask = (t >= start) & (t <= end)
    if np.count_nonzero(mask) < 2:
        raise ConfigError(
            f'{what}: fewer than 2 samples in the window [{start:g}, {end:g}] s '
            f'(record spans [{t[0]:g}, {t[-1]:g}] s)')
    return t[mask], y[mask]


def _crossing(t: NDArray[np.float64], z: NDArray[np.float64], level: float,
              start: int = 0) -> Tuple[float, Optional[int]]:
    """First time at or after index `start` at which z rises to `level`, interpolated."""
    above = np.flatnonzero(z[start:] >= level)
    if above.size == 0:
        return math.inf, None
    k = start + int(above[0])
    if k == 0 or z[k - 1] >= level:
        return float(t[k]), k
    frac = (level - z[k - 1]) / (z[k] - z[k - 1])
    return float(t[k - 1] + frac * (t[k] - t[k - 1])), k


class _Record:
    """Mixin of the result dataclasses."""

    def as_dict(self) -> Dict[str, Any]:
        """Return the fields as a dict of floats (nested results as dicts, None kept)."""
        return asdict(self)  # type: ignore[call-overload]  # every subclass is a dataclass


# -- integrals --------------------------------------------------------------------------------

def iae(t: ArrayLike, e: ArrayLike) -> float:
    """Integral of |e| dt (units of e times s), trapezoid rule."""
    t, e = _series(t, e, 'e')
    return float(np.trapezoid(np.abs(e), t))


def ise(t: ArrayLike, e: ArrayLike) -> float:
    """Integral of e^2 dt (units of e squared times s), trapezoid rule."""
    t, e = _series(t, e, 'e')
    return float(np.trapezoid(e * e, t))


def itae(t: ArrayLike, e: ArrayLike, t0: Optional[float] = None) -> float:
    """Integral of (t - t0) |e| dt (units of e times s^2); `t0` defaults to t[0]."""
    t, e = _series(t, e, 'e')
    t0 = t[0] if t0 is None else float(t0)
    return float(np.trapezoid((t - t0) * np.abs(e), t))


def rms(t: ArrayLike, x: ArrayLike) -> float:
    """Time-weighted RMS sqrt(integral x^2 dt / duration) (units of x)."""
    t, x = _series(t, x, 'x')
    return math.sqrt(np.trapezoid(x * x, t) / (t[-1] - t[0]))


# -- step response ----------------------------------------------------------------------------

def _normalised_step(t: ArrayLike, y: ArrayLike, t_step: Optional[float], t_end: Optional[float],
                     initial: Optional[float], final: Optional[float]
                     ) -> Tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    t, y = _series(t, y)
    t, y = _window(t, y, t_step, t_end, 'step metrics')
    initial = float(y[0]) if initial is None else float(initial)
    final = float(y[-1]) if final is None else float(final)
    size = final - initial
    if not math.isfinite(size) or size == 0.0:
        raise ConfigError(
            f'step metrics need final != initial, got initial {initial!r}, final {final!r}')
    return t, (y - initial) / size, initial, final


def rise_time(t: ArrayLike, y: ArrayLike, t_step: float = 0.0, t_end: Optional[float] = None,
              initial: Optional[float] = None, final: Optional[float] = None, low: float = 0.1,
              high: float = 0.9) -> float:
    """
    Rise time from `low` to `high` of the step (s), default 10-90 %.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and response.
    t_step, t_end : float, optional
        Analysis window (s); the step is applied at `t_step`.
    initial, final : float, optional
        Levels before and after the step; default y at the window ends.
    low, high : float
        Fractions of the step, ``0 <= low < high <= 1``.

    Returns
    -------
    float
        ``inf`` if `high` is never reached.

    """
    if not 0.0 <= low < high <= 1.0:
        raise ConfigError(f'rise time needs 0 <= low < high <= 1, got {low!r}, {high!r}')
    t, z, _, _ = _normalised_step(t, y, t_step, t_end, initial, final)
    t_low, k_low = _crossing(t, z, low)
    if k_low is None:
        return math.inf
    t_high, _ = _crossing(t, z, high, start=max(k_low - 1, 0))
    return t_high - t_low


def peak(t: ArrayLike, y: ArrayLike, t_step: float = 0.0, t_end: Optional[float] = None,
         initial: Optional[float] = None, final: Optional[float] = None) -> Tuple[float, float]:
    """
    Extreme value in the direction of the step and its time since `t_step`.

    Returns
    -------
    value : float
        Peak of y (units of y).
    time : float
        Peak time since `t_step` (s).

    """
    t, z, initial, final = _normalised_step(t, y, t_step, t_end, initial, final)
    k = int(np.argmax(z))
    return float(initial + z[k] * (final - initial)), float(t[k] - t[0])


def overshoot(t: ArrayLike, y: ArrayLike, t_step: float = 0.0, t_end: Optional[float] = None,
              initial: Optional[float] = None, final: Optional[float] = None) -> float:
    """Overshoot ``100 max(0, (peak - final) / (final - initial))`` (%)."""
    t, z, _, _ = _normalised_step(t, y, t_step, t_end, initial, final)
    return float(100.0 * max(0.0, np.max(z) - 1.0))


def settling_time(t: ArrayLike, y: ArrayLike, t_step: float = 0.0, t_end: Optional[float] = None,
                  initial: Optional[float] = None, final: Optional[float] = None,
                  band: float = 0.02) -> float:
    """
    Time since `t_step` after which y stays within ``band`` of the step around `final` (s).

    The exit from the band is interpolated linearly between the last sample
    outside and the first sample inside.

    Returns
    -------
    float
        ``inf`` when the last sample is still outside the band.

    """
    band = positive_number('settling band', band)
    t, z, _, _ = _normalised_step(t, y, t_step, t_end, initial, final)
    err = np.abs(z - 1.0)
    outside = np.flatnonzero(err > band)
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k == t.size - 1:
        return math.inf
    frac = (err[k] - band) / (err[k] - err[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]) - t[0])


def steady_state_error(t: ArrayLike, y: ArrayLike, reference: ArrayLike,
                       window: Optional[float] = None, t_end: Optional[float] = None) -> float:
    """
    Mean of reference - y over the last `window` seconds before `t_end`.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and output.
    reference : float or array_like, shape (n,)
        Reference value or samples.
    window : float, optional
        Averaging window (s); the last 10 % of the analysed record by default.
    t_end : float, optional
        End of the averaging window (s), t[-1] by default.

    """
    t, y = _series(t, y)
    r = np.broadcast_to(np.asarray(reference, dtype=float), t.shape)
    if not np.all(np.isfinite(r)):
        raise ConfigError('reference has non-finite samples')
    end = t[-1] if t_end is None else float(t_end)
    window = 0.1 * (end - t[0]) if window is None else positive_number('window', window)
    tw, e = _window(t, r - y, end - window, end, 'steady-state error')
    return float(np.trapezoid(e, tw) / (tw[-1] - tw[0]))


@dataclass(frozen=True)
class StepMetrics(_Record):
    """
    Step-response figures.

    Attributes
    ----------
    rise_time : float
        10-90 % rise time (s).
    peak : float
        Peak output (units of y).
    peak_time : float
        Time from the step to the peak (s).
    overshoot : float
        Overshoot (% of the step).
    settling_time : float
        Time from the step to stay within `band` of the final value (s).
    steady_state_error : float
        Mean reference - y over the last 10 % of the window (units of y).
    iae, ise, itae : float
        Integrals of |e|, e^2, (t - t_step)|e| over the window (y s, y^2 s, y s^2).
    band : float
        Settling band (fraction of the step).

    """

    rise_time: float
    peak: float
    peak_time: float
    overshoot: float
    settling_time: float
    steady_state_error: float
    iae: float
    ise: float
    itae: float
    band: float


def step_metrics(t: ArrayLike, y: ArrayLike, reference: float = 1.0, t_step: float = 0.0,
                 t_end: Optional[float] = None, initial: float = 0.0,
                 band: float = 0.02) -> 'StepMetrics':
    """
    Compute the :class:`StepMetrics` of a step of size `reference` applied at `t_step`.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and output.
    reference : float
        Final reference value (the settling and overshoot target).
    t_step, t_end : float, optional
        Analysis window (s), e.g. ``t_end`` just before a later disturbance.
    initial : float
        Output level before the step.
    band : float
        Settling band as a fraction of the step (0.02 = 2 %).

    """
    t, y = _series(t, y)
    tw, yw = _window(t, y, t_step, t_end, 'step metrics')
    common: Dict[str, Any] = {'t_step': t_step, 't_end': t_end, 'initial': initial,
                              'final': reference}
    e = reference - yw
    value, time = peak(t, y, **common)
    return StepMetrics(
        rise_time=rise_time(t, y, **common), peak=value, peak_time=time,
        overshoot=overshoot(t, y, **common), settling_time=settling_time(t, y, band=band,
                                                                         **common),
        steady_state_error=steady_state_error(tw, yw, reference),
        iae=iae(tw, e), ise=ise(tw, e), itae=itae(tw, e, t0=tw[0]), band=float(band))


# -- disturbance response ---------------------------------------------------------------------

def deviation_after(t: ArrayLike, y: ArrayLike, t_d: float, window: float,
                    baseline: Optional[float] = None,
                    pre_window: Optional[float] = None) -> Tuple[float, float, float]:
    """
    Peak and RMS deviation of y in ``[t_d, t_d + window]`` from a baseline.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and output.
    t_d : float
        Disturbance onset (s).
    window : float
        Length of the analysed interval (s).
    baseline : float, optional
        Reference level (e.g. the reference); by default the mean of y over
        ``[t_d - pre_window, t_d)``.
    pre_window : float, optional
        Length (s) of that pre-disturbance average; by default `window` / 10.

    Returns
    -------
    peak : float
        max |y - baseline| in the window (units of y).
    rms : float
        Time-weighted RMS of y - baseline in the window (units of y).
    baseline : float
        The level used.

    """
    t, y = _series(t, y)
    window = positive_number('disturbance window', window)
    if baseline is None:
        pre = window / 10.0 if pre_window is None else positive_number('pre_window', pre_window)
        mask = (t >= t_d - pre) & (t < t_d)
        if not np.any(mask):
            raise ConfigError(f'no samples before the disturbance at {t_d:g} s for the baseline')
        baseline = float(np.mean(y[mask]))
    tw, yw = _window(t, y, t_d, t_d + window, 'disturbance deviation')
    dev = yw - float(baseline)
    return float(np.max(np.abs(dev))), rms(tw, dev), float(baseline)


@dataclass(frozen=True)
class SineFit(_Record):
    """
    Least-squares fit ``y ~ offset + amplitude sin(2 pi f t + phase)``.

    Attributes
    ----------
    amplitude : float
        Fitted amplitude (units of y).
    phase : float
        Phase (rad) of the sine at t = 0.
    offset : float
        Mean level (units of y).
    residual_rms : float
        RMS of the fit residual (units of y).
    half_peak_to_peak : float
        (max - min) / 2 over the same window (units of y).
    frequency_hz : float
        Frequency used (Hz).
    start, end : float
        Fitted window (s), a whole number of periods.

    """

    amplitude: float
    phase: float
    offset: float
    residual_rms: float
    half_peak_to_peak: float
    frequency_hz: float
    start: float
    end: float


def fit_sine(t: ArrayLike, y: ArrayLike, frequency_hz: float, periods: Optional[float] = None,
             t_min: Optional[float] = None) -> 'SineFit':
    """
    Fit a sinusoid of known frequency over the last whole periods of a record.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and signal.
    frequency_hz : float
        Known frequency (Hz).
    periods : int, optional
        Number of whole periods at the end of the record; by default as many
        as fit after `t_min`.
    t_min : float, optional
        Earliest time (s) the fit may use (skip the transient); t[0] by default.

    Returns
    -------
    SineFit

    """
    t, y = _series(t, y)
    frequency_hz = positive_number('sine frequency', frequency_hz)
    period = 1.0 / frequency_hz
    t_min = t[0] if t_min is None else float(t_min)
    available = int(math.floor((t[-1] - t_min) / period * (1.0 + 1e-12)))
    if periods is None:
        periods = available
    if isinstance(periods, bool) or int(periods) != periods or periods < 1:
        raise ConfigError(f'periods must be a positive integer, got {periods!r}')
    periods = int(periods)
    if periods > available or available < 1:
        raise ConfigError(
            f'sine fit needs {periods} whole period(s) of {period:g} s after {t_min:g} s; '
            f'the record gives {available}')
    start = t[-1] - periods * period
    tw, yw = _window(t, y, start - 1e-9 * period, t[-1], 'sine fit')
    if tw.size < 4:
        raise ConfigError('sine fit needs at least 4 samples in the window')
    phase_arg = 2.0 * np.pi * frequency_hz * tw
    basis = np.column_stack((np.ones_like(tw), np.sin(phase_arg), np.cos(phase_arg)))
    coef, *_ = np.linalg.lstsq(basis, yw, rcond=None)
    residual = yw - basis @ coef
    return SineFit(
        amplitude=float(math.hypot(coef[1], coef[2])), phase=float(math.atan2(coef[2], coef[1])),
        offset=float(coef[0]), residual_rms=float(math.sqrt(np.mean(residual ** 2))),
        half_peak_to_peak=float(0.5 * (np.max(yw) - np.min(yw))),
        frequency_hz=frequency_hz, start=float(tw[0]), end=float(tw[-1]))


def attenuation(amplitude_without: float, amplitude_with: float) -> Tuple[float, float]:
    """
    Attenuation between two amplitudes.

    Returns
    -------
    ratio : float
        ``amplitude_without / amplitude_with`` (absolute).
    ratio_db : float
        ``20 log10(ratio)`` (dB).

    """
    a = positive_number('amplitude without', amplitude_without)
    b = positive_number('amplitude with', amplitude_with)
    return a / b, 20.0 * math.log10(a / b)


@dataclass(frozen=True)
class DisturbanceMetrics(_Record):
    """
    Response to a disturbance starting at `t_d`.

    Attributes
    ----------
    peak_deviation : float
        max |y - baseline| in the window (units of y).
    rms_deviation : float
        RMS of y - baseline in the window (units of y).
    baseline : float
        Level the deviation is taken from (units of y).
    recovery_time : float
        Time from `t_d` until |y - baseline| stays within `band` times the peak
        deviation (s); ``inf`` if it does not.
    iae : float
        Integral of |y - baseline| over the window (units of y times s).
    sine : SineFit or None
        Fit at the disturbance frequency, when one is given.

    """

    peak_deviation: float
    rms_deviation: float
    baseline: float
    recovery_time: float
    iae: float
    sine: object = None


def disturbance_metrics(t: ArrayLike, y: ArrayLike, t_d: float, window: float,
                        baseline: Optional[float] = None, frequency_hz: Optional[float] = None,
                        band: float = 0.02) -> 'DisturbanceMetrics':
    """
    Compute the :class:`DisturbanceMetrics` of the window ``[t_d, t_d + window]``.

    Parameters
    ----------
    t, y : array_like, shape (n,)
        Times (s) and output.
    t_d : float
        Disturbance onset (s).
    window : float
        Analysed length (s).
    baseline : float, optional
        Level (e.g. the reference); pre-disturbance mean of y by default.
    frequency_hz : float, optional
        For a periodic disturbance: fit the steady sine over the whole periods
        of the window (the second half of the window, skipping the transient).
    band : float
        Recovery band as a fraction of the peak deviation.

    """
    t, y = _series(t, y)
    peak_dev, rms_dev, level = deviation_after(t, y, t_d, window, baseline)
    tw, yw = _window(t, y, t_d, t_d + window, 'disturbance metrics')
    dev = np.abs(yw - level)
    outside = np.flatnonzero(dev > positive_number('recovery band', band) * peak_dev)
    if outside.size == 0 or peak_dev == 0.0:
        recovery = 0.0
    elif outside[-1] == tw.size - 1:
        recovery = math.inf
    else:
        recovery = float(tw[outside[-1] + 1] - t_d)
    sine = None
    if frequency_hz is not None:
        sine = fit_sine(tw, yw, frequency_hz, t_min=t_d + 0.5 * window)
    return DisturbanceMetrics(peak_deviation=peak_dev, rms_deviation=rms_dev, baseline=level,
                              recovery_time=recovery, iae=float(np.trapezoid(dev, tw)),
                              sine=sine)


# -- tracking and control effort --------------------------------------------------------------

@dataclass(frozen=True)
class TrackingMetrics(_Record):
    """
    Tracking error e = r - y over a window.

    Attributes
    ----------
    max_error : float
        max |e| (units of y).
    rms_error : float
        Time-weighted RMS of e (units of y).
    iae, ise, itae : float
        Integrals of |e|, e^2, (t - t0)|e| (y s, y^2 s, y s^2).

    """

    max_error: float
    rms_error: float
    iae: float
    ise: float
    itae: float


def tracking_metrics(t: ArrayLike, r: ArrayLike, y: ArrayLike, t_start: Optional[float] = None,
                     t_end: Optional[float] = None) -> 'TrackingMetrics':
    """
    Compute the :class:`TrackingMetrics` of y following r in ``[t_start, t_end]``.

    Parameters
    ----------
    t, r, y : array_like, shape (n,)
        Times (s), reference and output.
    t_start, t_end : float, optional
        Analysis window (s), the whole record by default.

    """
    t, r = _series(t, r, 'r')
    _, y = _series(t, y, 'y')
    tw, e = _window(t, r - y, t_start, t_end, 'tracking metrics')
    return TrackingMetrics(max_error=float(np.max(np.abs(e))), rms_error=rms(tw, e),
                           iae=iae(tw, e), ise=ise(tw, e), itae=itae(tw, e))


def control_effort(t: ArrayLike, u: ArrayLike) -> Tuple[float, float]:
    """
    Peak and RMS of a control signal.

    Returns
    -------
    peak : float
        max |u| (units of u, V).
    rms : float
        Time-weighted RMS of u (V).

    """
    t, u = _series(t, u, 'u')
    return float(np.max(np.abs(u))), rms(t, u)


def time_in_saturation(t: ArrayLike, saturated: ArrayLike) -> Tuple[float, float]:
    """
    Time spent saturated, each flagged sample holding until the next one.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times (s).
    saturated : array_like of bool, shape (n,)
        Saturation flag per sample; the last sample holds for the median step.

    Returns
    -------
    seconds : float
        Total saturated time (s).
    fraction : float
        Share of the record duration (0..1).

    """
    flags = np.asarray(saturated)
    if flags.dtype != bool:
        if flags.dtype.kind not in 'iuf' or not np.all(np.isin(flags, (0, 1))):
            raise ConfigError('saturated must be a boolean array (or 0/1 values)')
        flags = flags.astype(bool)
    t, _ = _series(t, flags.astype(float), 'saturated')
    steps = np.diff(t)
    hold = np.append(steps, np.median(steps))
    total = float(np.sum(hold))
    seconds = float(np.sum(hold[flags]))
    return seconds, seconds / total
