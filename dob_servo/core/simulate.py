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
Offline simulator: the core objects in a plain loop, no ROS.

Each step k (t_k = k dt): y_k = the plant's measured position, r_k =
reference(t_k), d_k = disturbance(t_k), u_k from the controller, then the plant
side (:class:`~dob_servo.core.plant_side.PlantSide`: command delay, clip,
plant) applies u_k with d_k over [t_k, t_k+1]; the controller gets the input
applied over the last step, u_applied,k-1, as the servo amplifier's report. The
nodes run the same objects in lockstep mode.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from .controller import ServoController
from .errors import DobServoError
from .metrics import fit_sine
from .plant_side import PlantSide
from .settings import ExperimentConfig
from .signals import make_profile
from .timebase import step_time

__all__ = ['ClosedLoop', 'DIVERGED', 'RESULT_FIELDS', 'simulate', 'SimResult',
           'steady_sine_amplitude']

#: A signal of time: r(t) (rad) or d(t) (V) of t (s).
Signal = Callable[[float], float]

#: |y| (rad) beyond which steady_sine_amplitude calls a run diverged.
DIVERGED = 1e3

RESULT_FIELDS = ('t', 'r', 'y', 'y_true', 'error', 'u_r', 'p', 'i', 'd_term', 'delta', 'u', 'd',
                 'dob_enabled', 'saturated', 'supervisor_fault')


@dataclass
class SimResult:
    """
    Sampled run; every array has shape (n,).

    Attributes
    ----------
    t : time (s); r, y, y_true : set-point, measured and noise-free position (rad);
    error : r - y (rad); u_r : PID output (V); p, i, d_term : PID terms (V);
    delta : DOB estimate (V); u : command (V); d : input disturbance (V);
    dob_enabled, saturated : 0/1 flags (dob_enabled: the DOB compensated the step);
    supervisor_fault : the supervisor's latched fault code after the step
    (:mod:`dob_servo.core.supervisor`: 0 none, 1 DOB off, 2 command held).

    """

    name: str
    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    error: np.ndarray
    u_r: np.ndarray
    p: np.ndarray
    i: np.ndarray
    d_term: np.ndarray
    delta: np.ndarray
    u: np.ndarray
    d: np.ndarray
    dob_enabled: np.ndarray
    saturated: np.ndarray
    supervisor_fault: np.ndarray


class ClosedLoop:
    """
    A controller and a plant side in one loop, stepped one sample at a time.

    Parameters
    ----------
    controller : ServoController
    plant_side : PlantSide
        Same sample time as the controller.
    reference, disturbance : callable, optional
        r(t) (rad) and d(t) (V) of t (s); 0 if None.

    """

    def __init__(self, controller: ServoController, plant_side: PlantSide,
                 reference: Optional[Signal] = None,
                 disturbance: Optional[Signal] = None) -> None:
        self.controller = controller
        self.plant_side = plant_side
        self.dt = plant_side.dt
        self.reference = reference or _zero
        self.disturbance = disturbance or _zero
        self.k = 0

    @classmethod
    def from_experiment(cls, experiment: ExperimentConfig) -> 'ClosedLoop':
        """Build the loop of `experiment` (no stability check: ask stability for that)."""
        return cls(ServoController(experiment.controller),
                   PlantSide(experiment.plant, experiment.delay_steps, experiment.random_delay,
                             experiment.delay_seed),
                   make_profile(experiment.reference), make_profile(experiment.disturbance))

    def applied(self) -> float:
        """Return the input applied over the last step (V): delayed, clipped (the report)."""
        return self.plant_side.applied()

    def step(self) -> Tuple[float, ...]:
        """Run step k and return its row, in the order of RESULT_FIELDS."""
        k = self.k
        t = step_time(k, self.dt)
        sample = self.plant_side.measure()
        r = self.reference(t)
        d = self.disturbance(t)
        out = self.controller.step(r, sample.y, sample.applied)
        self.plant_side.step(out.u, d)
        self.k += 1
        return (t, r, sample.y, sample.y_true, out.error, out.u_r, out.p, out.i, out.d,
                out.delta, out.u, d, float(out.dob_enabled), float(out.saturated),
                float(out.supervisor_fault))


def _zero(t: float) -> float:
    return 0.0


def simulate(experiment: ExperimentConfig, steps: Optional[int] = None,
             on_step: Optional[Callable[[int, 'ClosedLoop'], None]] = None) -> SimResult:
    """
    Run an experiment offline.

    Parameters
    ----------
    experiment : ExperimentConfig
        Plant, controller and signal settings.
    steps : int, optional
        Number of steps; the plant's duration / sample time by default.
    on_step : callable, optional
        ``on_step(k, loop)`` before step k, for scripted runtime changes
        (e.g. ``loop.controller.reconfigure(...)``).

    Returns
    -------
    SimResult

    """
    loop = ClosedLoop.from_experiment(experiment)
    n = experiment.plant.steps() if steps is None else int(steps)
    rows = np.empty((n, len(RESULT_FIELDS)))
    for k in range(n):
        if on_step is not None:
            on_step(k, loop)
        rows[k] = loop.step()
    columns = {name: rows[:, index].copy() for index, name in enumerate(RESULT_FIELDS)}
    return SimResult(name=experiment.name, **columns)


def steady_sine_amplitude(experiment: ExperimentConfig, frequency_hz: float,
                          t_min: float) -> float:
    """
    Run `experiment` and return the amplitude (rad) of y at `frequency_hz` after `t_min`.

    The amplitude is the least-squares sine fit of :func:`dob_servo.core.metrics.fit_sine`
    over the whole periods after `t_min` (s). A run that diverges (|y| > DIVERGED, a
    non-finite value, or a plant input that is not finite) gives inf.
    """
    try:
        result = simulate(experiment)
    except DobServoError:
        return math.inf
    if not np.all(np.abs(result.y) <= DIVERGED):
        return math.inf
    return fit_sine(result.t, result.y, frequency_hz, t_min=t_min).amplitude
