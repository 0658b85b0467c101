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
Stability of the sampled closed loop, as the controller actually runs it.

With zero set-point, disturbance and noise, and without the command limits
and the (nonlinear) supervisor (``ControllerConfig.linear``),
one step of the loop (plant ZOH, the command delay line, the PID and the DOB
of :class:`~dob_servo.core.controller.ServoController`) is linear in the
loop's state x = (plant, commands in flight, PID, DOB filters)::

    x_k+1 = Phi x_k

Phi is identified column by column: the loop of a
:class:`~dob_servo.core.controller.ServoController` and a
:class:`~dob_servo.core.plant_side.PlantSide` (the offline simulator's
:class:`~dob_servo.core.simulate.ClosedLoop`) is set to each unit state
vector and stepped once. The loop is asymptotically stable iff the spectral
radius max |eig(Phi)| is < 1. This checks the controller's own
discretisation (Tustin DOB, Euler integral, Tustin derivative filter) and the
delay, which the continuous-time analysis of :mod:`dob_servo.core.loops`
cannot: N = 4, r = 2 at tau = 1 ms and 1 kHz is stable in continuous time and
has a spectral radius of 1.054 sampled.

The controller knows only its nominal model Pn, so it checks a model-error
set around it (:func:`check_design_stability`): Pn, Pn x g and Pn / g for the
gain margin g (``dob.check_gain_margin``, default 1.25). A DOB design's
stability hinges on the plant's high-frequency gain (the paper's P is 1.11x Pn
there; N = 4 / r = 2 at 1 ms: 0.99277 with Pn, 1.0543 with P, 1.1398 with
Pn x 1.25), much less on its time constant (the paper's design stays at
0.9926-0.9928 for time constants x0.5..x2), hence a gain set.
"""

import math
from typing import List, Optional

import numpy as np
from numpy.typing import NDArray

from .controller import ServoController
from .errors import ConfigError
from .plant_side import PlantSide
from .settings import ControllerConfig, PlantConfig
from .simulate import ClosedLoop
from .xferfcn import TransferFunction

__all__ = ['check_design_stability', 'check_sampled_stability', 'DEFAULT_GAIN_MARGIN',
           'loop_matrix_radius', 'loop_state', 'model_error_set', 'refuse_unstable',
           'sampled_loop_matrix', 'sampled_loop_spectral_radius', 'set_loop_state',
           'STABILITY_TOLERANCE']

#: A spectral radius above 1 - STABILITY_TOLERANCE counts as >= 1 (a pure integrator
#: left open, e.g. all PID gains 0, is not stable).
STABILITY_TOLERANCE = 1e-9

#: Gain error of the nominal model a design must tolerate (``dob.check_gain_margin``).
DEFAULT_GAIN_MARGIN = 1.25


def _loop(controller: ServoController, delay_steps: int,
          plant: Optional[TransferFunction]) -> ClosedLoop:
    config = controller.config
    model = plant if plant is not None else config.nominal()
    plant_config = PlantConfig(num=tuple(model.num), den=tuple(model.den),
                               sample_time=config.sample_time)
    return ClosedLoop(controller, PlantSide(plant_config, delay_steps))


def loop_state(loop: ClosedLoop) -> NDArray[np.float64]:
    """Return the loop's state x: plant, commands in flight, PID, DOB (module docstring)."""
    side = loop.plant_side
    return np.concatenate((side.plant.state, side.delay.state(), loop.controller.state()))


def set_loop_state(loop: ClosedLoop, x: NDArray[np.float64]) -> None:
    """Set the state of :func:`loop_state` (the plant side's step stays as it is)."""
    side = loop.plant_side
    n_plant = side.plant.state.size
    n_delay = side.delay.delay_steps + 1
    side.plant.reset(x[:n_plant])
    side.delay.set_state(x[n_plant:n_plant + n_delay], side.k)
    loop.controller.set_state(x[n_plant + n_delay:])


def sampled_loop_matrix(config: ControllerConfig, delay_steps: int = 0,
                        plant: Optional[TransferFunction] = None) -> NDArray[np.float64]:
    """
    Return Phi, the one-step state-transition matrix of the sampled loop.

    Parameters
    ----------
    config : ControllerConfig
        The controller, run exactly as ServoController runs it (limits removed).
    delay_steps : int
        Constant command delay (steps).
    plant : TransferFunction, optional
        The plant (rad/V), ZOH-discretised; the nominal model Pn of `config`
        by default.

    Returns
    -------
    ndarray, shape (n, n)
        x_k+1 = Phi x_k for the state (plant, delay line, PID, DOB).

    """
    return _identified(ServoController(config.linear()), delay_steps, plant)


def _identified(controller: ServoController, delay_steps: int,
                plant: Optional[TransferFunction]) -> NDArray[np.float64]:
    """Return Phi of `controller` (linear) with `plant`; every column sets its whole state."""
    loop = _loop(controller, delay_steps, plant)
    n = loop_state(loop).size
    phi = np.empty((n, n))
    for column in range(n):
        unit = np.zeros(n)
        unit[column] = 1.0
        loop.k = loop.plant_side.k = 0
        set_loop_state(loop, unit)
        loop.step()
        phi[:, column] = loop_state(loop)
    return phi


