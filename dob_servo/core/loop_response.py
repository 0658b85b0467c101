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
Frequency response, noise gain and margins of the sampled loop model.

The loop is :func:`dob_servo.core.loop_model.identify_loop`'s model of one
run, read off the step objects (plant ZOH, command delay line, PID, DOB as
:class:`~dob_servo.core.controller.ServoController` runs them)::

    x_k+1 = Phi x_k + G v_k,        (y_k, u_k, e_k, delta_k) = H x_k + J v_k

with v_k = (r_k, d_k, zeta_k): the input disturbance d_k (V, added to the
plant's input over [t_k, t_k+1]) and the measurement noise zeta_k (rad, added
to y_k). Phi is the matrix the controller's stability check builds
(:func:`~dob_servo.core.stability.sampled_loop_matrix`), so every number here
belongs to the loop the controller accepts or refuses.
"""

from dataclasses import dataclass
import functools
import math
from typing import Callable, Dict, List, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from .errors import ConfigError
from .loop_model import identify_loop, INPUT_NAMES, LoopModel, OUTPUT_NAMES
from .settings import ControllerConfig, ExperimentConfig, PlantConfig
from .stability import loop_matrix_radius, STABILITY_TOLERANCE
from .xferfcn import TransferFunction

__all__ = ['loop_gain', 'LoopResponse', 'margin_grid', 'margins']

#: Doublings of the H2 gramian's sum: 2^60 steps, enough for a radius of 1 - 1e-9.
_MAX_DOUBLINGS = 60


@dataclass(frozen=True)
class LoopResponse:
    """
    The sampled loop of one design, one plant and one constant command delay.

    Attributes
    ----------
    model : LoopModel
        x_k+1 = Phi x_k + G v_k, z_k = H x_k + J v_k (:mod:`dob_servo.core.loop_model`).
    dt : float
        Sample time (s).
    delay_steps : int
        Constant command delay D (steps): the plant applies u_k-D.

    """

    model: LoopModel
    dt: float
    delay_steps: int

    @classmethod
    def of(cls, config: ControllerConfig, plant: TransferFunction,
           delay_steps: int) -> 'LoopResponse':
        """
        Return the loop of `config` (limits and supervisor removed) with `plant` at a delay.

        Parameters
        ----------
        config : ControllerConfig
            The design.
        plant : TransferFunction
            P(s) (rad/V), ZOH-discretised at the controller's sample time.
        delay_steps : int
            Constant command delay (steps), >= 0.

        """
        plant_config = PlantConfig(num=tuple(plant.num), den=tuple(plant.den),
                                   sample_time=config.sample_time)
        experiment = ExperimentConfig(name='design', plant=plant_config,
                                      controller=config.linear(), delay_steps=delay_steps)
        return cls(identify_loop(experiment), config.sample_time, int(delay_steps))

    @property
    def A(self) -> NDArray[np.float64]:  # noqa: N802 (the state-space names)
        """Return Phi."""
        n = self.model.states
        return self.model.matrix[:n, :n]

    @property
    def B(self) -> NDArray[np.float64]:  # noqa: N802
        """Return G (inputs :data:`~dob_servo.core.loop_model.INPUT_NAMES`)."""
        n = self.model.states
        return self.model.matrix[:n, n:]

    @property
    def C(self) -> NDArray[np.float64]:  # noqa: N802
        """Return H (outputs :data:`~dob_servo.core.loop_model.OUTPUT_NAMES`)."""
        n = self.model.states
        return self.model.matrix[n:, :n]

    @property
    def D(self) -> NDArray[np.float64]:  # noqa: N802
        """Return J."""
        n = self.model.states
        return self.model.matrix[n:, n:]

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

        A state that no input drives and whose row of A is that of the identity stays
        at 0 in every response: it is left out.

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
        ndarray of complex, shape (k, 4, 3)
            ``[i, OUTPUT_NAMES.index(out), INPUT_NAMES.index(in)]`` (rad/V, V/rad, ...).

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
        return self.frequency_response(frequency_hz)[:, OUTPUT_NAMES.index(output),
                                                     INPUT_NAMES.index(input_)]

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
        i, j = OUTPUT_NAMES.index(output), INPUT_NAMES.index(input_)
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


def loop_gain(system: LoopResponse, frequency_hz: ArrayLike) -> NDArray[np.complex128]:
    """
    Return the loop gain L at the plant's input, from the closed loop.

    With d at the plant's input, the applied input a_k = u_k-D is a = -L (a + d),
    so L = -T / (1 + T), T = z^-D times the response from d to u. A gain g at the
    plant's input (the plant P x g) closes 1 + g L = 0.
    """
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    shift = np.exp(-2j * np.pi * f * system.dt * system.delay_steps)
    t = shift * system.response(f, 'u', 'd')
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


def _crossings(system: LoopResponse, low: NDArray[np.float64], high: NDArray[np.float64],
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


def margins(system: LoopResponse, frequency_hz: ArrayLike) -> Dict[str, float]:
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
