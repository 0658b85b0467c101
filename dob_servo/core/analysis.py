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
Continuous-time reference analysis of the PID + DOB position servo.

Everything here is polynomial arithmetic in s (numpy/scipy only) over
:class:`dob_servo.core.lti.TransferFunction`. With P = Np/Dp (real plant),
Pn = Nn/Dn (nominal model), Q = Nq/Dq and the PID C = Nc/Dc, the DOB loop of
eq. (1) has the common denominator::

    E = Pn + (P - Pn) Q  ->  Den = Nn Dp Dq + (Np Dn - Nn Dp) Nq

so that, written without any cancellation,

* u_r -> y:   Gur = P Pn / E            = Np Nn Dq / Den
* d -> y:     Gyd = P Pn (1 - Q) / E    = Np Nn (Dq - Nq) / Den  (= S_DOB, eq. 2)
* zeta -> y:  Gyn = -P Q / E            = -Np Nq Dn / Den        (= -T_DOB, eq. 3)

The paper's S_DOB carries the factor P, so the identity is
``S_DOB / P + T_DOB = 1``. The PID outer loop (u_r = C (r - y_measured))
gives the characteristic polynomial ``Dc Den + Nc Nur`` and

* T_ry = C Gur / (1 + C Gur),  T_yd = Gyd / (1 + C Gur),
* T_yn = (Gyn - C Gur) / (1 + C Gur)  (noise enters the DOB and the PID),

and without the DOB T_ry = CP/(1+CP), T_yd = P/(1+CP), T_yn = -CP/(1+CP).

The small-gain test of eq. (12) uses Delta = P/Pn - 1. For the paper's models
P has no integrator while Pn has one, so |Delta(0)| = 1 and |Delta| peaks at
about 18.3 near 0.026 rad/s: ||Delta Q||_inf <= 1 fails for every practical
tau although the closed loop is stable (the test is only sufficient).
:func:`smallest_tau` reports that instead of inventing a tau.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional

import numpy as np
from scipy import linalg, optimize, signal

from .errors import ConfigError, ModelError
from .lti import coefficients_array, TransferFunction
from .qfilter import PAPER_ORDER, paper_q, PAPER_RELATIVE_DEGREE, PAPER_TAU, umeno_hori

# -- The paper's models, section 3 (single source of truth of this module) --------------------
#: Real plant P(s) = (15.985 s + 18.75) / (0.239 s^3 + 10.107 s^2 + 0.634 s + 0.00677), rad/V.
PAPER_PLANT_NUM = (15.985, 18.75)
PAPER_PLANT_DEN = (0.239, 10.107, 0.634, 0.00677)
#: Nominal model Pn(s) = 1.53 / (0.0254 s^2 + s), rad/V.
PAPER_NOMINAL_NUM = (1.53,)
PAPER_NOMINAL_DEN = (0.0254, 1.0, 0.0)
#: PID C(s) = 10 + 40/s + 0.2 s (V/rad, V/(rad s), V s/rad).
PAPER_KP = 10.0
PAPER_KI = 40.0
PAPER_KD = 0.2
#: Derivative filter time constant (s); 0 is the paper's ideal derivative.
PAPER_DERIVATIVE_TF = 0.0

_EPS = np.finfo(float).eps


# -- polynomial helpers -----------------------------------------------------------------------

def _poly(values, what='polynomial'):
    return _trim(coefficients_array(values, what))


def _trim(p):
    nonzero = np.flatnonzero(p)
    if nonzero.size == 0:
        return np.zeros(1)
    return p[nonzero[0]:]


def poly_add(a, b):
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


def poly_sub(a, b):
    """Return a - b (see :func:`poly_add` for the cancellation rule)."""
    return poly_add(a, -np.asarray(b, dtype=float))


def poly_mul(*factors):
    """Return the product of polynomials (descending powers of s)."""
    result = np.ones(1)
    for factor in factors:
        result = np.polymul(result, np.asarray(factor, dtype=float))
    return _trim(np.atleast_1d(result))


def _degree(p):
    return np.asarray(p).size - 1


def cancel_origin(num, den):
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


