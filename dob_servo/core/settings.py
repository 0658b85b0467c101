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
The settings of a run as plain data: the controller's, the plant's and an experiment's.

Data only: these classes validate themselves and build their models (Q(s),
Pn(s), P(s)) but run nothing; the loop objects (controller, plant side,
simulator, stability check) take them.
"""

from dataclasses import dataclass, field, fields, replace
import math
from typing import Any, Dict, Tuple

from .checks import finite_number
from .dob import DOB_INPUTS
from .errors import ConfigError
from .lti import DISCRETISATION_METHODS
from .paper import (PAPER_DURATION, PAPER_KD, PAPER_KI, PAPER_KP, PAPER_NOMINAL_DEN,
                    PAPER_NOMINAL_NUM, PAPER_ORDER, PAPER_PLANT_DEN, PAPER_PLANT_NUM,
                    PAPER_RELATIVE_DEGREE, PAPER_SAMPLE_TIME, PAPER_TAU,
                    SERVO_DERIVATIVE_FILTER_TIME)
from .param_tables import config_values, PLANT_PARAMETERS
from .pid import AntiWindup, PidGains
from .plant import MeasurementNoise
from .qfilter import check_realizable, umeno_hori
from .supervisor import SupervisorLimits
from .xferfcn import TransferFunction

__all__ = ['ControllerConfig', 'ExperimentConfig', 'Params', 'PlantConfig']

#: Parameters of one node, flattened to dotted names.
Params = Dict[str, Any]


@dataclass(frozen=True)
class ControllerConfig:
    """
    Every setting of the servo controller (defaults: the paper's design).

    Attributes
    ----------
    kp, ki, kd : float
        PID gains (V/rad, V/(rad s), V s/rad); the paper's C(s) = 10 + 40/s + 0.2 s.
    derivative_filter_time : float
        Tf (s) of the derivative filter; 0.1 ms changes the paper's step peak by 0.1 %.
    derivative_on : {'error', 'measurement'}
    u_min, u_max : float
        Command limits (V); unlimited by default, as in the paper's simulation.
    anti_windup : str
        ``none``, ``back_calculation`` or ``conditional_integration``.
    tracking_time : float
        Tt (s) for back-calculation, 0 = automatic.
    dob_enabled : bool
        Subtract the disturbance estimate from the PID output.
    dob_tau : float
        Q filter time constant tau (s).
    dob_order, dob_relative_degree : int
        N and r of the Umeno-Hori filter, eq. (5); r must be >= Pn's relative degree.
    dob_method : str
        Discretisation of the DOB filters (``tustin``, ``zoh``, ``foh``).
    nominal_num, nominal_den : tuple of float
        Pn(s) coefficients, descending powers of s.
    sample_time : float
        Control step dt (s).
    dob_input : {'commanded', 'applied'}
        What the DOB's Q path sees: the controller's own command (the paper's
        structure) or the input applied to the plant over the last step (the
        delay-tolerant structure of :mod:`dob_servo.core.dob`).
    dob_prediction_steps : float
        Horizon (steps) over which the ``applied`` DOB extrapolates its
        estimate: the expected command delay; 0 with ``commanded``.
    supervisor_enabled, supervisor_delta_limit, supervisor_delta_step_floor, \
    supervisor_window, supervisor_growth_ratio, supervisor_growth_windows, \
    supervisor_command_limit, supervisor_error_floor
        The fields of :class:`~dob_servo.core.supervisor.SupervisorLimits`
        (V, V per step, steps, -, windows, V, rad).

    """

    kp: float = PAPER_KP
    ki: float = PAPER_KI
    kd: float = PAPER_KD
    derivative_filter_time: float = SERVO_DERIVATIVE_FILTER_TIME
    derivative_on: str = 'error'
    u_min: float = -math.inf
    u_max: float = math.inf
    anti_windup: str = 'none'
    tracking_time: float = 0.0
    dob_enabled: bool = True
    dob_tau: float = PAPER_TAU
    dob_order: int = PAPER_ORDER
    dob_relative_degree: int = PAPER_RELATIVE_DEGREE
    dob_method: str = 'tustin'
    nominal_num: Tuple[float, ...] = field(default=PAPER_NOMINAL_NUM)
    nominal_den: Tuple[float, ...] = field(default=PAPER_NOMINAL_DEN)
    sample_time: float = PAPER_SAMPLE_TIME
    dob_input: str = 'commanded'
    dob_prediction_steps: float = 0.0
    supervisor_enabled: bool = SupervisorLimits.enabled
    supervisor_delta_limit: float = SupervisorLimits.delta_limit
    supervisor_delta_step_floor: float = SupervisorLimits.delta_step_floor
    supervisor_window: int = SupervisorLimits.window
    supervisor_growth_ratio: float = SupervisorLimits.growth_ratio
    supervisor_growth_windows: int = SupervisorLimits.growth_windows
    supervisor_command_limit: float = SupervisorLimits.command_limit
    supervisor_error_floor: float = SupervisorLimits.error_floor

    def supervisor_limits(self) -> SupervisorLimits:
        """Return the supervisor's bounds (not validated)."""
        return SupervisorLimits(
            self.supervisor_enabled, self.supervisor_delta_limit,
            self.supervisor_delta_step_floor, self.supervisor_window,
            self.supervisor_growth_ratio, self.supervisor_growth_windows,
            self.supervisor_command_limit, self.supervisor_error_floor)

    def gains(self) -> PidGains:
        """Build the validated PID gains."""
        return PidGains(self.kp, self.ki, self.kd, self.derivative_filter_time)

    def nominal(self) -> TransferFunction:
        """Return Pn(s) (built once by ``validate``, then reused)."""
        cached = self.__dict__.get('_models')
        if cached is not None:
            return cached[1]
        return TransferFunction(self.nominal_num, self.nominal_den, name='nominal model Pn')

    def q_filter(self) -> TransferFunction:
        """Return Q(s) of eq. (5) (built once by ``validate``, then reused)."""
        cached = self.__dict__.get('_models')
        if cached is not None:
            return cached[0]
        return umeno_hori(self.dob_order, self.dob_relative_degree, self.dob_tau)

    def validate(self) -> 'ControllerConfig':
        """
        Check every rule, including the ones that tie settings together.

        Runs once per object: a validated config keeps its Q(s) and Pn(s)
        (the config is frozen), and validating it again returns at once.

        Raises
        ------
        ConfigError
            With a message naming the offending values.

        """
        if '_models' in self.__dict__:
            return self
        self.gains()
        for name in ('sample_time', 'u_min', 'u_max', 'tracking_time', 'dob_order',
                     'dob_relative_degree'):
            value = getattr(self, name)
            try:
                number = None if isinstance(value, (bool, str)) else float(value)
            except (TypeError, ValueError):
                number = None
            if number is None or (name.startswith('dob_') and not math.isfinite(number)):
                raise ConfigError(f'{name} must be a number, got {value!r}')
        if self.dob_enabled not in (True, False):
            raise ConfigError(f'dob_enabled must be true or false, got {self.dob_enabled!r}')
        if not (self.sample_time > 0.0 and math.isfinite(self.sample_time)):
            raise ConfigError(f'sample_time must be positive and finite, got {self.sample_time}')
        if math.isnan(self.u_min) or math.isnan(self.u_max) or not self.u_min < self.u_max:
            raise ConfigError(
                f'u_min must be < u_max, got u_min={self.u_min}, u_max={self.u_max}')
        if self.u_min > 0.0 or self.u_max < 0.0:
            # Every command would push one way: the axis runs away and cannot be held.
            raise ConfigError(
                f'the command range [u_min, u_max] must contain 0 V, got u_min={self.u_min}, '
                f'u_max={self.u_max}: no command could hold the axis, it would run away')
        AntiWindup.parse(self.anti_windup)
        if self.derivative_on not in ('error', 'measurement'):
            raise ConfigError(
                f"derivative_on must be 'error' or 'measurement', got {self.derivative_on!r}")
        if self.dob_method not in DISCRETISATION_METHODS:
            raise ConfigError(
                f'dob.method must be one of {DISCRETISATION_METHODS}, got {self.dob_method!r}')
        if not (self.tracking_time >= 0.0 and math.isfinite(self.tracking_time)):
            raise ConfigError(f'tracking_time must be >= 0 and finite, got {self.tracking_time}')
        if self.dob_input not in DOB_INPUTS:
            raise ConfigError(f'dob.input must be one of {DOB_INPUTS}, got {self.dob_input!r}')
        prediction = finite_number('dob_prediction_steps', self.dob_prediction_steps, 0.0)
        if prediction and self.dob_input != 'applied':
            raise ConfigError(
                f"dob_prediction_steps needs dob.input 'applied', got {prediction} with "
                f'{self.dob_input!r}')
        self.supervisor_limits().validate()
        q, nominal = self.q_filter(), self.nominal()
        check_realizable(q, nominal)
        # Not a dataclass field: left out of ==, repr and replace() (a copy validates anew).
        object.__setattr__(self, '_models', (q, nominal))
        return self

    def linear(self) -> 'ControllerConfig':
        """
        Return a validated copy whose loop is linear: no command limits, no supervisor.

        u_min, u_max = -inf, +inf and the supervisor off; the same Q and Pn.
        """
        unlimited = replace(self.validate(), u_min=-math.inf, u_max=math.inf,
                            supervisor_enabled=False)
        # Only the limits differ, and +-inf are valid limits: keep the built models.
        object.__setattr__(unlimited, '_models', self.__dict__['_models'])
        return unlimited

    def with_changes(self, **changes: Any) -> 'ControllerConfig':
        """Return a validated copy with `changes` applied."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ConfigError(f'unknown controller setting(s): {sorted(unknown)}')
        return replace(self, **changes).validate()


@dataclass(frozen=True)
class PlantConfig:
    """
    Settings of the simulated plant.

    Attributes
    ----------
    num, den : tuple of float
        P(s) coefficients (rad/V), descending powers of s.
    sample_time : float
        Step dt (s).
    substeps : int
    initial_state : tuple of float
        Empty for zeros.
    noise_stddev : float
        Measurement noise zeta (rad), 0 for none.
    noise_seed : int
    encoder_counts_per_rev : int
        The position is quantised to 2 pi / this (rad) after the noise; 0 for none
        (:class:`~dob_servo.core.plant.MeasurementNoise`).
    duration : float
        Run length (s); 0 = no end.
    input_limit : float
        The amplifier's output limit (V): the command is clipped to it
        (:func:`~dob_servo.core.plausibility.saturate`); inf for none.
    command_plausible_limit : float
        Commands with a larger ``|u|`` (V) are rejected by the plant node;
        > 0 and >= a finite `input_limit`.

    """

    num: Tuple[float, ...] = PAPER_PLANT_NUM
    den: Tuple[float, ...] = PAPER_PLANT_DEN
    sample_time: float = PAPER_SAMPLE_TIME
    substeps: int = 1
    initial_state: Tuple[float, ...] = ()
    noise_stddev: float = 0.0
    noise_seed: int = 0
    encoder_counts_per_rev: int = 0
    duration: float = PAPER_DURATION
    input_limit: float = math.inf
    command_plausible_limit: float = 1e4

    def model(self) -> TransferFunction:
        """Return P(s)."""
        return TransferFunction(self.num, self.den, name='plant model P')

    def steps(self) -> int:
        """Return the number of steps of the run."""
        return int(round(self.duration / self.sample_time))

    def validate(self) -> 'PlantConfig':
        """
        Check the model, the sensor and the run length.

        Raises
        ------
        ConfigError
            With the offending value.

        """
        self.model()
        MeasurementNoise(self.noise_stddev, self.noise_seed, self.encoder_counts_per_rev)
        if not (self.duration >= 0.0 and math.isfinite(self.duration)):
            raise ConfigError(f'plant duration must be >= 0 and finite, got {self.duration}')
        if not self.input_limit > 0.0:
            raise ConfigError(f'plant input_limit must be > 0 V, got {self.input_limit}')
        if not self.command_plausible_limit > 0.0 or (
                math.isfinite(self.input_limit)
                and not self.command_plausible_limit >= self.input_limit):
            raise ConfigError(
                f'plant command_plausible_limit ({self.command_plausible_limit} V) must be >= '
                f'a finite input_limit ({self.input_limit} V) and > 0: a command the amplifier '
                'can apply is plausible')
        return self

    @classmethod
    def from_params(cls, params: Params) -> 'PlantConfig':
        """Build a validated config from plant node parameters (missing ones: defaults)."""
        values = config_values(PLANT_PARAMETERS, params)
        scalars = {'sample_time': float, 'substeps': int, 'noise_stddev': float,
                   'noise_seed': int, 'encoder_counts_per_rev': int, 'duration': float,
                   'input_limit': float, 'command_plausible_limit': float}
        for name, kind in scalars.items():
            if name in values:
                values[name] = kind(values[name])
        if 'initial_state' in values:
            values['initial_state'] = tuple(float(v) for v in values['initial_state'])
        return cls(**values).validate()


@dataclass(frozen=True)
class ExperimentConfig:
    """
    One run: the plant, the controller, the two signal sources and the command delay.

    Attributes
    ----------
    delay_steps : int
        Constant command delay (steps) between controller and plant
        (:class:`~dob_servo.core.delay.CommandDelay`); from params files, the
        plant's ``command_delay``.
    random_delay : int
        If > 0, each command is delayed by a further 0..random_delay steps,
        drawn with `delay_seed`.
    delay_seed : int

    """

    name: str = 'custom'
    plant: PlantConfig = field(default_factory=PlantConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: Params = field(default_factory=lambda: {'profile': 'none'})
    disturbance: Params = field(default_factory=lambda: {'profile': 'none'})
    delay_steps: int = 0
    random_delay: int = 0
    delay_seed: int = 0
