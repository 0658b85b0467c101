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
Continuous-time closed loops of the PID + DOB position servo, eqs. (1)-(3).

With P = Np/Dp (real plant), Pn = Nn/Dn (nominal model), Q = Nq/Dq and the
PID C = Nc/Dc, the DOB loop of eq. (1) has the common denominator::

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
"""

from dataclasses import dataclass
import math
from typing import Any, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError, ModelError
from .xferfcn import cancel_origin, degree, poly_add, poly_mul, poly_sub, TransferFunction

__all__ = ['closed_loop', 'ClosedLoop', 'dob_loop', 'DobLoop', 'pid_controller', 's_dob',
           't_dob']


def pid_controller(kp: float, ki: float, kd: float, tf: float = 0.0) -> TransferFunction:
    """
    Return the parallel PID C(s) = Kp + Ki/s + Kd s/(Tf s + 1).

    The result is a ``strict=False`` :class:`TransferFunction`: the ideal PID is improper.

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
    return TransferFunction(num, den, name='C', strict=False)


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
    characteristic: NDArray[np.float64]

    def poles(self) -> NDArray[Any]:
        """Roots of the inner-loop characteristic polynomial, shape (n,)."""
        return np.roots(self.characteristic)


def _dob_polynomials(plant: Any, nominal: Any, q: Any) -> Tuple[NDArray[np.float64], ...]:
    p = TransferFunction.of(plant)
    pn = TransferFunction.of(nominal)
    qf = TransferFunction.of(q)
    den = poly_add(poly_mul(pn.num, p.den, qf.den),
                   poly_mul(poly_sub(poly_mul(p.num, pn.den), poly_mul(pn.num, p.den)), qf.num))
    if not np.any(den):
        raise ModelError('DOB loop: Pn + (P - Pn) Q is identically zero')
    num_ur = poly_mul(p.num, pn.num, qf.den)
    num_yd = poly_mul(p.num, pn.num, poly_sub(qf.den, qf.num))
    num_yn = -poly_mul(p.num, qf.num, pn.den)
    return den, num_ur, num_yd, num_yn


def dob_loop(plant: TransferFunction, nominal: TransferFunction,
             q: TransferFunction) -> 'DobLoop':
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

    def make(num: NDArray[np.float64], name: str) -> TransferFunction:
        n, d = cancel_origin(num / lead, den / lead)
        return TransferFunction(n, d, name=name)

    return DobLoop(gur=make(num_ur, 'Gur'), gyd=make(num_yd, 'Gyd'), gyn=make(num_yn, 'Gyn'),
                   s_dob=make(num_yd, 'S_DOB'), t_dob=make(-num_yn, 'T_DOB'),
                   characteristic=den / lead)


def s_dob(plant: TransferFunction, nominal: TransferFunction,
          q: TransferFunction) -> TransferFunction:
    """Return S_DOB(s) = P Pn (1 - Q) / (Pn + (P - Pn) Q), eq. (2)."""
    return dob_loop(plant, nominal, q).s_dob


def t_dob(plant: TransferFunction, nominal: TransferFunction,
          q: TransferFunction) -> TransferFunction:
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
    characteristic: NDArray[np.float64]
    with_dob: bool

    def poles(self) -> NDArray[np.complex128]:
        """Return the closed-loop poles, shape (n,), in rad/s, sorted by real part."""
        roots: NDArray[Any] = np.roots(self.characteristic)
        return np.sort_complex(roots)

    def is_stable(self, margin: float = 0.0) -> bool:
        """Tell whether every pole has a real part below ``-margin`` (rad/s)."""
        return bool(np.all(self.poles().real < -margin))


def closed_loop(plant: TransferFunction, controller: Any,
                nominal: Optional[TransferFunction] = None,
                q: Optional[TransferFunction] = None) -> 'ClosedLoop':
    """
    Close the PID loop around the plant, with the DOB when `nominal` and `q` are given.

    Parameters
    ----------
    plant : TransferFunction
        Real plant P(s).
    controller : TransferFunction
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
    c = TransferFunction.of(controller)
    p = TransferFunction.of(plant)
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
        if degree(num) > degree(char):
            raise ModelError(f'closed loop {key} is improper; use a proper plant or controller')
        parts[key] = TransferFunction(num / lead, char / lead, name=key)
    return ClosedLoop(characteristic=char / lead, with_dob=nominal is not None, **parts)