class Rational:
    """
    Rational function num(s)/den(s) that may be improper (an ideal PID, for example).

    Parameters
    ----------
    num, den : array_like, shape (m+1,), (n+1,)
        Coefficients in descending powers of s; `den` must not be zero.

    Notes
    -----
    Operations never cancel common factors; the closed loops below are formed
    from the polynomial formulas of the module docstring instead.

    """

    def __init__(self, num, den, name='rational'):
        self.name = name
        self.num = _poly(num, f'{name} numerator')
        self.den = _poly(den, f'{name} denominator')
        if not np.any(self.den):
            raise ModelError(f'{name}: denominator is identically zero')

    @classmethod
    def of(cls, model, name=None):
        """
        Convert a model to :class:`Rational`.

        Parameters
        ----------
        model : Rational, TransferFunction, tuple (num, den) or float
            Anything with ``.num``/``.den``, a pair of coefficient sequences,
            or a constant gain.
        name : str, optional
            Name used in error messages.

        """
        if isinstance(model, Rational):
            return model
        if hasattr(model, 'num') and hasattr(model, 'den'):
            return cls(model.num, model.den, name or getattr(model, 'name', 'model'))
        if isinstance(model, tuple) and len(model) == 2:
            return cls(model[0], model[1], name or 'model')
        try:
            gain = float(model)
        except (TypeError, ValueError):
            raise ModelError(f'cannot use {model!r} as a transfer function') from None
        return cls([gain], [1.0], name or 'gain')

    @property
    def relative_degree(self):
        """Denominator degree minus numerator degree (negative if improper)."""
        return _degree(self.den) - _degree(self.num)

    @property
    def is_proper(self):
        """Tell whether deg num <= deg den."""
        return self.relative_degree >= 0

    def evaluate(self, s):
        """Evaluate at complex frequencies `s` (scalar or shape (k,))."""
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def frequency_response(self, omega):
        """Return G(j omega) for `omega` in rad/s, shape (k,)."""
        return self.evaluate(1j * np.asarray(omega, dtype=float))

    def poles(self):
        """Roots of the denominator, shape (n,)."""
        return np.roots(self.den)

    def zeros(self):
        """Roots of the numerator, shape (m,)."""
        return np.roots(self.num)

    def __add__(self, other):
        """Parallel connection."""
        other = Rational.of(other)
        if np.array_equal(self.den, other.den):
            return Rational(poly_add(self.num, other.num), self.den)
        return Rational(poly_add(poly_mul(self.num, other.den), poly_mul(other.num, self.den)),
                        poly_mul(self.den, other.den))

    __radd__ = __add__

    def __neg__(self):
        """Sign change."""
        return Rational(-self.num, self.den)

    def __sub__(self, other):
        """Difference."""
        return self + (-Rational.of(other))

    def __rsub__(self, other):
        """Difference with the operands swapped."""
        return Rational.of(other) - self

    def __mul__(self, other):
        """Series connection."""
        other = Rational.of(other)
        return Rational(poly_mul(self.num, other.num), poly_mul(self.den, other.den))

    __rmul__ = __mul__

    def __truediv__(self, other):
        """Division; the divisor must not be identically zero."""
        other = Rational.of(other)
        if not np.any(other.num):
            raise ModelError('division by an identically zero transfer function')
        return Rational(poly_mul(self.num, other.den), poly_mul(self.den, other.num))

    def feedback(self, other=1.0, sign=-1):
        """
        Close a loop around `self` with `other` in the feedback path.

        Returns ``G / (1 - sign G H)`` as ``Ng Dh / (Dg Dh - sign Ng Nh)``.
        """
        h = Rational.of(other)
        den = poly_sub(poly_mul(self.den, h.den), sign * poly_mul(self.num, h.num))
        return Rational(poly_mul(self.num, h.den), den)

    def to_transfer_function(self, name=None):
        """
        Return the validated :class:`TransferFunction` (raises ModelError if improper).

        The denominator is scaled to a monic polynomial.
        """
        lead = self.den[0]
        return TransferFunction(self.num / lead, self.den / lead, name=name or self.name)

    def __repr__(self):
        """Short text form."""
        return f'Rational(num={self.num.tolist()}, den={self.den.tolist()})'


# -- models -----------------------------------------------------------------------------------

