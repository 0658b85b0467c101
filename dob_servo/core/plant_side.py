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
The plant side of one loop step: command delay, amplifier clip, plant, noise, watchdog.

One object that the offline simulator (:class:`~dob_servo.core.simulate.ClosedLoop`),
the stability check and the plant node (lockstep and realtime) step, so the
plant's step is written once. At step k (t_k = k dt):

1. :meth:`PlantSide.measure` gives y_k = plant position + zeta_k, the velocity and
   the input applied over the last step (the servo amplifier's report);
2. :meth:`PlantSide.step` takes the command u_k: zeroed by the watchdog when none
   has come or the last one is older than ``command_timeout``; sent through the
   :class:`~dob_servo.core.delay.CommandDelay` line (the newest command that has
   arrived); clipped to ``input_limit``
   (:func:`~dob_servo.core.plausibility.saturate`); then the plant advances over
   [t_k, t_k+1] with the clipped input + d_k held.
"""

import math
from typing import Dict, NamedTuple, Optional

from .delay import CommandDelay
from .plant import MeasurementNoise, Plant
from .plausibility import saturate
from .settings import PlantConfig

__all__ = ['AppliedInput', 'PlantSample', 'PlantSide']


class PlantSample(NamedTuple):
    """
    What the plant shows at the current step, before it advances.

    Attributes
    ----------
    y_true : float
        Position (rad), noise-free.
    y : float
        Measured position y_true + zeta_k (rad).
    velocity : float
        dy/dt with the last input (rad/s).
    applied : float
        The input applied over the last step, clipped (V): the amplifier's report.

    """

    y_true: float
    y: float
    velocity: float
    applied: float


class AppliedInput(NamedTuple):
    """
    The input one step applied.

    Attributes
    ----------
    applied : float
        The command after the watchdog, the delay line and the clip (V).
    disturbance : float
        The input disturbance d_k (V); the plant got applied + disturbance.
    stamp : object or None
        The stamp given with the command applied; None if none (0 V: before the
        first arrival, or zeroed by the watchdog).
    saturated : bool
        The clip changed the command.

    """

    applied: float
    disturbance: float
    stamp: Optional[object]
    saturated: bool


class PlantSide:
    """
    The plant of one run, stepped one sample at a time with its delay, clip and watchdog.

    Parameters
    ----------
    config : PlantConfig
        Plant model, sample time, sub-steps, initial state, noise, ``input_limit``.
    delay_steps : int
        Constant command delay D (steps).
    random_delay : int
        If > 0, a further seeded random delay of 0..random_delay steps per command.
    delay_seed : int
        Seed of the random delay.
    command_timeout : float
        Watchdog (s): a command older than this is zeroed (realtime); inf for none.

    Attributes
    ----------
    k : int
        The current step.
    saturated_steps, watchdog_steps, steps_without_command : int
        Steps whose command the clip changed, the watchdog zeroed, and steps
        before the first command (0 V).
    first_watchdog_step : int or None
        The first step whose command the watchdog zeroed.

    """

    def __init__(self, config: PlantConfig, delay_steps: int = 0, random_delay: int = 0,
                 delay_seed: int = 0, command_timeout: float = math.inf) -> None:
        self.config = config
        self.dt = config.sample_time
        self.plant = Plant(config.model(), self.dt, config.substeps,
                           config.initial_state or None)
        self.noise = MeasurementNoise(config.noise_stddev, config.noise_seed,
                                      config.encoder_counts_per_rev)
        self.delay = CommandDelay(delay_steps, random_delay, delay_seed)
        self.input_limit = config.input_limit
        self.command_timeout = float(command_timeout)
        self.k = 0
        self.saturated_steps = 0
        self.watchdog_steps = 0
        self.first_watchdog_step: Optional[int] = None
        self.steps_without_command = 0
        # The stamps of the commands in the delay line, by step (oldest kept: _first_stamp).
        self._stamps: Dict[int, Optional[object]] = {}
        self._first_stamp = 0

    def applied(self) -> float:
        """Return the input applied over the last step (V): delayed, clipped (the report)."""
        return saturate(self.delay.last_applied, self.input_limit)

    def measure(self) -> PlantSample:
        """Return the plant's sample at the current step k (before it advances)."""
        y_true = self.plant.position()
        return PlantSample(y_true, self.noise.measure(y_true, self.k), self.plant.velocity(),
                           self.applied())

    def step(self, command: Optional[float], disturbance: float,
             stamp: Optional[object] = None, silent_for: float = 0.0) -> AppliedInput:
        """
        Apply step k: the command through watchdog, delay and clip, plus `disturbance`.

        Parameters
        ----------
        command : float or None
            The controller's command u_k (V); None if none has come yet (0 V).
        disturbance : float
            The input disturbance d_k (V), added after the clip.
        stamp : object, optional
            The command's stamp, handed back in :attr:`AppliedInput.stamp` on the
            step that applies it.
        silent_for : float
            Time since the command was received (s), for the watchdog.

        Returns
        -------
        AppliedInput

        Raises
        ------
        ConfigError
            If the plant's input is not finite (the plant is left unchanged).

        """
        k = self.k
        if command is None:
            self.steps_without_command += 1
            command, stamp = 0.0, None
        elif silent_for > self.command_timeout:
            self.watchdog_steps += 1
            if self.first_watchdog_step is None:
                self.first_watchdog_step = k
            command, stamp = 0.0, None
        self._stamps[k] = stamp
        delayed = self.delay.apply(k, command)
        applied = saturate(delayed, self.input_limit)
        saturated = applied != delayed
        if saturated:
            self.saturated_steps += 1
        self.plant.step(applied + disturbance)
        source = self.delay.last_applied_step
        applied_stamp = self._stamps.get(source) if source >= 0 else None
        # Commands never go back in time: the stamps before the one applied are not needed.
        while self._first_stamp < source:
            self._stamps.pop(self._first_stamp, None)
            self._first_stamp += 1
        self.k = k + 1
        return AppliedInput(applied, disturbance, applied_stamp, saturated)
