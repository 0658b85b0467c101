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
Recognition of the reference and disturbance signals from their samples.

A bag that records its nodes' parameters says what the reference and the
disturbance were (:mod:`dob_servo.report.recorded_signals` reads them); a bag
without that record (an older recorder, another tool) gets them recognised
from the recorded samples: none, step or sine, with amplitude, onset and
frequency (:func:`recognise`). Times are s, frequencies Hz.
"""

from dataclasses import asdict, dataclass
import math

import numpy as np
from scipy import optimize

__all__ = ['estimate_frequency', 'fit_sines', 'recognise', 'SignalInfo']


@dataclass(frozen=True)
class SignalInfo:
    """
    A reference or disturbance signal recognised from its samples.

    Attributes
    ----------
    kind : {'none', 'step', 'sine', 'other'}
        Shape; ``step`` also covers a constant nonzero signal (a step at t[0]).
    amplitude : float
        Step size or sine amplitude (signal units).
    offset : float
        Level before the step, or the mean of the sine.
    start_time : float
        Step instant or sine onset (s).
    frequency_hz : float
        Sine frequency (Hz), NaN otherwise.
    source : {'samples', 'parameters'}
        Recognised from the samples, or read from the recorded parameters.
    profile : str
        The recorded profile kind (``square``, ``chirp``...), '' when recognised.

    """

    kind: str
    amplitude: float = 0.0
    offset: float = 0.0
    start_time: float = 0.0
    frequency_hz: float = math.nan
    source: str = 'samples'
    profile: str = ''

    def describe(self, unit=''):
        """Return a short text such as ``sine 3 V at 1 Hz``."""
        unit = f' {unit}' if unit else ''
        if self.kind == 'none':
            return 'none'
        if self.kind == 'step':
            return f'step of {self.amplitude:.4g}{unit} at {self.start_time:.4g} s'
        if self.kind == 'sine':
            return (f'sine of amplitude {self.amplitude:.4g}{unit} at '
                    f'{self.frequency_hz:.6g} Hz from {self.start_time:.4g} s')
        if self.profile:
            return f'{self.profile} (neither step nor sine)'
        return 'other (neither step nor sine)'

    def as_dict(self):
        """Return the fields as a dict."""
        return asdict(self)


def _sine_basis(t, frequencies):
    columns = [np.ones_like(t)]
    for f in frequencies:
        arg = 2.0 * np.pi * f * t
        columns += [np.sin(arg), np.cos(arg)]
    return np.column_stack(columns)


def fit_sines(t, y, frequencies):
    """
    Least-squares fit ``y ~ c + sum_i A_i sin(2 pi f_i t + phi_i)`` for known frequencies.

    Parameters
    ----------
    t, y : ndarray, shape (n,)
        Times (s) and samples.
    frequencies : sequence of float
        Frequencies (Hz); they need not be commensurate.

    Returns
    -------
    offset : float
        The constant c.
    amplitudes : ndarray, shape (m,)
        A_i (units of y).
    components : ndarray, shape (m, n)
        Each fitted sinusoid sampled on `t`.
    residual : ndarray, shape (n,)
        y minus the whole fit.

    """
    basis = _sine_basis(t, frequencies)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    components = np.array([basis[:, 1 + 2 * i:3 + 2 * i] @ coef[1 + 2 * i:3 + 2 * i]
                           for i in range(len(frequencies))])
    amplitudes = np.hypot(coef[1::2], coef[2::2])
    return float(coef[0]), amplitudes, components.reshape(len(frequencies), t.size), \
        y - basis @ coef


def _fit_residual(t, x, f):
    return float(np.sum(fit_sines(t, x, [f])[3] ** 2))


def estimate_frequency(t, x):
    """
    Estimate the frequency (Hz) of a sampled sinusoid: FFT peak, refined by least squares.

    Parameters
    ----------
    t, x : ndarray, shape (n,)
        Uniformly sampled times (s) and signal.

    Returns
    -------
    float

    """
    n = x.size
    dt = (t[-1] - t[0]) / (n - 1)
    pad = 1 << int(math.ceil(math.log2(8 * n)))
    spectrum = np.abs(np.fft.rfft((x - np.mean(x)) * np.hanning(n), pad))
    spectrum[0] = 0.0
    k = int(np.argmax(spectrum))
    df = 1.0 / (pad * dt)
    lo, hi = max((k - 2) * df, 0.25 * df), (k + 2) * df
    res = optimize.minimize_scalar(lambda f: _fit_residual(t, x, f), bounds=(lo, hi),
                                   method='bounded', options={'xatol': 1e-9})
    return float(res.x)


def recognise(t, x):
    """
    Recognise a reference or disturbance signal from its samples.

    Parameters
    ----------
    t, x : ndarray, shape (n,)
        Times (s) and samples.

    Returns
    -------
    SignalInfo

    """
    scale = float(np.max(np.abs(x)))
    if scale == 0.0:
        return SignalInfo('none')
    jumps = np.flatnonzero(np.abs(np.diff(x)) > 1e-9 * scale)
    if jumps.size == 0:
        # constant nonzero: a step applied at the first sample (the loop starts at rest)
        return SignalInfo('step', amplitude=float(x[0]), offset=0.0, start_time=float(t[0]))
    if jumps.size == 1:
        k = int(jumps[0]) + 1
        return SignalInfo('step', amplitude=float(x[k] - x[0]), offset=float(x[0]),
                          start_time=float(t[k]))
    lead = int(jumps[0])   # samples [0, lead] are equal: the sine starts at t[lead]
    tw, xw = t[lead:], x[lead:]
    if tw.size >= 16:
        f = estimate_frequency(tw, xw)
        offset, amplitudes, _, residual = fit_sines(tw, xw, [f])
        if math.sqrt(np.mean(residual ** 2)) <= 1e-3 * amplitudes[0]:
            return SignalInfo('sine', amplitude=float(amplitudes[0]), offset=offset,
                              start_time=float(t[lead]), frequency_hz=f)
    return SignalInfo('other', amplitude=scale)