def pid_controller(kp, ki, kd, tf=0.0):
    """
    Return the parallel PID C(s) = Kp + Ki/s + Kd s/(Tf s + 1) as a :class:`Rational`.

    Parameters
    ----------
    kp : float
        Proportional gain (V/rad).
    ki : float
        Integral gain (V/(rad s)).
    kd : float
        Derivative gain (V s/rad).
    tf : float, optional
        Derivative filter time constant (s); 0 gives the ideal (improper)
        derivative (Kd s^2 + Kp s + Ki)/s.

    Raises
    ------
    ConfigError
        Non-finite gains or a negative `tf`.

    """
    values = {'kp': kp, 'ki': ki, 'kd': kd, 'tf': tf}
    for key, value in values.items():
        try:
            values[key] = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f'PID {key} must be a number, got {value!r}') from None
        if not math.isfinite(values[key]):
            raise ConfigError(f'PID {key} must be finite, got {value!r}')
    kp, ki, kd, tf = values['kp'], values['ki'], values['kd'], values['tf']
    if tf < 0.0:
        raise ConfigError(f'PID derivative filter time constant tf must be >= 0, got {tf!r} s')
    if tf == 0.0:
        num, den = [kd, kp, ki], [1.0, 0.0]
    else:
        # Kp s (Tf s + 1) + Ki (Tf s + 1) + Kd s^2 over s (Tf s + 1).
        num = [kp * tf + kd, kp + ki * tf, ki]
        den = [tf, 1.0, 0.0]
    if not any(num):
        raise ConfigError('PID has all gains zero')
    return Rational(num, den, name='C')


@dataclass(frozen=True)
class PaperModels:
    """
    The models of the paper's section 3.

    Attributes
    ----------
    plant : TransferFunction
        Real plant P(s) (rad/V).
    nominal : TransferFunction
        Nominal model Pn(s) (rad/V).
    q : TransferFunction
        Q filter, eq. (13).
    kp, ki, kd : float
        PID gains (V/rad, V/(rad s), V s/rad).
    derivative_tf : float
        Derivative filter time constant (s), 0 = ideal.
    tau : float
        Q filter time constant (s).

    """

    plant: TransferFunction
    nominal: TransferFunction
    q: TransferFunction
    kp: float
    ki: float
    kd: float
    derivative_tf: float
    tau: float

    @property
    def controller(self):
        """Return the PID C(s) as a :class:`Rational`."""
        return pid_controller(self.kp, self.ki, self.kd, self.derivative_tf)


def paper_models(tau=PAPER_TAU, derivative_tf=PAPER_DERIVATIVE_TF):
    """
    Return P, Pn, Q (eq. 13) and the PID gains of the paper.

    Parameters
    ----------
    tau : float, optional
        Q filter time constant (s), 1 ms in the paper.
    derivative_tf : float, optional
        Derivative filter time constant (s); 0 (ideal) in the paper.

    """
    return PaperModels(
        plant=TransferFunction(PAPER_PLANT_NUM, PAPER_PLANT_DEN, name='P'),
        nominal=TransferFunction(PAPER_NOMINAL_NUM, PAPER_NOMINAL_DEN, name='Pn'),
        q=paper_q(tau), kp=PAPER_KP, ki=PAPER_KI, kd=PAPER_KD,
        derivative_tf=float(derivative_tf), tau=float(tau))


# -- the DOB loop, eqs. (1)-(3) ---------------------------------------------------------------

@dataclass(frozen=True)
class DobLoop:
    """
    Transfer functions of the DOB inner loop, eq. (1).

    Attributes
    ----------
    gur : TransferFunction
        u_r -> y, P Pn / (Pn + (P - Pn) Q).
    gyd : TransferFunction
        d -> y, P Pn (1 - Q) / (Pn + (P - Pn) Q); equals S_DOB of eq. (2).
    gyn : TransferFunction
        zeta -> y, -P Q / (Pn + (P - Pn) Q); equals -T_DOB of eq. (3).
    s_dob, t_dob : TransferFunction
        Eqs. (2) and (3).
    characteristic : ndarray, shape (n+1,)
        Den = Nn Dp Dq + (Np Dn - Nn Dp) Nq, descending powers of s (monic).

    Notes
    -----
    Common factors s^k of a numerator and Den are cancelled in the transfer
    functions (Gyd(0) is then finite), never in `characteristic`: with an
    integrating Pn and Q(0) = 1, Den(0) = 0 and Gur keeps that integrator.

    """

    gur: TransferFunction
    gyd: TransferFunction
    gyn: TransferFunction
    s_dob: TransferFunction
    t_dob: TransferFunction
    characteristic: np.ndarray

    def poles(self):
        """Roots of the inner-loop characteristic polynomial, shape (n,)."""
        return np.roots(self.characteristic)


