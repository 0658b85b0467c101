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
The sampled servo loop as a discrete state-space model with inputs and outputs.

The controller's linear map is identified by stepping a
:class:`~dob_servo.core.controller.ServoController` of the linear design
(``ControllerConfig.linear``) from each unit state and each unit input, as
:mod:`dob_servo.core.stability` identifies its Phi: the numbers are those of
the controller's own discretisation (Tustin DOB, Euler integral, Tustin
derivative filter). The plant's ZOH model (as :class:`~dob_servo.core.plant.Plant`
steps it) and the constant command delay line
(:class:`~dob_servo.core.delay.CommandDelay`) are joined to it in the order of one
step of the loop (:class:`~dob_servo.core.simulate.ClosedLoop`)::

    y_k    = Cp xp_k                        measured y_k + zeta_k
    u_k    = controller(y_k + zeta_k, w_k)  w_k = a_k-1, the input the plant reports
    a_k    = u_k-D                          the newest command arrived (D = 0: u_k)
    xp_k+1 = Ap xp_k + Bp (a_k + d_k)

The state is (plant, delay line, controller) in the order of
``stability.sampled_loop_matrix``, and A is that matrix (``test/test_design.py``
checks it to 1e-12). One controller identification serves every plant and
every delay, which is what makes a design grid fast.
"""

from dataclasses import dataclass
import functools
import math
from typing import Callable, Dict, List, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from .controller import ServoController
from .errors import ConfigError
from .lti import DiscreteStateSpace
from .settings import ControllerConfig
from .stability import loop_matrix_radius, STABILITY_TOLERANCE

__all__ = ['ControllerSystem', 'INPUTS', 'loop_gain', 'loop_system', 'LoopSystem', 'margin_grid',
           'margins', 'OUTPUTS']

#: Inputs of a :class:`LoopSystem`: the input disturbance d_k (V, added to the plant's
#: input over [t_k, t_k+1]) and the measurement noise zeta_k (rad, added to y_k).
INPUTS = ('d', 'zeta')
#: Outputs of a :class:`LoopSystem` at step k: the plant's position y_k (noise-free,
#: rad), the command u_k (V) and the input a_k applied over [t_k, t_k+1] (V).
OUTPUTS = ('y', 'u', 'applied')
#: Doublings of the H2 gramian's sum: 2^60 steps, enough for a radius of 1 - 1e-9.
_MAX_DOUBLINGS = 60


@dataclass(frozen=True)
class _StateSpace:
    """
    x_k+1 = A x_k + B w_k, z_k = C x_k + D w_k, sampled at `dt` (s).

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, inputs)
    C : ndarray, shape (outputs, n)
    D : ndarray, shape (outputs, inputs)
    dt : float

    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    dt: float


@dataclass(frozen=True)
class ControllerSystem(_StateSpace):
    """
    The linear controller as one step maps it (a state space, :class:`_StateSpace`).

    Inputs: the measured position y_k (rad) and the input w_k (V) the plant
    reports applied over the last step; output: the command u_k (V).
    """

    @classmethod
    def identify(cls, config: ControllerConfig) -> 'ControllerSystem':
        """
        Step a ServoController of ``config.linear()`` once from each unit state and input.

        Parameters
        ----------
        config : ControllerConfig
            The design (validated here; command limits and supervisor removed).

        """
        controller = ServoController(config.linear())
        n = controller.state().size
        after = np.empty((n, n + 2))
        command = np.empty((1, n + 2))
        for column in range(n + 2):
            start = np.zeros(n)
            if column < n:
                start[column] = 1.0
            controller.set_state(start)
            out = controller.step(0.0, 1.0 if column == n else 0.0,
                                  1.0 if column == n + 1 else 0.0)
            after[:, column] = controller.state()
            command[0, column] = out.u
        return cls(after[:, :n], after[:, n:], command[:, :n], command[:, n:],
                   controller.config.sample_time)


