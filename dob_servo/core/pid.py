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
Discrete PID in parallel form with a filtered derivative, limits and anti-windup.

Continuous law::

    u_r(s) = Kp e(s) + Ki / s e(s) + Kd s / (Tf s + 1) e(s)

Discretisation at step dt: the integral by forward Euler, the filtered
derivative by Tustin (backward difference when Tf = 0). The integral is stored
as a voltage (the I term itself), so a change of Ki does not move the output.
The algorithm lives here; the ROS wrapper is ``dob_servo.nodes.controller``
(the split of control_toolbox's ``pid.cpp`` / ``pid_ros.cpp``).
"""

from dataclasses import dataclass
import enum
import math
from typing import Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import finite_number
from .errors import ConfigError

__all__ = ['AntiWindup', 'Pid', 'PidGains', 'PidTerms']


class AntiWindup(enum.Enum):
    """
    Anti-windup strategy of the integral term I (V), e the error, dt the step.

    NONE
        ``I[k+1] = I[k] + Ki e[k] dt``.
    BACK_CALCULATION
        ``I[k+1] = I[k] + Ki e[k] dt + (u_sat[k] - u_unsat[k]) dt / Tt``
        (Astrom and Hagglund; Tt the tracking time constant, default
        ``sqrt(Kd / Ki)``, i.e. sqrt(Ti Td), or Ti = Kp / Ki when Kd = 0).
    CONDITIONAL_INTEGRATION
        ``I[k+1] = I[k]`` while the output is saturated and ``e[k]`` drives it
        further into the limit, else as NONE (clamping).
    """

    NONE = 'none'
    BACK_CALCULATION = 'back_calculation'
    CONDITIONAL_INTEGRATION = 'conditional_integration'

    @classmethod
    def parse(cls, value: Union['AntiWindup', str]) -> 'AntiWindup':
        """Return the strategy named `value` (a member or its string value)."""
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value))
        except ValueError:
            names = ', '.join(member.value for member in cls)
            raise ConfigError(f'unknown anti-windup strategy {value!r}; use one of {names}') \
                from None


@dataclass(frozen=True)
class PidGains:
    """
    Gains of the parallel PID.

    Attributes
    ----------
    kp : float
        Proportional gain (V/rad), >= 0.
    ki : float
        Integral gain (V/(rad s)), >= 0.
    kd : float
        Derivative gain (V s/rad), >= 0.
    derivative_filter_time : float
        Tf (s) of the derivative low-pass, >= 0 (0: unfiltered backward difference).

    """

    kp: float
    ki: float
    kd: float
    derivative_filter_time: float = 1e-4

    def __post_init__(self) -> None:
        """Validate: finite and non-negative."""
        for name in ('kp', 'ki', 'kd', 'derivative_filter_time'):
            object.__setattr__(self, name, finite_number(name, getattr(self, name), 0.0))


@dataclass(frozen=True)
class PidTerms:
    """
    One evaluation of the PID.

    Error e (rad), the P, I, D terms and their sum u_r (V), the signal the
    derivative acts on (e or -y, rad) and its filtered rate (rad/s). `rates`
    and `signals` hold both candidates, (of e, of -y), so that a switch of
    ``derivative_on`` finds its filter already up to date.
    """

    error: float
    p: float
    i: float
    d: float
    u_r: float
    derivative_input: float
    derivative_rate: float
    rates: tuple = (0.0, 0.0)
    signals: tuple = (0.0, 0.0)


class Pid:
    """
    Discrete parallel PID.

    Parameters
    ----------
    gains : PidGains
    dt : float
        Step (s).
    u_min, u_max : float, optional
        Output limits (V); the integral's anti-windup uses them. -inf/inf: none.
    anti_windup : AntiWindup or str, optional
    tracking_time : float, optional
        Tt (s) of back-calculation; 0 picks the default described in AntiWindup.
    derivative_on : {'error', 'measurement'}
        Differentiate e (as C(s) of the paper) or -y (no kick on set-point steps).

    """

    def __init__(self, gains: 'PidGains', dt: float, u_min: float = -math.inf,
                 u_max: float = math.inf, anti_windup: Union[AntiWindup, str] = AntiWindup.NONE,
                 tracking_time: float = 0.0, derivative_on: str = 'error') -> None:
        self.dt = finite_number('sample time', dt, 0.0)
        if self.dt <= 0.0:
            raise ConfigError(f'sample time must be positive, got {dt!r}')
        self.integral = 0.0
        self._d_states = (0.0, 0.0)
        self._last_signals = (0.0, 0.0)
        self.set_gains(gains)
        self.set_limits(u_min, u_max)
        self.anti_windup = AntiWindup.parse(anti_windup)
        self.tracking_time = finite_number('tracking_time', tracking_time, 0.0)
        if derivative_on not in ('error', 'measurement'):
            raise ConfigError(
                f"derivative_on must be 'error' or 'measurement', got {derivative_on!r}")
        self.derivative_on = derivative_on

    def set_gains(self, gains: 'PidGains') -> None:
        """Replace the gains (the caller keeps the output continuous, see ServoController)."""
        self.gains = gains
        tf, dt = gains.derivative_filter_time, self.dt
        if tf > 0.0:
            self._d_pole = (2.0 * tf - dt) / (2.0 * tf + dt)
            self._d_gain = 2.0 / (2.0 * tf + dt)
        else:
            self._d_pole = 0.0
            self._d_gain = 1.0 / dt

    def set_limits(self, u_min: float, u_max: float) -> None:
        """Set the output limits (V); u_min < u_max, either may be infinite."""
        u_min, u_max = float(u_min), float(u_max)
        if math.isnan(u_min) or math.isnan(u_max) or not u_min < u_max:
            raise ConfigError(f'u_min must be < u_max, got u_min={u_min}, u_max={u_max}')
        self.u_min, self.u_max = u_min, u_max

    def effective_tracking_time(self) -> float:
        """Return Tt (s) of back-calculation."""
        if self.tracking_time > 0.0:
            return self.tracking_time
        g = self.gains
        if g.ki > 0.0 and g.kd > 0.0:
            return math.sqrt(g.kd / g.ki)
        if g.ki > 0.0 and g.kp > 0.0:
            return g.kp / g.ki
        return self.dt

    def compute(self, r: float, y: float) -> 'PidTerms':
        """
        Evaluate the PID for set-point `r` and measurement `y` (rad), state unchanged.

        Returns
        -------
        PidTerms

        """
        error = r - y
        signals = (error, -y)
        pole, gain = self._d_pole, self._d_gain
        rates = (pole * self._d_states[0] + gain * (error - self._last_signals[0]),
                 pole * self._d_states[1] + gain * (-y - self._last_signals[1]))
        active = 0 if self.derivative_on == 'error' else 1
        p = self.gains.kp * error
        d = self.gains.kd * rates[active]
        return PidTerms(error, p, self.integral, d, p + self.integral + d, signals[active],
                        rates[active], rates, signals)

    def saturate(self, u: float) -> float:
        """Clip `u` to [u_min, u_max]."""
        return min(max(u, self.u_min), self.u_max)

    def advance(self, terms: 'PidTerms', u_unsat: float, u_sat: float) -> float:
        """
        Move to the next step after `terms` were applied.

        Parameters
        ----------
        terms : PidTerms
            The result of :meth:`compute` for this step.
        u_unsat, u_sat : float
            The total command before and after the limits (V); they may include
            other additive terms (the DOB compensation), which anti-windup sees.

        """
        error = terms.error
        increment = self.gains.ki * error * self.dt
        if self.anti_windup is AntiWindup.BACK_CALCULATION:
            increment += (u_sat - u_unsat) * self.dt / self.effective_tracking_time()
        elif self.anti_windup is AntiWindup.CONDITIONAL_INTEGRATION:
            if (u_unsat > self.u_max and error > 0.0) or (u_unsat < self.u_min and error < 0.0):
                increment = 0.0
        self.integral += increment
        self._d_states = terms.rates
        self._last_signals = terms.signals
        return self.integral

    def last_rate(self) -> float:
        """Return the filtered rate (rad/s) of the last step in the active derivative mode."""
        return self._d_states[0 if self.derivative_on == 'error' else 1]

    def state(self) -> NDArray[np.float64]:
        """Return (integral (V), the two filtered rates (rad/s), the two last signals (rad))."""
        return np.array((self.integral,) + tuple(self._d_states) + tuple(self._last_signals))

    def set_state(self, values: ArrayLike) -> None:
        """Set the vector of :meth:`state`."""
        integral, rate_e, rate_y, signal_e, signal_y = (float(v) for v in np.ravel(values))
        self.integral = integral
        self._d_states = (rate_e, rate_y)
        self._last_signals = (signal_e, signal_y)

    def reset(self) -> None:
        """Zero the integral and the derivative state."""
        self.integral = 0.0
        self._d_states = (0.0, 0.0)
        self._last_signals = (0.0, 0.0)