def _dob_polynomials(plant, nominal, q):
    p, pn, qf = Rational.of(plant), Rational.of(nominal), Rational.of(q)
    den = poly_add(poly_mul(pn.num, p.den, qf.den),
                   poly_mul(poly_sub(poly_mul(p.num, pn.den), poly_mul(pn.num, p.den)), qf.num))
    if not np.any(den):
        raise ModelError('DOB loop: Pn + (P - Pn) Q is identically zero')
    num_ur = poly_mul(p.num, pn.num, qf.den)
    num_yd = poly_mul(p.num, pn.num, poly_sub(qf.den, qf.num))
    num_yn = -poly_mul(p.num, qf.num, pn.den)
    return den, num_ur, num_yd, num_yn


def dob_loop(plant, nominal, q):
    """
    Return the DOB inner-loop transfer functions of eqs. (1)-(3).

    Parameters
    ----------
    plant : TransferFunction
        Real plant P(s).
    nominal : TransferFunction
        Nominal model Pn(s).
    q : TransferFunction
        Q filter.

    Returns
    -------
    DobLoop

    """
    den, num_ur, num_yd, num_yn = _dob_polynomials(plant, nominal, q)
    lead = den[0]

    def make(num, name):
        n, d = cancel_origin(num / lead, den / lead)
        return TransferFunction(n, d, name=name)

    return DobLoop(gur=make(num_ur, 'Gur'), gyd=make(num_yd, 'Gyd'), gyn=make(num_yn, 'Gyn'),
                   s_dob=make(num_yd, 'S_DOB'), t_dob=make(-num_yn, 'T_DOB'),
                   characteristic=den / lead)


def s_dob(plant, nominal, q):
    """Return S_DOB(s) = P Pn (1 - Q) / (Pn + (P - Pn) Q), eq. (2)."""
    return dob_loop(plant, nominal, q).s_dob


def t_dob(plant, nominal, q):
    """Return T_DOB(s) = P Q / (Pn + (P - Pn) Q), eq. (3)."""
    return dob_loop(plant, nominal, q).t_dob


# -- the PID outer loop -----------------------------------------------------------------------

@dataclass(frozen=True)
class ClosedLoop:
    """
    The continuous PID (+ DOB) closed loop.

    Attributes
    ----------
    t_ry : TransferFunction
        Reference r -> output y.
    t_yd : TransferFunction
        Input disturbance d -> y.
    t_yn : TransferFunction
        Measurement noise zeta -> true output y (the PID and the DOB both see y + zeta).
    characteristic : ndarray, shape (n+1,)
        Monic closed-loop characteristic polynomial (no cancellation made).
    with_dob : bool

    """

    t_ry: TransferFunction
    t_yd: TransferFunction
    t_yn: TransferFunction
    characteristic: np.ndarray
    with_dob: bool

    def poles(self):
        """Return the closed-loop poles, shape (n,), in rad/s, sorted by real part."""
        return np.sort_complex(np.roots(self.characteristic))

    def is_stable(self, margin=0.0):
        """Tell whether every pole has a real part below ``-margin`` (rad/s)."""
        return bool(np.all(self.poles().real < -margin))


def closed_loop(plant, controller, nominal=None, q=None):
    """
    Close the PID loop around the plant, with the DOB when `nominal` and `q` are given.

    Parameters
    ----------
    plant : TransferFunction
        Real plant P(s).
    controller : Rational or TransferFunction
        C(s), for example :func:`pid_controller` (may be improper).
    nominal, q : TransferFunction, optional
        Pn(s) and Q(s); both or neither.

    Returns
    -------
    ClosedLoop

    Raises
    ------
    ModelError
        If only one of `nominal`, `q` is given or a loop is improper.

    """
    c = Rational.of(controller)
    p = Rational.of(plant)
    if (nominal is None) != (q is None):
        raise ModelError('closed_loop needs both nominal and q for the DOB, or neither')
    if nominal is None:
        num_y, den_inner, num_d, num_n = p.num, p.den, p.num, None
    else:
        den_inner, num_y, num_d, num_n = _dob_polynomials(plant, nominal, q)
    # 1 + C G = (Dc Den + Nc Nur) / (Dc Den).
    loop_num = poly_mul(c.num, num_y)
    char = poly_add(poly_mul(c.den, den_inner), loop_num)
    noise = -loop_num if num_n is None else poly_sub(poly_mul(c.den, num_n), loop_num)
    lead = char[0]
    parts = {}
    for key, num in (('t_ry', loop_num), ('t_yd', poly_mul(c.den, num_d)), ('t_yn', noise)):
        if _degree(num) > _degree(char):
            raise ModelError(f'closed loop {key} is improper; use a proper plant or controller')
        parts[key] = TransferFunction(num / lead, char / lead, name=key)
    return ClosedLoop(characteristic=char / lead, with_dob=nominal is not None, **parts)