@dataclass(frozen=True)
class LoopSystem(_StateSpace):
    """
    The closed sampled loop (a state space, :class:`_StateSpace`).

    Inputs w = (d, zeta) of :data:`INPUTS`, outputs z = (y, u, applied) of
    :data:`OUTPUTS`.
    """

    def spectral_radius(self) -> float:
        """Return max |eig(A)| over the states that change (``stability.loop_matrix_radius``)."""
        return self._radius

    @functools.cached_property
    def _radius(self) -> float:
        return loop_matrix_radius(self.A)

    @functools.cached_property
    def _balanced(self) -> Tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """
        Return (A, B, C) of the states that change, scaled by powers of 2 (LAPACK balancing).

        The DOB's realisation of Q Pn^-1 spans 1e-4..1e13 for N = 3: unscaled, the
        Lyapunov equation and the resolvent lose every digit.
        """
        unit = np.eye(self.A.shape[0])
        keep = [s for s in range(self.A.shape[0])
                if not (np.array_equal(self.A[s], unit[s]) and not np.any(self.B[s]))]
        a = self.A[np.ix_(keep, keep)]
        _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
        return (a * scale[None, :] / scale[:, None], self.B[keep] / scale[:, None],
                self.C[:, keep] * scale[None, :])

    def is_stable(self) -> bool:
        """Return whether the radius is below 1 - STABILITY_TOLERANCE, as the check demands."""
        return self.spectral_radius() < 1.0 - STABILITY_TOLERANCE

    def frequency_response(self, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
        """
        Return G(e^(j 2 pi f dt)) from every input to every output.

        Parameters
        ----------
        frequency_hz : array_like, shape (k,)
            Frequencies (Hz), 0 < f <= the Nyquist frequency 1 / (2 dt).

        Returns
        -------
        ndarray of complex, shape (k, 3, 2)
            ``[i, OUTPUTS.index(out), INPUTS.index(in)]`` (rad/V, V/V, V/rad, ...).

        """
        f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
        nyquist = 0.5 / self.dt
        if f.size == 0 or not np.all((f > 0.0) & (f <= nyquist * (1.0 + 1e-12))):
            raise ConfigError(f'frequencies must be in (0, {nyquist:g}] Hz (Nyquist), got '
                              f'{f.min():g}..{f.max():g} Hz')
        z = np.exp(2j * np.pi * f * self.dt)
        a, b, c = self._balanced
        shifted = z[:, None, None] * np.eye(a.shape[0]) - a
        x = np.linalg.solve(shifted, np.broadcast_to(b, (f.size,) + b.shape))
        return np.asarray(c @ x + self.D, dtype=np.complex128)

    def response(self, frequency_hz: ArrayLike, output: str,
                 input_: str) -> NDArray[np.complex128]:
        """Return the frequency response from `input_` to `output` (names), shape (k,)."""
        return self.frequency_response(frequency_hz)[:, OUTPUTS.index(output),
                                                     INPUTS.index(input_)]

    def h2_norm(self, output: str, input_: str) -> float:
        """
        Return the H2 norm from `input_` to `output`: rms output per rms white input.

        sqrt(sum_k h_k^2) of the impulse response h: the gramian
        sum_k A^k B B^T A^kT over the states that change, summed by doubling
        (squared Smith iteration: a sum of positive terms, which keeps its digits
        where the Lyapunov solvers lose them on the DOB's realisation); inf for
        an unstable loop.
        """
        if not self.is_stable():
            return math.inf
        i, j = OUTPUTS.index(output), INPUTS.index(input_)
        a, b_all, c_all = self._balanced
        b, c = b_all[:, j:j + 1], c_all[i:i + 1]
        gramian = b @ b.T
        power = a
        for _ in range(_MAX_DOUBLINGS):
            gramian = gramian + power @ gramian @ power.T
            power = power @ power
            if not np.any(np.abs(power) > 1e-17):
                break
        return float(math.sqrt(float((c @ gramian @ c.T)[0, 0]) + float(self.D[i, j]) ** 2))


def _delay_line(delay_steps: int) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
    """
    Return (shift, entry) of the delay line's state s = (D commands in flight, last applied).

    s_k+1 = shift s_k + entry u_k; the applied input a_k is ``s_k[0]`` (D > 0) or u_k.
    """
    size = delay_steps + 1
    shift = np.zeros((size, size))
    entry = np.zeros(size)
    if delay_steps == 0:
        entry[0] = 1.0
        return shift, entry
    for i in range(delay_steps - 1):
        shift[i, i + 1] = 1.0
    entry[delay_steps - 1] = 1.0
    shift[delay_steps, 0] = 1.0
    return shift, entry


def loop_system(controller: ControllerSystem, plant: DiscreteStateSpace,
                delay_steps: int) -> LoopSystem:
    """
    Join the controller, the plant and a constant command delay into the closed loop.

    Parameters
    ----------
    controller : ControllerSystem
        The identified controller.
    plant : DiscreteStateSpace
        The plant P(s) discretised by ZOH at the controller's step (strictly proper).
    delay_steps : int
        Constant command delay D (steps), >= 0.

    Returns
    -------
    LoopSystem
        State (plant, delay line, controller).

    """
    if isinstance(delay_steps, bool) or int(delay_steps) != delay_steps or delay_steps < 0:
        raise ConfigError(f'delay must be an integer number of steps >= 0, got {delay_steps!r}')
    delay_steps = int(delay_steps)
    if plant.dt != controller.dt or np.any(plant.D):
        raise ConfigError('the plant must be strictly proper and sampled at the controller step')
    ap, bp, cp = plant.A, plant.B[:, 0], plant.C[0]
    shift, entry = _delay_line(delay_steps)
    n_p, n_s, n_c = ap.shape[0], shift.shape[0], controller.A.shape[0]
    n = n_p + n_s + n_c
    plant_rows, line_rows, ctrl_rows = (slice(0, n_p), slice(n_p, n_p + n_s),
                                        slice(n_p + n_s, n))
    # u_k = ku x_k + kz zeta_k: the controller sees y_k = Cp xp_k and w_k = the last applied.
    ku = np.zeros(n)
    ku[plant_rows] = controller.D[0, 0] * cp
    ku[n_p + n_s - 1] = controller.D[0, 1]
    ku[ctrl_rows] = controller.C[0]
    kz = controller.D[0, 0]
    # a_k = ka x_k + kaz zeta_k.
    if delay_steps:
        ka = np.zeros(n)
        ka[n_p] = 1.0
        kaz = 0.0
    else:
        ka, kaz = ku, kz
    a = np.zeros((n, n))
    b = np.zeros((n, 2))
    a[plant_rows, plant_rows] = ap
    a[plant_rows] += np.outer(bp, ka)
    b[plant_rows, 0] = bp
    b[plant_rows, 1] = bp * kaz
    a[line_rows, line_rows] = shift
    a[line_rows] += np.outer(entry, ku)
    b[line_rows, 1] = entry * kz
    a[ctrl_rows, ctrl_rows] = controller.A
    a[ctrl_rows, plant_rows] += np.outer(controller.B[:, 0], cp)
    a[ctrl_rows, n_p + n_s - 1] += controller.B[:, 1]
    b[ctrl_rows, 1] = controller.B[:, 0]
    c = np.zeros((3, n))
    d = np.zeros((3, 2))
    c[0, plant_rows] = cp
    c[1], d[1, 1] = ku, kz
    c[2], d[2, 1] = ka, kaz
    return LoopSystem(a, b, c, d, controller.dt)


def loop_gain(system: LoopSystem, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
    """
    Return the loop gain L at the plant's input, from the closed loop.

    With d at the plant's input, the applied input is a = -L (a + d), so
    L = -T / (1 + T), T = the response from d to the applied input. A gain g
    at the plant's input (the plant P x g) closes 1 + g L = 0.
    """
    t = system.response(frequency_hz, 'applied', 'd')
    return np.asarray(-t / (1.0 + t), dtype=np.complex128)


def margin_grid(dt: float, delay_steps: int = 0, f_min_hz: float = 1e-3,
                points_per_decade: int = 25) -> NDArray[np.float64]:
    """
    Return the frequencies (Hz) on which :func:`margins` brackets its crossings.

    A log grid from `f_min_hz` to the Nyquist frequency 1 / (2 dt), joined with
    a linear one of 8 (D + 2) points up to Nyquist: a delay of D steps turns
    the phase by D pi over that range, and a bracket must not hold two crossings.
    """
    nyquist = 0.5 / dt
    count = max(2, int(math.ceil(math.log10(nyquist / f_min_hz) * points_per_decade)) + 1)
    linear = np.linspace(0.0, nyquist, 8 * (int(delay_steps) + 2) + 1)[1:]
    return np.unique(np.concatenate((np.logspace(math.log10(f_min_hz), math.log10(nyquist),
                                                 count), linear)))


#: Points per bracket of a crossing, evaluated at once, twice (nested) before the
#: linear interpolation: a bracket's span shrinks 23^2 times.
_BRACKET_POINTS = 24


def _crossings(system: LoopSystem, low: NDArray[np.float64], high: NDArray[np.float64],
               measure: Callable[[NDArray[np.complex128]], NDArray[np.float64]],
               levels: int = 2) -> List[Tuple[float, complex]]:
    """
    Return (frequency in Hz, L) where measure(L) crosses 0 inside each bracket [low, high].

    Each bracket is sampled at _BRACKET_POINTS log-spaced points in one batch, the
    sub-bracket of the sign change is sampled again (`levels` times in all), and
    the crossing is interpolated linearly between the last two samples around it.
    """
    if low.size == 0:
        return []
    share = np.linspace(0.0, 1.0, _BRACKET_POINTS)
    fine = np.exp(np.log(low)[:, None] + share[None, :] * np.log(high / low)[:, None])
    gain = loop_gain(system, fine.ravel()).reshape(fine.shape)
    value = measure(gain)
    rows, found = [], []
    for row in range(low.size):
        sign = np.flatnonzero(value[row, :-1] * value[row, 1:] <= 0.0)
        if sign.size:
            rows.append((row, int(sign[0])))
    if levels > 1:
        return _crossings(system, np.array([fine[r, j] for r, j in rows]),
                          np.array([fine[r, j + 1] for r, j in rows]), measure, levels - 1)
    for row, j in rows:
        v0, v1 = value[row, j], value[row, j + 1]
        t = 0.0 if v0 == v1 else v0 / (v0 - v1)
        found.append((float(fine[row, j] * (fine[row, j + 1] / fine[row, j]) ** t),
                      complex(gain[row, j] + t * (gain[row, j + 1] - gain[row, j]))))
    return found


def margins(system: LoopSystem, frequency_hz: ArrayLike) -> Dict[str, float]:
    """
    Return the gain and phase margins of the loop gain at the plant's input (:func:`loop_gain`).

    Crossings are bracketed on `frequency_hz` (ascending, Hz, up to the Nyquist
    frequency, where L is real), sampled at 24 points inside each bracket and
    again inside the sub-bracket of the crossing, then interpolated linearly in L.

    Returns
    -------
    dict
        ``gain_margin``: the factor the plant gain may grow by before the loop
        becomes unstable (the smallest 1/|L| where L crosses the negative real
        axis inside the unit circle; inf if it never does);
        ``gain_margin_low``: the factor it may shrink to (the largest 1/|L| at
        such a crossing outside the unit circle; 0 if none);
        ``phase_margin_deg``: the smallest 180 deg + arg L (wrapped to
        (-180, 180]) over the crossings of |L| = 1 (inf if none);
        ``crossover_hz``: the frequency of that phase margin (Hz; NaN if none).
        All NaN for an unstable loop.

    """
    names = ('gain_margin', 'gain_margin_low', 'phase_margin_deg', 'crossover_hz')
    if not system.is_stable():
        return dict.fromkeys(names, math.nan)
    f = np.asarray(frequency_hz, dtype=float)
    gain = loop_gain(system, f)
    upper, lower = math.inf, 0.0
    phase, crossover = math.inf, math.nan
    factors = []
    imag, real = gain.imag, gain.real
    brackets = np.flatnonzero((imag[:-1] * imag[1:] < 0.0) & ((real[:-1] < 0.0)
                                                              | (real[1:] < 0.0)))
    for _, crossing in _crossings(system, f[brackets], f[brackets + 1], lambda g: g.imag):
        if crossing.real < 0.0:
            factors.append(1.0 / abs(crossing))
    if gain[-1].real < 0.0 and abs(gain[-1].imag) <= 1e-9 * abs(gain[-1]):
        factors.append(1.0 / abs(gain[-1]))
    for factor in factors:
        if factor > 1.0:
            upper = min(upper, factor)
        else:
            lower = max(lower, factor)
    magnitude = np.log(np.abs(gain))
    brackets = np.flatnonzero(magnitude[:-1] * magnitude[1:] < 0.0)
    for where, crossing in _crossings(system, f[brackets], f[brackets + 1],
                                      lambda g: np.log(np.abs(g))):
        margin = 180.0 + math.degrees(float(np.angle(crossing)))
        margin = margin - 360.0 if margin > 180.0 else margin
        if margin < phase:
            phase, crossover = margin, where
    return dict(zip(names, (upper, lower, phase, crossover)))
