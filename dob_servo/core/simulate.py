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

Each step k (t_k = k dt): y_k = plant position (+ zeta_k), r_k = reference(t_k),
d_k = disturbance(t_k), u_k from the controller, then the plant advances with
u_applied,k + d_k held for dt. The nodes run the same sequence in lockstep mode.

u_applied,k is u_k unless the experiment has a command delay
(:class:`~dob_servo.core.delay.CommandDelay`: the newest command that has
arrived), clipped to the plant's ``input_limit`` (the amplifier's saturation,
:func:`~dob_servo.core.plausibility.saturate`); the controller gets the input
applied over the last step, u_applied,k-1, as the servo amplifier's report.
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from .config import ExperimentConfig
from .controller import ServoController
from .delay import CommandDelay
from .errors import DobServoError
from .metrics import fit_sine
from .plant import MeasurementNoise, Plant
from .plausibility import saturate
from .signals import make_profile
from .timebase import step_time

__all__ = ['ClosedLoop', 'DIVERGED', 'RESULT_FIELDS', 'simulate', 'SimResult',
           'steady_sine_amplitude']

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
    The loop of one experiment, stepped one sample at a time.

    Parameters
    ----------
    experiment : ExperimentConfig

    """

    def __init__(self, experiment: ExperimentConfig) -> None:
        self.experiment = experiment
        plant_config = experiment.plant
        self.dt = plant_config.sample_time
        self.plant = Plant(plant_config.model(), self.dt, plant_config.substeps,
                           plant_config.initial_state or None)
        self.noise = MeasurementNoise(plant_config.noise_stddev, plant_config.noise_seed,
                                      plant_config.encoder_counts_per_rev)
        self.controller = ServoController(experiment.controller, check_stability=False)
        self.delay = CommandDelay(experiment.delay_steps, experiment.random_delay,
                                  experiment.delay_seed)
        self.reference = make_profile(experiment.reference)
        self.disturbance = make_profile(experiment.disturbance)
        self.input_limit = plant_config.input_limit
        self.k = 0

    def applied(self) -> float:
        """Return the input applied over the last step (V): delayed, clipped (the report)."""
        return saturate(self.delay.last_applied, self.input_limit)

    def step(self) -> Tuple[float, ...]:
        """Run step k and return its row, in the order of RESULT_FIELDS."""
        k = self.k
        t = step_time(k, self.dt)
        y_true = self.plant.position()
        y = self.noise.measure(y_true, k)
        r = self.reference(t)
        d = self.disturbance(t)
        out = self.controller.step(r, y, self.applied())
        self.plant.step(saturate(self.delay.apply(k, out.u), self.input_limit) + d)
        self.k += 1
        return (t, r, y, y_true, out.error, out.u_r, out.p, out.i, out.d, out.delta, out.u, d,
                float(out.dob_enabled), float(out.saturated), float(out.supervisor_fault))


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
    loop = ClosedLoop(experiment)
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