def paper_closed_loops(tau=PAPER_TAU, derivative_tf=PAPER_DERIVATIVE_TF):
    """
    Return the paper's closed loops ``(without_dob, with_dob)``.

    Parameters
    ----------
    tau : float, optional
        Q filter time constant (s).
    derivative_tf : float, optional
        PID derivative filter time constant (s), 0 = ideal.

    """
    m = paper_models(tau, derivative_tf)
    return (closed_loop(m.plant, m.controller),
            closed_loop(m.plant, m.controller, m.nominal, m.q))


# -- frequency responses ----------------------------------------------------------------------

def hz_to_rad_s(frequency_hz):
    """Convert Hz to rad/s (2 pi f)."""
    return 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)


def rad_s_to_hz(omega):
    """Convert rad/s to Hz (omega / 2 pi)."""
    return np.asarray(omega, dtype=float) / (2.0 * np.pi)


def log_frequency_grid(f_min_hz, f_max_hz, points_per_decade=100):
    """
    Return a logarithmic grid of angular frequencies between two frequencies in Hz.

    Returns
    -------
    ndarray, shape (k,)
        Angular frequencies (rad/s), endpoints included.

    """
    if not (0.0 < f_min_hz < f_max_hz and math.isfinite(f_max_hz)):
        raise ConfigError(
            f'frequency grid needs 0 < f_min < f_max < inf, got {f_min_hz!r}, {f_max_hz!r} Hz')
    decades = math.log10(f_max_hz / f_min_hz)
    n = max(2, int(math.ceil(decades * points_per_decade)) + 1)
    return hz_to_rad_s(np.logspace(math.log10(f_min_hz), math.log10(f_max_hz), n))


@dataclass(frozen=True)
class FrequencyResponse:
    """
    Frequency response on a grid.

    Attributes
    ----------
    omega : ndarray, shape (k,)
        Angular frequency (rad/s).
    response : ndarray of complex, shape (k,)
        G(j omega).

    """

    omega: np.ndarray
    response: np.ndarray

    @property
    def frequency_hz(self):
        """Frequency (Hz), shape (k,)."""
        return rad_s_to_hz(self.omega)

    @property
    def magnitude(self):
        """|G(j omega)| (absolute), shape (k,)."""
        return np.abs(self.response)

    @property
    def magnitude_db(self):
        """20 log10 |G(j omega)| (dB), shape (k,)."""
        return 20.0 * np.log10(self.magnitude)

    @property
    def phase(self):
        """Return the unwrapped phase in rad, shape (k,)."""
        return np.unwrap(np.angle(self.response))

    @property
    def phase_deg(self):
        """Unwrapped phase (degrees), shape (k,)."""
        return np.degrees(self.phase)


def frequency_response(model, omega):
    """
    Evaluate a model on angular frequencies.

    Parameters
    ----------
    model : TransferFunction or Rational
        The model.
    omega : array_like, shape (k,)
        Angular frequencies (rad/s), finite and >= 0.

    Returns
    -------
    FrequencyResponse

    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    if omega.size == 0 or not np.all(np.isfinite(omega)) or np.any(omega < 0.0):
        raise ConfigError('frequency grid must be a non-empty array of finite values >= 0 rad/s')
    return FrequencyResponse(omega, Rational.of(model).frequency_response(omega))


def frequency_response_hz(model, frequency_hz):
    """Evaluate a model at frequencies given in Hz (see :func:`frequency_response`)."""
    return frequency_response(model, hz_to_rad_s(frequency_hz))


# -- time responses ---------------------------------------------------------------------------

def _realisation(model):
    """Controllable-canonical realisation, balanced by a diagonal similarity (scipy)."""
    tf = Rational.of(model)
    if not tf.is_proper:
        raise ModelError(f'{tf.name}: cannot simulate an improper transfer function')
    a, b, c, d = signal.tf2ss(tf.num, tf.den)
    if a.size:
        _, (scale, perm) = linalg.matrix_balance(a, permute=False, separate=True)
        a = (a / scale[:, None]) * scale[None, :]
        b = b / scale[:, None]
        c = c * scale[None, :]
    return a, b, c, d


def _check_time(t):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ConfigError('time vector must be a finite 1-D array of at least 2 samples (s)')
    if np.any(np.diff(t) <= 0.0):
        raise ConfigError('time vector must be strictly increasing')
    return t


def _signal(values, t, what):
    if values is None:
        return None
    if callable(values):
        values = np.array([values(tk) for tk in t], dtype=float)
    values = np.broadcast_to(np.asarray(values, dtype=float), t.shape).copy()
    if not np.all(np.isfinite(values)):
        raise ConfigError(f'{what} signal has non-finite samples')
    return values


def lsim(model, t, u):
    """
    Simulate a continuous SISO model with :func:`scipy.signal.lsim` (zero initial state).

    Parameters
    ----------
    model : TransferFunction or Rational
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


