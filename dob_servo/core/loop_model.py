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
The sampled loop of one run as a linear state-space model, and many runs stepped at once.

Without clips (``input_limit``, ``u_min``/``u_max`` infinite), encoder
quantisation and random delay, one step of the offline simulator
(:class:`~dob_servo.core.simulate.ClosedLoop`: plant side, delay line, PID,
DOB) is linear in the loop's state x (as
:func:`~dob_servo.core.stability.loop_state` orders it) and the step's
inputs v_k = (r_k, d_k, zeta_k)::

    x_k+1 = Phi x_k + G v_k,        (y_k, u_k, e_k, delta_k) = H x_k + J v_k

Like :func:`~dob_servo.core.stability.sampled_loop_matrix`, :func:`identify_loop`
reads [Phi G; H J] off the step objects themselves: each column is one step of
a :class:`~dob_servo.core.controller.ServoController` and a
:class:`~dob_servo.core.plant_side.PlantSide` from a unit state or input. So
the model is the step logic, not a second implementation of it; what it leaves
out is the supervisor (nonlinear), whose trips
:func:`~dob_servo.core.supervisor.may_trip` screens for afterwards.
:func:`run_loop_models` steps many such models in one time loop, numpy over a
leading case axis; ``test/test_sweep.py`` checks its figures against
:func:`~dob_servo.core.simulate.simulate` to 1e-9.
"""

from dataclasses import dataclass, replace
import math
from typing import Callable, Dict, Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from .controller import ServoController
from .errors import ConfigError
from .plant_side import PlantSide
from .settings import ExperimentConfig
from .signals import make_profile
from .simulate import ClosedLoop
from .stability import loop_state, set_loop_state
from .timebase import step_time

__all__ = ['identify_loop', 'INPUT_NAMES', 'linear_reason', 'LoopModel', 'OUTPUT_NAMES',
           'run_inputs', 'run_loop_models']

#: The step's inputs: set-point (rad), input disturbance (V), measurement noise (rad).
INPUT_NAMES = ('r', 'd', 'zeta')
#: The step's outputs: measured position (rad), command (V), error r - y (rad), estimate (V).
OUTPUT_NAMES = ('y', 'u', 'error', 'delta')


def linear_reason(experiment: ExperimentConfig) -> str:
    """
    Return why the loop of `experiment` is not linear ('' if it is).

    Parameters
    ----------
    experiment : ExperimentConfig

    Returns
    -------
    str
        The nonlinear parts, e.g. ``'input_limit 10 V (clip)'``.

    """
    plant, controller = experiment.plant, experiment.controller
    reasons = []
    if experiment.random_delay:
        reasons.append(f'random command delay 0..{experiment.random_delay} steps')
    if plant.encoder_counts_per_rev:
        reasons.append(f'encoder quantisation ({plant.encoder_counts_per_rev} counts/rev)')
    if math.isfinite(plant.input_limit):
        reasons.append(f'input_limit {plant.input_limit:g} V (clip)')
    if math.isfinite(controller.u_min) or math.isfinite(controller.u_max):
        reasons.append(f'command limits u_min {controller.u_min:g} / u_max {controller.u_max:g} V')
    return ', '.join(reasons)


@dataclass(frozen=True)
class LoopModel:
    """
    One run's sampled loop: x_k+1 = Phi x_k + G v_k, outputs H x_k + J v_k.

    Attributes
    ----------
    matrix : ndarray, shape (n + 4, n + 3)
        [[Phi, G], [H, J]] for the state x (n), the inputs :data:`INPUT_NAMES`
        and the outputs :data:`OUTPUT_NAMES`.
    x0 : ndarray, shape (n,)
        The state at step 0 (the plant's ``initial_state``, the rest zero).

    """

    matrix: NDArray[np.float64]
    x0: NDArray[np.float64]

    @property
    def states(self) -> int:
        """Return n, the number of states."""
        return self.x0.size


def _step(loop: ClosedLoop, r: float, d: float, zeta: float) -> NDArray[np.float64]:
    """Run one step as ClosedLoop.step does, with y = y_true + `zeta`; return the outputs."""
    sample = loop.plant_side.measure()
    out = loop.controller.step(r, sample.y + zeta, sample.applied)
    loop.plant_side.step(out.u, d)
    return np.array((sample.y + zeta, out.u, out.error, out.delta))


def identify_loop(experiment: ExperimentConfig) -> LoopModel:
    """
    Return the loop model of `experiment`, read off its step objects.

    Parameters
    ----------
    experiment : ExperimentConfig
        A run whose loop is linear (:func:`linear_reason` is '').

    Raises
    ------
    ConfigError
        If the loop is not linear, or a setting is invalid.

    """
    reason = linear_reason(experiment)
    if reason:
        raise ConfigError(f'the loop of {experiment.name} is not linear: {reason}')
    plant = replace(experiment.plant, noise_stddev=0.0, initial_state=())
    loop = ClosedLoop(ServoController(experiment.controller.linear()),
                      PlantSide(plant, experiment.delay_steps))
    n = loop_state(loop).size
    inputs = len(INPUT_NAMES)
    matrix = np.empty((n + len(OUTPUT_NAMES), n + inputs))
    for column in range(n + inputs):
        unit = np.zeros(n + inputs)
        unit[column] = 1.0
        loop.k = loop.plant_side.k = 0
        set_loop_state(loop, unit[:n])
        outputs = _step(loop, *unit[n:])
        matrix[:n, column] = loop_state(loop)
        matrix[n:, column] = outputs
    x0 = np.zeros(n)
    initial = experiment.plant.initial_state
    if initial:
        x0[:len(initial)] = initial
    return LoopModel(matrix, x0)


def run_inputs(experiment: ExperimentConfig, steps: Optional[int] = None) -> NDArray[np.float64]:
    """
    Return v_k = (r_k, d_k, zeta_k) of `experiment` for every step, shape (steps, 3).

    The same values the offline simulator takes: r and d at ``step_time(k, dt)``,
    zeta from the plant's :class:`~dob_servo.core.plant.MeasurementNoise`.
    """
    plant = experiment.plant
    n = plant.steps() if steps is None else int(steps)
    reference = make_profile(experiment.reference)
    disturbance = make_profile(experiment.disturbance)
    times = [step_time(k, plant.sample_time) for k in range(n)]
    noise = PlantSide(replace(plant, encoder_counts_per_rev=0)).noise
    return np.column_stack((np.array([reference(t) for t in times], dtype=float),
                            np.array([disturbance(t) for t in times], dtype=float),
                            noise.samples(n)))


def run_loop_models(models: Sequence[LoopModel], inputs: NDArray[np.float64],
                    progress: Optional[Callable[[int], None]] = None) -> Dict[str, NDArray]:
    """
    Step every model over the same inputs, one time loop for all of them.

    Parameters
    ----------
    models : sequence of LoopModel
        The cases; smaller state vectors are padded with states that stay 0.
    inputs : ndarray, shape (steps, 3)
        v_k of :func:`run_inputs`.
    progress : callable, optional
        ``progress(k)`` about every 1 % of the steps.

    Returns
    -------
    dict
        For each name of :data:`OUTPUT_NAMES` an array of shape (steps, len(models)).

    """
    steps = inputs.shape[0]
    every = max(1, steps // 100)
    if len(models) == 1:
        output = _run_one(models[0], inputs, progress, every)
    else:
        output = _run_many(models, inputs, progress, every)
    return {name: output[:, i, :] for i, name in enumerate(OUTPUT_NAMES)}


def _run_one(model: LoopModel, inputs: NDArray[np.float64],
             progress: Optional[Callable[[int], None]], every: int) -> NDArray[np.float64]:
    n = model.states
    phi, forcing = model.matrix[:n, :n], inputs @ model.matrix[:n, n:].T
    states = np.empty((inputs.shape[0], n))
    x = model.x0.copy()
    for k in range(inputs.shape[0]):
        states[k] = x
        x = phi @ x + forcing[k]
        if progress is not None and k % every == 0:
            progress(k)
    output = states @ model.matrix[n:, :n].T + inputs @ model.matrix[n:, n:].T
    return output[:, :, None]


def _run_many(models: Sequence[LoopModel], inputs: NDArray[np.float64],
              progress: Optional[Callable[[int], None]], every: int) -> NDArray[np.float64]:
    n = max(model.states for model in models)
    inputs_count, outputs_count = len(INPUT_NAMES), len(OUTPUT_NAMES)
    matrix = np.zeros((len(models), n + outputs_count, n + inputs_count))
    state = np.zeros((len(models), n + inputs_count))
    for i, model in enumerate(models):
        m = model.states
        matrix[i, :m, :m] = model.matrix[:m, :m]
        matrix[i, :m, n:] = model.matrix[:m, m:]
        matrix[i, n:, :m] = model.matrix[m:, :m]
        matrix[i, n:, n:] = model.matrix[m:, m:]
        state[i, :m] = model.x0
    output = np.empty((inputs.shape[0], outputs_count, len(models)))
    column = state[:, :, None]
    for k in range(inputs.shape[0]):
        column[:, n:, 0] = inputs[k]
        result = np.matmul(matrix, column)
        column[:, :n] = result[:, :n]
        output[k] = result[:, n:, 0].T
        if progress is not None and k % every == 0:
            progress(k)
    return output
