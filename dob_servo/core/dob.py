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
Disturbance observer (DOB): the inverse nominal model plus a low-pass Q filter.

Two structures, chosen by ``dob_input``.

``commanded`` (the paper's Fig. 2, the default). The estimate of the
input-equivalent disturbance is::

    delta = Q Pn^-1 y - Q u,        u = u_r - delta

from the controller's own command u. Both filters are discretised with the
same method (Tustin by default). Tustin gives the Q path a direct feed-through
D_u, so the implicit equation u = u_r - (dy - C_u x_u - D_u u) is solved in
closed form::

    u = (u_r - dy + C_u x_u) / (1 - D_u)

where dy is the output of Q Pn^-1 for the current y. ZOH of Q Pn^-1 is offered
but does not match the continuous design (a held y is a poor model of a
measured position). A command that reaches the plant late (or not at all) is
taken for part of the disturbance, and the inner loop closes through the
delay: with the paper's design it diverges from two samples of delay on.

``applied`` (delay-tolerant). The estimate uses the input the plant actually
received, w_k = u_applied over [t_k-1, t_k] (what a servo amplifier reports at
step k; held, late, lost or zeroed commands included)::

    delta_k = F y_k - H w_k,        F = [Q Pn^-1]_method,
    H(z) = z F(z) Pn_zoh(z)         (integrators of Pn cancelled exactly)

Pn_zoh is the nominal model discretised as the plant is (ZOH), so H w is F
applied to the nominal position the applied inputs produce, one step ahead
because w_k is the input of the step before y_k. The alignment is therefore
exact: for P = Pn, y - Pn_zoh u_applied = Pn_zoh d, and::

    delta = F Pn_zoh d              (independent of u and of any delay)

The inner loop is neutral for the nominal plant whatever the delay, so delay
only enters the PID loop; at zero delay the estimate equals the continuous
Q Pn^-1 y - Q u to within the difference between Tustin and ZOH (the commanded
structure treats u_k as acting at t_k, this one over [t_k, t_k+1]). H is
biproper and w_k is known before u_k, so there is no implicit equation:
u = u_r - delta. The integrator of Pn (pole z = 1 of Pn_zoh, zero z = 1 of
F) is cancelled in the coefficients, so H is stable and no open-loop model
state drifts.

Known delay (``prediction_steps`` = a, applied structure only). A command
computed at step k acts from k + D on, so the compensation should be the
disturbance D steps ahead. The estimate is extrapolated linearly (a ramp model
of the disturbance) over a steps::

    delta_k = e_k + a (e_k - e_k-1),      e_k = F y_k - H w_k

With a = D the first-order effect of the delay on the 1 Hz attenuation is
removed (paper design: 67x at every delay 0..10 instead of 48x at 1 step and
22x at 5). a = 0 is the plain applied structure.
"""
import collections
import math
from typing import Deque, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import finite_number
from .errors import ConfigError
from .lti import DiscreteStateSpace, StateSpaceFilter
from .qfilter import check_realizable
from .xferfcn import TransferFunction

__all__ = ['applied_input_model', 'DisturbanceObserver', 'DOB_INPUTS', 'MAX_HISTORY',
           'MIN_HISTORY']

#: Samples kept to warm-start new filters after a change of Q or Pn.
MIN_HISTORY = 200
MAX_HISTORY = 20000
#: The two DOB structures (see the module docstring).
DOB_INPUTS = ('commanded', 'applied')


def _discrete_tf(model: DiscreteStateSpace) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
    from scipy import signal  # where used: a --help starts without scipy
    num, den = signal.ss2tf(model.A, model.B, model.C, model.D)
    return np.atleast_1d(np.asarray(num, dtype=float).ravel()), np.asarray(den, dtype=float)


def _divide_by_z_minus_1(p: NDArray[np.float64]) -> Optional[NDArray[np.float64]]:
    quotient, remainder = np.polydiv(p, np.array([1.0, -1.0]))
    scale = float(np.max(np.abs(p))) or 1.0
    if np.all(np.abs(remainder) <= 1e-8 * scale):
        return np.asarray(quotient, dtype=float)
    return None


def applied_input_model(nominal: TransferFunction, q: TransferFunction, dt: float,
                        method: str = 'tustin') -> DiscreteStateSpace:
    """
    Return H(z) = z F(z) Pn_zoh(z), the applied-input path of the DOB.

    Parameters
    ----------
    nominal : TransferFunction
        Pn(s) (rad/V).
    q : TransferFunction
        Q(s).
    dt : float
        Step (s).
    method : str
        Discretisation of F = Q Pn^-1; Pn is discretised by ZOH, as the plant.

    Returns
    -------
    DiscreteStateSpace
        Biproper, input w_k = the input applied over [t_k-1, t_k] (V), output
        F applied to the nominal position (V). Each integrator of Pn (pole
        z = 1 of Pn_zoh against the zero z = 1 of F) is cancelled.

    """
    num_f, den_f = _discrete_tf(DiscreteStateSpace.from_tf(nominal.inverse_times(q), dt, method))
    num_p, den_p = _discrete_tf(DiscreteStateSpace.from_tf(nominal, dt, 'zoh'))
    num = np.asarray(np.polymul(np.polymul(num_f, num_p), [1.0, 0.0]), dtype=float)
    den = np.asarray(np.polymul(den_f, den_p), dtype=float)
    integrators = int(np.argmax(nominal.den[::-1] != 0.0))
    for _ in range(integrators):
        num_reduced, den_reduced = _divide_by_z_minus_1(num), _divide_by_z_minus_1(den)
        if num_reduced is None or den_reduced is None:
            break
        num, den = num_reduced, den_reduced
    num = num[-den.size:] if num.size > den.size else num
    from scipy import signal
    a, b, c, d = signal.tf2ss(num / den[0], den / den[0])
    return DiscreteStateSpace(np.atleast_2d(a), np.atleast_2d(b).reshape(-1, 1),
                              np.atleast_2d(c), np.atleast_2d(d), float(dt), method)


class DisturbanceObserver:
    """
    Discrete DOB for one axis.

    Parameters
    ----------
    nominal : TransferFunction
        Pn(s), the nominal plant (rad/V).
    q : TransferFunction
        Q(s), low-pass with unit DC gain and r(Q) >= r(Pn).
    dt : float
        Step (s).
    method : {'tustin', 'zoh', 'foh'}
        Discretisation of Q Pn^-1 and Q.
    dob_input : {'commanded', 'applied'}
        Estimate from the own command (the paper) or from the input applied
        over the last step (delay-tolerant); see the module docstring.
    prediction_steps : float
        Horizon a (steps, >= 0) of the linear prediction of the estimate
        (``applied`` only); the expected command delay.

    Attributes
    ----------
    estimate : float
        The last disturbance estimate delta (V), kept up to date whether the
        compensation is enabled or not.

    """

    def __init__(self, nominal: TransferFunction, q: TransferFunction, dt: float,
                 method: str = 'tustin', dob_input: str = 'commanded',
                 prediction_steps: float = 0.0) -> None:
        self.dt = float(dt)
        self.method = method
        self.estimate = 0.0
        self.last_command = 0.0
        self._last_raw = 0.0
        self.dob_input = dob_input
        self.prediction_steps = prediction_steps
        self._history: Deque[Tuple[float, float, float]] = collections.deque(maxlen=MIN_HISTORY)
        self._build(nominal, q)

    def _build(self, nominal: TransferFunction, q: TransferFunction) -> None:
        check_realizable(q, nominal)
        if self.dob_input not in DOB_INPUTS:
            raise ConfigError(f'dob.input must be one of {DOB_INPUTS}, got {self.dob_input!r}')
        self.prediction_steps = finite_number('prediction_steps', self.prediction_steps, 0.0)
        if self.prediction_steps and self.dob_input != 'applied':
            raise ConfigError(f"prediction_steps needs dob.input 'applied', got "
                              f'{self.prediction_steps} with {self.dob_input!r}')
        self.nominal = nominal
        self.q = q
        self._y_path = StateSpaceFilter(
            DiscreteStateSpace.from_tf(nominal.inverse_times(q), self.dt, self.method))
        model = self._y_path.model
        # The y-path state at rest per rad, (I - A)^-1 B: solved here, so that
        # settle_at in a realtime step is one product (no LAPACK call on that path).
        self._rest_state = np.linalg.solve(np.eye(model.A.shape[0]) - model.A, model.B.ravel())
        self._applied = self.dob_input == 'applied'
        self._u_path = StateSpaceFilter(
            applied_input_model(nominal, q, self.dt, self.method) if self._applied
            else DiscreteStateSpace.from_tf(q, self.dt, self.method))
        slowest = min(abs(np.real(self.q.poles())))
        wanted = int(math.ceil(20.0 / (slowest * self.dt))) if slowest > 0 else MAX_HISTORY
        length = min(max(MIN_HISTORY, wanted), MAX_HISTORY)
        self._history = collections.deque(self._history, maxlen=length)

    @property
    def measurement_path(self) -> DiscreteStateSpace:
        """Return F = [Q Pn^-1]_method, the filter of the measured position (V/rad)."""
        return self._y_path.model

    def set_filter(self, q: Optional[TransferFunction] = None,
                   nominal: Optional[TransferFunction] = None,
                   dob_input: Optional[str] = None,
                   prediction_steps: Optional[float] = None) -> float:
        """
        Replace Q, Pn and/or the structure mid-run.

        The new filters start from zero and are run over the last samples of y
        and u (at least 20 time constants of Q), so their states match the
        recent past.

        Returns
        -------
        float
            The new filters' estimate delta (V) for the last sample; it becomes
            :attr:`estimate`. ServoController moves the PID integral by the
            change of estimate, so the command does not jump.

        """
        if dob_input is not None:
            self.dob_input = dob_input
        if prediction_steps is not None:
            self.prediction_steps = prediction_steps
        self._build(nominal if nominal is not None else self.nominal,
                    q if q is not None else self.q)
        self._last_raw = delta = 0.0
        for y, u, w in self._history:
            path_input = w if self._applied else u
            delta = self._predicted(self._y_path.output(y) - self._u_path.output(path_input))
            self._y_path.advance(y)
            self._u_path.advance(path_input)
        self.estimate = delta
        return delta

    def _predicted(self, raw: float) -> float:
        """Return the estimate for the raw one `raw` (V) and remember `raw`."""
        delta = raw + self.prediction_steps * (raw - self._last_raw) if self._applied else raw
        self._last_raw = raw
        return delta

    def _applied_input(self, u_applied: Optional[float]) -> float:
        return self.last_command if u_applied is None else float(u_applied)

    def solve(self, u_r: float, y: float, enabled: bool = True,
              u_applied: Optional[float] = None) -> float:
        """
        Return the unsaturated command u (V) for PID output `u_r` and position `y`.

        With `enabled` false, u = u_r. The state is not changed. `u_applied`
        (V) is the input applied over the last step, used by the ``applied``
        structure only (None: the last command, i.e. no delay).
        """
        if not enabled:
            return u_r
        dy = self._y_path.output(y)
        if self._applied:
            raw = dy - self._u_path.output(self._applied_input(u_applied))
            return u_r - (raw + self.prediction_steps * (raw - self._last_raw))
        return (u_r - dy + self._u_path.free_output()) / (1.0 - self._u_path.feedthrough)

    def commit(self, y: float, u: float, u_applied: Optional[float] = None) -> float:
        """
        Advance the filters with the measured `y` and this step's command `u` (V).

        `u_applied` is as in :meth:`solve`; the ``commanded`` structure ignores it.

        Returns
        -------
        float
            delta (V), the disturbance estimate for this step.

        """
        w = self._applied_input(u_applied)
        path_input = w if self._applied else u
        delta = self._predicted(self._y_path.output(y) - self._u_path.output(path_input))
        self._y_path.advance(y)
        self._u_path.advance(path_input)
        self._history.append((y, u, w))
        self.last_command = u
        self.estimate = delta
        return delta

    def state(self) -> NDArray[np.float64]:
        """Return the filter states, the last command and the last raw estimate (V)."""
        return np.concatenate((self._y_path.state, self._u_path.state,
                               [self.last_command, self._last_raw]))

    def set_state(self, values: ArrayLike) -> None:
        """Set the vector of :meth:`state` (the history is left alone)."""
        values = np.asarray(values, dtype=float).ravel()
        n_y, n_u = self._y_path.model.order, self._u_path.model.order
        self._y_path.reset(values[:n_y])
        self._u_path.reset(values[n_y:n_y + n_u])
        self.last_command = float(values[n_y + n_u])
        self._last_raw = float(values[n_y + n_u + 1])

    def settle_at(self, y: float) -> None:
        """
        Start the filters as if the position had rested at `y` (rad), with no input.

        A controller that starts (or restarts) with the servo away from 0 would
        otherwise see a step from 0 to `y` in its first sample, and Q Pn^-1
        (a second derivative, band-limited) answers a step with a spike of
        thousands of volts. At rest at `y` the y-path state is the steady
        state (I - A)^-1 B y, whose output is Q Pn^-1 at DC times y: 0, as Pn
        integrates. y = 0 leaves the state at zero.
        """
        self._y_path.reset(self._rest_state * float(y))

    def reset(self) -> None:
        """Zero the filter states and the history."""
        self._y_path.reset()
        self._u_path.reset()
        self._history.clear()
        self.last_command = 0.0
        self._last_raw = 0.0
        self.estimate = 0.0