def simulate_closed_loop(loop, t, r=None, d=None, noise=None):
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


def _step_augmented(a, b):
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n:] = b
    return m


def step_value(model, t):
    """
    Return the exact unit-step response at times `t` (matrix exponential, no time grid).

    Parameters
    ----------
    model : TransferFunction or Rational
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


def _impulse_value(a, b, c, t):
    return float((c @ linalg.expm(a * t) @ b)[0, 0])


def _default_horizon(model):
    poles = Rational.of(model).poles()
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


def step_peak(model, t_final=None, samples=20001):
    """
    Predict the step peak: dense grid, then the zero of the impulse response (brentq).

    Parameters
    ----------
    model : TransferFunction or Rational
        Strictly proper model (a feed-through only shifts the response by D).
    t_final : float, optional
        Search horizon (s); by default 10 times the slowest time constant.
    samples : int, optional
        Grid points used to bracket the peak.

    Returns
    -------
    StepPrediction

    """
    tf = Rational.of(model)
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
    peak = step_value(tf, peak_time)
    final = float(np.polyval(tf.num, 0.0) / np.polyval(tf.den, 0.0)) if tf.den[-1] else math.inf
    if math.isfinite(final) and final != 0.0:
        overshoot = max(0.0, 100.0 * (peak - final) / abs(final))
    else:
        overshoot = math.nan
    return StepPrediction(float(peak), float(peak_time), final, overshoot)


def sine_amplitude(model, amplitude, frequency_hz):
    """
    Steady-state output amplitude for a sine input ``amplitude sin(2 pi f t)``.

    Returns
    -------
    float
        ``amplitude |G(j 2 pi f)|`` (output units).

    """
    return float(abs(amplitude) * abs(Rational.of(model).evaluate(1j * hz_to_rad_s(frequency_hz))))


def attenuation_ratio(without, with_, frequency_hz):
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


# -- small-gain test, eq. (12) ----------------------------------------------------------------

def multiplicative_uncertainty(plant, nominal):
    """
    Return Delta = P/Pn - 1 = (Np Dn - Nn Dp) / (Nn Dp), eq. (11), as a :class:`Rational`.

    Only a common factor s^k is cancelled (exactly, see :func:`cancel_origin`),
    so that integrators shared by P and Pn do not show up as poles of Delta on
    the imaginary axis; any other common factor stays.
    """
    p, pn = Rational.of(plant), Rational.of(nominal)
    num, den = cancel_origin(poly_sub(poly_mul(p.num, pn.den), poly_mul(pn.num, p.den)),
                             poly_mul(pn.num, p.den))
    return Rational(num, den, name='Delta')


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


def _corner_frequencies(rational):
    roots = np.concatenate((rational.poles(), rational.zeros()))
    mags = np.abs(roots)
    return mags[mags > 0.0]


def hinf_norm(model, omega=None, points_per_decade=200):
    """
    Return the peak of |G(j omega)| with its frequency (dense log grid + bounded refinement).

    Parameters
    ----------
    model : TransferFunction or Rational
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
    g = Rational.of(model)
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


def hinf_norm_delta_q(plant, nominal, q, omega=None):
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
    return hinf_norm(multiplicative_uncertainty(plant, nominal) * Rational.of(q), omega)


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


def smallest_tau(plant, nominal, order=PAPER_ORDER, relative_degree=PAPER_RELATIVE_DEGREE,
                 tau_min=1e-6, tau_max=10.0, coefficients=None, points_per_decade=10,
                 tolerance=1e-9, rtol=1e-6):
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

    def norm_at(tau):
        q = umeno_hori(order, relative_degree, tau, coefficients)
        return hinf_norm(delta * Rational.of(q))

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
