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

The estimate of the input-equivalent disturbance is::

    delta = Q Pn^-1 y - Q u,        u = u_r - delta

(Fig. 2 of the paper). Both filters are discretised with the same method
(Tustin by default). Tustin gives the Q path a direct feed-through D_u, so the
implicit equation u = u_r - (dy - C_u x_u - D_u u) is solved in closed form::

    u = (u_r - dy + C_u x_u) / (1 - D_u)

where dy is the output of Q Pn^-1 for the current y. ZOH of Q Pn^-1 is offered
but does not match the continuous design (a held y is a poor model of a
measured position).
"""

import collections
import math
from typing import Deque, Optional, Tuple

import numpy as np

from .lti import DiscreteStateSpace, StateSpaceFilter
from .qfilter import check_realizable
from .xferfcn import TransferFunction

__all__ = ['DisturbanceObserver', 'MAX_HISTORY', 'MIN_HISTORY']

#: Samples kept to warm-start new filters after a change of Q or Pn.
MIN_HISTORY = 200
MAX_HISTORY = 20000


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

    Attributes
    ----------
    estimate : float
        The last disturbance estimate delta (V), kept up to date whether the
        compensation is enabled or not.

    """

    def __init__(self, nominal: TransferFunction, q: TransferFunction, dt: float,
                 method: str = 'tustin') -> None:
        self.dt = float(dt)
        self.method = method
        self.estimate = 0.0
        self._history: Deque[Tuple[float, float]] = collections.deque(maxlen=MIN_HISTORY)
        self._build(nominal, q)

    def _build(self, nominal: TransferFunction, q: TransferFunction) -> None:
        check_realizable(q, nominal)
        self.nominal = nominal
        self.q = q
        self._y_path = StateSpaceFilter(
            DiscreteStateSpace.from_tf(nominal.inverse_times(q), self.dt, self.method))
        self._u_path = StateSpaceFilter(DiscreteStateSpace.from_tf(q, self.dt, self.method))
        slowest = min(abs(np.real(self.q.poles())))
        wanted = int(math.ceil(20.0 / (slowest * self.dt))) if slowest > 0 else MAX_HISTORY
        length = min(max(MIN_HISTORY, wanted), MAX_HISTORY)
        self._history = collections.deque(self._history, maxlen=length)

    def set_filter(self, q: Optional[TransferFunction] = None,
                   nominal: Optional[TransferFunction] = None) -> float:
        """
        Replace Q and/or Pn mid-run.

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
        self._build(nominal if nominal is not None else self.nominal,
                    q if q is not None else self.q)
        delta = 0.0
        for y, u in self._history:
            delta = self._y_path.output(y) - self._u_path.output(u)
            self._y_path.advance(y)
            self._u_path.advance(u)
        self.estimate = delta
        return delta

    def solve(self, u_r: float, y: float, enabled: bool = True) -> float:
        """
        Return the unsaturated command u (V) for PID output `u_r` and position `y`.

        With `enabled` false, u = u_r. The state is not changed.
        """
        if not enabled:
            return u_r
        dy = self._y_path.output(y)
        return (u_r - dy + self._u_path.free_output()) / (1.0 - self._u_path.feedthrough)

    def commit(self, y: float, u_applied: float) -> float:
        """
        Advance the filters with the measured `y` and the applied command `u_applied`.

        Returns
        -------
        float
            delta (V), the disturbance estimate for this step.

        """
        delta = self._y_path.output(y) - self._u_path.output(u_applied)
        self._y_path.advance(y)
        self._u_path.advance(u_applied)
        self._history.append((y, u_applied))
        self.estimate = delta
        return delta

    def reset(self) -> None:
        """Zero the filter states and the history."""
        self._y_path.reset()
        self._u_path.reset()
        self._history.clear()
        self.estimate = 0.0