def sampled_loop_spectral_radius(config: ControllerConfig, delay_steps: int = 0,
                                 plant: Optional[TransferFunction] = None) -> float:
    """
    Return max |eig(Phi)| of :func:`sampled_loop_matrix` (same parameters).

    A state that never changes (its row of Phi is the unit row, e.g. the PID
    integral with Ki = 0) is a constant offset, not a mode of the loop; it is
    left out.
    """
    return loop_matrix_radius(sampled_loop_matrix(config, delay_steps, plant))


def loop_matrix_radius(phi: NDArray[np.float64]) -> float:
    """Return max |eig(Phi)| over the states that move (see sampled_loop_spectral_radius)."""
    unit = np.eye(phi.shape[0])
    moving = [j for j in range(phi.shape[0]) if not np.array_equal(phi[j], unit[j])]
    return float(np.max(np.abs(np.linalg.eigvals(phi[np.ix_(moving, moving)])), initial=0.0))


def check_sampled_stability(config: ControllerConfig, delay_steps: int = 0,
                            plant: Optional[TransferFunction] = None) -> float:
    """
    Refuse a design whose sampled loop is not asymptotically stable.

    Parameters are those of :func:`sampled_loop_matrix`.

    Returns
    -------
    float
        The spectral radius (< 1).

    Raises
    ------
    ConfigError
        If the spectral radius is >= 1; the message names it, the design
        (PID gains; DOB N, r, tau, method, input; dt), the plant and the delay.

    """
    return refuse_unstable(sampled_loop_spectral_radius(config, delay_steps, plant), config,
                           delay_steps, plant)


def refuse_unstable(radius: float, config: ControllerConfig, delay_steps: int,
                    plant: Optional[TransferFunction]) -> float:
    """Return `radius`, or raise the ConfigError of check_sampled_stability if it is >= 1."""
    if not radius < 1.0 - STABILITY_TOLERANCE:
        c = config
        dob = (f'DOB N={c.dob_order}, r={c.dob_relative_degree}, tau={c.dob_tau:g} s, '
               f'method {c.dob_method}, input {c.dob_input}' if c.dob_enabled else 'DOB off')
        model = 'the nominal model Pn' if plant is None else f'the {plant.name}'
        raise ConfigError(
            f'unstable sampled loop: spectral radius {radius:.4f} >= 1 with {model}, '
            f'PID {c.kp:g}/{c.ki:g}/{c.kd:g}, {dob}, dt={c.sample_time:g} s, '
            f'command delay {delay_steps} step(s)')
    return radius


def model_error_set(nominal: TransferFunction, gain_margin: float) -> List[TransferFunction]:
    """
    Return the plants a design is checked against: Pn, Pn x g, Pn / g.

    Parameters
    ----------
    nominal : TransferFunction
        Pn(s) (rad/V).
    gain_margin : float
        g >= 1; 1 gives Pn alone.

    Raises
    ------
    ConfigError
        If `gain_margin` is not a finite number >= 1.

    """
    if not (isinstance(gain_margin, (int, float)) and 1.0 <= gain_margin < math.inf):
        raise ConfigError(f'dob.check_gain_margin must be a finite number >= 1, got '
                          f'{gain_margin!r}')
    plants = [TransferFunction(nominal.num, nominal.den, name='nominal model Pn')]
    if gain_margin > 1.0:
        for factor, text in ((gain_margin, f'x {gain_margin:g}'),
                             (1.0 / gain_margin, f'/ {gain_margin:g}')):
            plants.append(TransferFunction(np.asarray(nominal.num) * factor, nominal.den,
                                           name=f'nominal model Pn {text}'))
    return plants


def check_design_stability(config: ControllerConfig, delay_steps: int = 0,
                           gain_margin: float = DEFAULT_GAIN_MARGIN) -> float:
    """
    Refuse a design that is not stable for every plant of the model-error set.

    The controller's check: :func:`check_sampled_stability` for each plant of
    :func:`model_error_set` (Pn, Pn x g, Pn / g) at `delay_steps`. The node
    runs it at start-up and for every runtime change (off its executor thread:
    ``bench/bench_stability_check.py`` measures its time).

    Returns
    -------
    float
        The largest spectral radius of the set (< 1).

    Raises
    ------
    ConfigError
        For the first plant whose loop has a spectral radius >= 1; the message
        names the radius, that plant (e.g. ``Pn x 1.25``) and the delay.

    """
    config = config.validate()
    plants = model_error_set(config.nominal(), gain_margin)
    # One controller for the set: each column of Phi sets its whole state (built once, as
    # the DOB's discretisation is most of the check's time).
    controller = ServoController(config.linear())
    return max(refuse_unstable(loop_matrix_radius(_identified(controller, delay_steps, plant)),
                               config, delay_steps, plant) for plant in plants)
