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
The parameter tables of the nodes: every parameter written once (no rclpy here).

Each node declares its parameters from its table
(``dob_servo.runtime.declare_params.declare_parameters``), the params-file mapping of
the offline simulator reads the same table (``dob_servo.core.config``), and
``--help`` and ``docs/PARAMETERS.md`` print it (``dob-servo params``).
"""

from dataclasses import dataclass
import math
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from .diagnostics import HealthThresholds
from .errors import ConfigError
from .paper import (PAPER_DURATION, PAPER_KD, PAPER_KI, PAPER_KP, PAPER_NOMINAL_DEN,
                    PAPER_NOMINAL_NUM, PAPER_ORDER, PAPER_PLANT_DEN, PAPER_PLANT_NUM,
                    PAPER_RELATIVE_DEGREE, PAPER_SAMPLE_TIME, PAPER_TAU,
                    SERVO_DERIVATIVE_FILTER_TIME)
from .signals import PROFILE_KINDS

__all__ = ['BUILTIN_PARAMETERS', 'canonical_params', 'COMMAND_INTERFACES',
           'CONTROL_TOOLBOX_NAMES', 'CONTROLLER_ALIASES', 'CONTROLLER_PARAMETERS', 'config_values',
           'DIAGNOSTICS_PARAMETERS', 'diagnostics_thresholds', 'MAX_SOURCE_BURST_STEPS',
           'mirror_aliases', 'NODE_PARAMETERS', 'Parameter', 'parameter_help',
           'parameters_markdown', 'PLANT_PARAMETERS', 'PLAYER_PARAMETERS', 'RECORDER_PARAMETERS',
           'RUN_MODES', 'SOURCE_PARAMETERS', 'table_names', 'type_words', 'unknown_parameters',
           'value_type_name', 'wrong_types']

#: Most steps a signal source publishes at once: its largest look-ahead, and the
#: longest jump of the clock or of the joint states' stamps it catches up with
#: (a longer one starts it over from there).
MAX_SOURCE_BURST_STEPS = 1000

#: Parameters every rclpy node has (not in the tables, never unknown).
BUILTIN_PARAMETERS = ('use_sim_time', 'start_type_description_service')


@dataclass(frozen=True)
class Parameter:
    """
    One node parameter: its declaration, its documentation and its core field.

    Attributes
    ----------
    name : str
        ROS name (dotted for nested params-file keys, e.g. ``dob.tau``).
    default : bool, int, float, str or list
        Default value; its Python type is the parameter's type.
    description : str
        One line of help.
    unit : str
        Unit of the value ('' for none).
    minimum, maximum : float or int, optional
        Inclusive range enforced by ROS (None: open side).
    choices : tuple of str
        Allowed values of an enum-like string ('' tuple: any).
    read_only : bool
        Settable at start-up only.
    field : str
        Field of the core config this parameter sets ('' for none).
    alias_of : str
        The parameter this one is another name of ('' for none): setting either sets
        both (:data:`CONTROL_TOOLBOX_NAMES`).

    """

    name: str
    default: Any
    description: str
    unit: str = ''
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    choices: Tuple[str, ...] = ()
    read_only: bool = False
    field: str = ''
    alias_of: str = ''

    @property
    def type_name(self) -> str:
        """Return the ROS type: bool, int, float, str, or one of those with ``[]``."""
        value = self.default
        if isinstance(value, (list, tuple)):
            return type(value[0]).__name__ + '[]'
        return type(value).__name__

    def range_text(self) -> str:
        """Return the range or the choices as text ('' for none)."""
        if self.choices:
            return ' | '.join(self.choices)
        if self.minimum is None and self.maximum is None:
            return ''
        if self.maximum is None:
            return f'>= {self.minimum}'
        if self.minimum is None:
            return f'<= {self.maximum}'
        return f'{self.minimum} .. {self.maximum}'

    def default_text(self) -> str:
        """Return the default as a params-file would write it."""
        value = self.default
        if isinstance(value, bool):
            return 'true' if value else 'false'
        if isinstance(value, str):
            return repr(value)
        if isinstance(value, list):
            return '[' + ', '.join(repr(v) if isinstance(v, str) else str(v) for v in value) + ']'
        return str(value)

    def type_error(self, value: Any) -> Optional[str]:
        """
        Return why `value` cannot be this parameter's value: its name, the type got, the wanted.

        As ROS types it: an integer is not a double (``10``, not ``10.0``). None if it fits.
        """
        got = value_type_name(value)
        if got == self.type_name:
            return None
        return (f'{self.name} has the wrong type: got {type_words(got)} ({value!r}), wants '
                f'{type_words(self.type_name)}'
                + (f' (write {float(value)!r})' if got == 'int' and self.type_name == 'float'
                   else ''))

    def coerce(self, value: Any) -> Any:
        """Return a params value as the core config stores it (a list becomes a tuple)."""
        if self.type_name == 'float[]':
            return tuple(float(v) for v in value)
        if self.type_name.endswith('[]'):
            return tuple(value)
        return value


#: How the type errors name the parameter types.
_TYPE_WORDS = {'bool': ('a bool', 'bools'), 'int': ('an integer', 'integers'),
               'float': ('a double', 'doubles'), 'str': ('a string', 'strings'),
               'NoneType': ('nothing', 'nothings')}


def value_type_name(value: Any) -> str:
    """Return the ROS type of a params value as ``Parameter.type_name`` writes it."""
    if isinstance(value, (list, tuple)):
        kinds = {type(item).__name__ for item in value}
        if len(kinds) == 1:
            return kinds.pop() + '[]'
        return 'mixed[]' if kinds else 'empty[]'
    return type(value).__name__


def type_words(type_name: str) -> str:
    """Return a type name (``float``, ``int[]``...) in words: 'a double', 'a list of integers'."""
    if type_name.endswith('[]'):
        item = type_name[:-2]
        if item in _TYPE_WORDS:
            return f'a list of {_TYPE_WORDS[item][1]}'
        return {'mixed': 'a list of mixed types', 'empty': 'an empty list'}.get(item, type_name)
    return _TYPE_WORDS.get(type_name, (f'a {type_name}',))[0]


def _p(name: str, default: Any, description: str, unit: str = '', minimum: Any = None,
       maximum: Any = None, choices: Sequence[str] = (), read_only: bool = False,
       field: str = '') -> Parameter:
    return Parameter(name, default, description, unit, minimum, maximum, tuple(choices),
                     read_only, field)


_THRESHOLDS = HealthThresholds()


def _threshold(quantity: str, what: str, unit: str, maximum: Optional[float]) -> Tuple[
        Parameter, Parameter]:
    return tuple(  # type: ignore[return-value]
        _p(f'diagnostics.{quantity}.{level}', getattr(_THRESHOLDS, f'{quantity}_{level}'),
           f'/diagnostics: {level.upper()} when {what} exceeds this (warn < error)', unit, 0.0,
           maximum)
        for level in ('warn', 'error'))


#: The /diagnostics settings of the plant and of the controller (``core.diagnostics``).
DIAGNOSTICS_PARAMETERS = (
    _p('diagnostics.period', 1.0, 'publish the loop health on /diagnostics every this long '
       '(diagnostic_updater: 1 s)', 's', 0.1, 60.0, read_only=True),
    *_threshold('period_error', 'realtime, |measured period - target| / target', '%', None),
    *_threshold('missed_periods', 'realtime, the missed periods (the plant: missed deadlines; '
                'the controller: skipped joint states), share of the run', '%', 100.0),
    *_threshold('command_age', "realtime, the plant's command age p99 (the commanded DOB "
                'tolerates 1, the other designs 3)', 'periods', None),
    *_threshold('watchdog', "the plant's watchdog zeroings, share of the steps (a run fault "
                'above 1 %)', '%', 100.0),
)


def diagnostics_thresholds(params: Mapping[str, Any]) -> HealthThresholds:
    """Return the thresholds of ``diagnostics.*`` parameters (ConfigError: warn >= error)."""
    return HealthThresholds.from_params(params)


_RO = True
#: What a command is on /servo/command: this package's JointState, or ros2_control's
#: forward-command array.
COMMAND_INTERFACES = ('joint_state', 'float64_multi_array')
#: The run modes of the plant, and of the controller that follows it.
RUN_MODES = ('lockstep', 'realtime')
_MAX_INT32 = 2**31 - 1

#: Parameters of the plant node (``PlantConfig`` fields where ``field`` is set).
PLANT_PARAMETERS = (
    _p('joint', 'servo', "the simulated joint's name in /joint_states and in the commands",
       read_only=_RO),
    _p('extra_joints', [''], 'names of more joints /joint_states reports, at rest (position, '
       "velocity and effort 0), as a joint_state_broadcaster of a robot does ([''] = none)",
       read_only=_RO),
    _p('command_interface', 'joint_state', 'the command it reads on /servo/command: a '
       'sensor_msgs/JointState (effort of `joint`), or a std_msgs/Float64MultiArray of one '
       'element, as an effort_controllers/JointGroupEffortController of this one joint takes '
       '(no stamp: command_t is NaN)', choices=COMMAND_INTERFACES, read_only=_RO),
    _p('model.num', list(PAPER_PLANT_NUM),
       'numerator of the actual plant P(s), descending powers of s', 'rad/V', read_only=_RO,
       field='num'),
    _p('model.den', list(PAPER_PLANT_DEN), 'denominator of P(s), descending powers of s',
       read_only=_RO, field='den'),
    _p('sample_time', PAPER_SAMPLE_TIME, 'step dt', 's', 1e-6, 1.0, read_only=_RO,
       field='sample_time'),
    _p('substeps', 1, 'exact ZOH sub-steps per step', '', 1, 1000, read_only=_RO,
       field='substeps'),
    _p('initial_state', [0.0], 'initial state of the tf2ss realisation ([0.0] or [] = zeros)',
       read_only=_RO, field='initial_state'),
    _p('noise.stddev', 0.0, 'measurement noise standard deviation', 'rad', 0.0, None,
       read_only=_RO, field='noise_stddev'),
    _p('noise.seed', 0, 'measurement noise seed', '', 0, _MAX_INT32, read_only=_RO,
       field='noise_seed'),
    _p('encoder.counts_per_rev', 0, 'encoder resolution: the measured position (noise '
       'included) is rounded to the nearest count of 2 pi / counts_per_rev (4096: 1.534 mrad; '
       '0 = no quantisation)', 'counts/rev', 0, _MAX_INT32, read_only=_RO,
       field='encoder_counts_per_rev'),
    _p('mode', 'lockstep', 'run mode: stepped by the controller, or on wall time',
       choices=RUN_MODES, read_only=_RO),
    _p('duration', PAPER_DURATION, 'run length, then the node exits (0 = no end)', 's', 0.0,
       None, read_only=_RO, field='duration'),
    _p('input_limit', math.inf, "the amplifier's output limit, > 0: the command is clipped to "
       '[-input_limit, input_limit], and the clipped value is applied and reported (inf: none; '
       "the paper's runs need up to 386 V, the derivative kick of the step)", 'V',
       read_only=_RO, field='input_limit'),
    _p('command_plausible_limit', 1e4, 'a command with |u| beyond this is rejected (not '
       'applied, counted as command_implausible); > 0, >= a finite input_limit', 'V',
       read_only=_RO, field='command_plausible_limit'),
    _p('command_timeout', 0.05, 'realtime: zero the command after this long without one', 's',
       0.0, None),
    _p('peer_timeout', 10.0, 'lockstep: stop with an error after this long without a reply',
       's', 0.01, None),
    _p('start_timeout', 30.0, 'stop with an error if the peers have not appeared after this '
       'long', 's', 0.1, None),
    _p('wait_for_subscribers', 1, 'start once /joint_states has this many matched subscribers',
       '', 0, 100, read_only=_RO),
    _p('wait_for_clock_subscribers', 0, 'start once /clock has this many matched subscribers',
       '', 0, 100, read_only=_RO),
    _p('wait_for_state_subscribers', 0,
       'start once /servo/plant_state has this many matched subscribers', '', 0, 100,
       read_only=_RO),
    _p('wait_for_output_subscribers', 0,
       'composed servo: start once every output of its other nodes has this many matched '
       'DDS subscribers (a realtime writer is volatile: a recorder matched late loses the '
       'first samples)', '', 0, 100, read_only=_RO),
    _p('wait_for_disturbance', True,
       'lockstep: wait for the disturbance of every step (false: d = 0 if none)',
       read_only=_RO),
    _p('clock_every', 1, "publish /clock every this many steps (a source's lookahead_steps "
       'must be at least this)', 'steps', 1, 1000, read_only=_RO),
    _p('cpu_latency_us', -1, 'hold this CPU wake-up latency bound (Linux PM QoS '
       '/dev/cpu_dma_latency) while the node runs; 0 = CPUs poll when idle, as cyclictest '
       'does; -1 = no request', 'us', -1, 1_000_000, read_only=_RO),
    _p('lock_memory', False, 'realtime: lock the pages of the process in RAM (mlockall) from '
       'the start of the run, so that no step waits for a page fault; needs root or '
       'RLIMIT_MEMLOCK', read_only=_RO),
    _p('realtime_cpu', -1, 'realtime: pin every thread of the plant to this CPU from the start '
       'of the run (-1 = any CPU); skipped with a warning if the CPU is not available', '', -1,
       4095, read_only=_RO),
    _p('stats_file', '', 'write timing statistics (JSON) here at the end', read_only=_RO),
    _p('command_delay', 0, 'lockstep: apply each command this many steps late (as '
       '`dob-servo simulate --delay`; the same core CommandDelay)', 'steps', 0, 1000,
       read_only=_RO),
    _p('foxglove_port', 0, 'live view: serve the servo topics on this TCP port over the '
       'Foxglove WebSocket protocol (foxglove-sdk; a thread of its own, off the realtime '
       'path; 0 = off)', '', 0, 65535, read_only=_RO),
    _p('foxglove_host', '127.0.0.1', 'live view: the address foxglove_port listens on '
       '(0.0.0.0: every interface)', read_only=_RO),
) + DIAGNOSTICS_PARAMETERS

#: Parameters of the controller node (``ControllerConfig`` fields where ``field`` is set).
CONTROLLER_PARAMETERS: Tuple[Parameter, ...] = (
    _p('joint', 'servo', 'the joint to control, taken by name from /joint_states, which may '
       "carry other joints ('' = the message must have exactly one joint, of any name); the "
       'command names it', read_only=_RO),
    _p('command_interface', 'joint_state', 'the command it publishes on /servo/command: a '
       'sensor_msgs/JointState (effort, stamped like the joint state it answers), or a '
       'std_msgs/Float64MultiArray of one element for an '
       'effort_controllers/JointGroupEffortController of this one joint (remap '
       '/servo/command to /<controller>/commands with -r)', choices=COMMAND_INTERFACES,
       read_only=_RO),
    _p('reference', 0.0, 'the set-point held while no reference node publishes (realtime '
       'against hardware)', 'rad'),
    _p('mode', 'lockstep', "the plant's run mode: lockstep answers every joint state in order; "
       'realtime answers the newest one (those it could not answer in time are skipped and '
       'counted) and never waits for a reference', choices=RUN_MODES, read_only=_RO),
    _p('wait_for_reference', True,
       'lockstep: wait for the reference stamped like each joint state (false: use the '
       'latest); realtime never waits'),
    _p('realtime_priority', 0, 'SCHED_FIFO priority of the executor thread from the first '
       'joint state on, when permitted (0: ordinary scheduling); for a realtime plant', '', 0,
       99, read_only=_RO),
    _p('position_plausible_limit', 1e3, 'a joint state or reference with |position| beyond '
       'this is rejected (counted as joint_state_implausible / reference_implausible)', 'rad',
       1e-9, 1e300, read_only=_RO),
    _p('kp', PAPER_KP, 'proportional gain', 'V/rad', 0.0, None, field='kp'),
    _p('ki', PAPER_KI, 'integral gain', 'V/(rad s)', 0.0, None, field='ki'),
    _p('kd', PAPER_KD, 'derivative gain', 'V s/rad', 0.0, None, field='kd'),
    _p('derivative_filter_time', SERVO_DERIVATIVE_FILTER_TIME,
       'time constant Tf of the derivative low-pass (0 = none)', 's', 0.0, 10.0,
       field='derivative_filter_time'),
    _p('derivative_on', 'error', 'differentiate the error or the measurement',
       choices=('error', 'measurement'), field='derivative_on'),
    _p('u_min', -math.inf, 'lower command limit (-inf: none)', 'V', field='u_min'),
    _p('u_max', math.inf, 'upper command limit (inf: none)', 'V', field='u_max'),
    _p('anti_windup', 'none', 'anti-windup strategy',
       choices=('none', 'back_calculation', 'conditional_integration'), field='anti_windup'),
    _p('tracking_time', 0.0, 'back-calculation tracking time Tt (0 = sqrt(kd/ki))', 's', 0.0,
       None, field='tracking_time'),
    _p('dob.enabled', True, 'compensate the DOB disturbance estimate', field='dob_enabled'),
    _p('dob.tau', PAPER_TAU, 'Q filter time constant tau', 's', 1e-6, 10.0, field='dob_tau'),
    _p('dob.order', PAPER_ORDER, 'Q filter denominator order N', '', 1, 10, field='dob_order'),
    _p('dob.relative_degree', PAPER_RELATIVE_DEGREE,
       'Q filter relative degree r (<= N, >= relative degree of Pn)', '', 1, 10,
       field='dob_relative_degree'),
    _p('dob.method', 'tustin', 'discretisation of the DOB filters',
       choices=('tustin', 'zoh', 'foh'), field='dob_method'),
    _p('dob.input', 'commanded',
       "the input the DOB estimates from: its own command (the paper's structure) or the "
       'input the plant reports applied (joint state effort; tolerates command delay)',
       choices=('commanded', 'applied'), field='dob_input'),
    _p('dob.prediction_steps', 0.0,
       "applied structure: extrapolate the estimate over this many steps (the loop's "
       'command delay; 0 = none)', 'steps', 0.0, 100.0, field='dob_prediction_steps'),
    _p('dob.design_delay', 0, 'command delay the design must tolerate: a design whose sampled '
       'loop (this delay, every plant of the dob.check_gain_margin set) is not stable is '
       'refused, at start-up and on any change', 'steps', 0, 100, read_only=_RO),
    _p('dob.check_gain_margin', 1.25, 'model gain error the design must tolerate: its sampled '
       'loop must be stable with Pn, Pn x this and Pn / this (1 = Pn only)', '', 1.0, 100.0,
       read_only=_RO),
    _p('supervisor.enabled', True, 'watch the loop; on divergence switch the DOB off '
       'bumplessly, then hold 0 V (latched; cleared by setting dob.enabled)',
       field='supervisor_enabled'),
    _p('supervisor.delta_limit', 500.0, 'switch the DOB off when |delta| exceeds this', 'V',
       1e-6, None, field='supervisor_delta_limit'),
    _p('supervisor.delta_step_floor', 1.0, 'switch the DOB off when |delta_k - delta_k-1| '
       'grows for growth_windows windows in a row and exceeds both this and the noise floor: '
       '6 x the noise gain ||(1 - z^-1) Q Pn^-1||_2 of the design (2.119e4 V/rad for the '
       "paper's) x the noise of y, estimated online from its third difference (white noise of "
       '1e-4 rad, 4096 counts per turn and both: no trip in 30 paper runs each)', 'V/step',
       1e-6, None, field='supervisor_delta_step_floor'),
    _p('supervisor.window', 10, 'steps per window of the growth tests', 'steps', 1, 100000,
       field='supervisor_window'),
    _p('supervisor.growth_ratio', 1.1, "growth of a window's peak over the last one's that "
       'counts (> 1)', '', 1.0, None, field='supervisor_growth_ratio'),
    _p('supervisor.growth_windows', 4, 'growing windows in a row that trip', 'windows', 1, 1000,
       field='supervisor_growth_windows'),
    _p('supervisor.command_limit', 1000.0, 'with the DOB switched off: hold 0 V when |u| '
       'exceeds this', 'V', 1e-6, None, field='supervisor_command_limit'),
    _p('supervisor.error_floor', 0.5, 'with the DOB switched off: hold 0 V when |y - r| grows '
       'for growth_windows windows in a row and exceeds this', 'rad', 1e-6, None,
       field='supervisor_error_floor'),
    _p('nominal.num', list(PAPER_NOMINAL_NUM),
       'numerator of the nominal model Pn(s), descending powers of s', 'rad/V',
       field='nominal_num'),
    _p('nominal.den', list(PAPER_NOMINAL_DEN), 'denominator of Pn(s), descending powers of s',
       field='nominal_den'),
    _p('sample_time', PAPER_SAMPLE_TIME, 'control step', 's', 1e-6, 1.0, read_only=_RO,
       field='sample_time'),
)

#: control_toolbox's PID parameters (``pid_ros.cpp``) and ours: (its name, ours or '',
#: same meaning, note). Those of the same meaning are aliases on the controller.
CONTROL_TOOLBOX_NAMES = (
    ('p', 'kp', True, 'proportional gain: p e'),
    ('i', 'ki', True, 'integral gain of the same parallel form: i_term += i e dt, added to the '
     'command as it stands (forward Euler; the term is stored, so a change of i does not move '
     'the command)'),
    ('d', 'kd', True, 'derivative gain; control_toolbox differentiates the error unfiltered, '
     '(e_k - e_k-1) / dt: ours with derivative_filter_time 0 and derivative_on error'),
    ('u_clamp_max', 'u_max', True, 'upper command limit (inf: none); ours limits the PID '
     'command plus the DOB compensation'),
    ('u_clamp_min', 'u_min', True, 'lower command limit (-inf: none); as u_clamp_max'),
    ('antiwindup_strategy', 'anti_windup', True, 'none, back_calculation or '
     'conditional_integration; conditional integration holds the integral while saturated '
     'and e u_unsat > 0, ours while e drives u further into the limit it is past: the same '
     'for limits either side of 0 V'),
    ('tracking_time_constant', 'tracking_time', True, 'back-calculation Tt; 0 = sqrt(d / i), '
     'or p / i when d = 0, in both (with i = 0 control_toolbox leaves the integral alone, ours '
     'still tracks, with Tt = dt)'),
    ('i_clamp_max', '', False, 'a clamp of the integral term: no counterpart (anti_windup '
     'bounds the integral through u_max / u_min); not accepted'),
    ('i_clamp_min', '', False, 'as i_clamp_max; not accepted'),
    ('saturation', '', False, 'false drops the u_clamp limits: here u_min -inf, u_max inf; '
     'not accepted'),
    ('error_deadband', '', False, 'no integration while |e| is below it: no counterpart; not '
     'accepted'),
)

#: Alias -> our parameter: the control_toolbox names of the same meaning.
CONTROLLER_ALIASES: Dict[str, str] = {theirs: ours for theirs, ours, same, _ in
                                      CONTROL_TOOLBOX_NAMES if same}


def _alias(name: str, of: Parameter) -> Parameter:
    return Parameter(name, of.default, f'control_toolbox name of {of.name}: setting either '
                     f'sets both ({of.description})', of.unit, of.minimum, of.maximum, of.choices,
                     of.read_only, '', of.name)


_BY_NAME = {p.name: p for p in CONTROLLER_PARAMETERS}
CONTROLLER_PARAMETERS = CONTROLLER_PARAMETERS + DIAGNOSTICS_PARAMETERS + tuple(
    _alias(alias, _BY_NAME[ours]) for alias, ours in CONTROLLER_ALIASES.items())


def _partner(name: str) -> Optional[str]:
    if name in CONTROLLER_ALIASES:
        return CONTROLLER_ALIASES[name]
    for alias, ours in CONTROLLER_ALIASES.items():
        if ours == name:
            return alias
    return None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def mirror_aliases(changes: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Return `changes` with each aliased name's partner set alike (``p`` -> ``kp`` and back).

    Raises
    ------
    ConfigError
        `changes` sets a name and its alias to different values (naming both).

    """
    result = dict(changes)
    for name, value in changes.items():
        partner = _partner(name)
        if partner is None:
            continue
        if partner in changes and not _same(changes[partner], value):
            alias, ours = (name, partner) if name in CONTROLLER_ALIASES else (partner, name)
            raise ConfigError(
                f"{alias}={changes[alias]!r} and {ours}={changes[ours]!r} conflict: "
                f"control_toolbox's {alias} is {ours}; set one of them, or both alike")
        result[partner] = value
    return result


def canonical_params(sources: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """
    Merge controller parameter sources in order, aliases resolved to our names.

    Each source is one params file's settings for the node (or the ``-p`` rules);
    a later source wins, as in ROS. A source that sets a name and its alias to
    different values is refused.

    Returns
    -------
    dict
        The merged parameters; every alias set is also set under our name, alike.

    Raises
    ------
    ConfigError
        A conflicting pair in one source, naming both values.

    """
    merged: Dict[str, Any] = {}
    for source in sources:
        merged.update(mirror_aliases(source))
    return merged


#: Parameters of the reference and disturbance nodes (profile settings where ``field`` is set).
SOURCE_PARAMETERS = (
    _p('joint', 'servo', 'joint name of the set-points it publishes', read_only=_RO),
    _p('profile', 'none', 'signal shape', choices=PROFILE_KINDS, field='profile'),
    _p('amplitude', 0.0, 'amplitude (slope per s for ramp, std for noise)', 'signal unit',
       field='amplitude'),
    _p('frequency_hz', 1.0, 'frequency (start frequency of a chirp)', 'Hz', 0.0, None,
       field='frequency_hz'),
    _p('start_time', 0.0, 'time the shape starts', 's', 0.0, None, field='start_time'),
    _p('offset', 0.0, 'constant added at all times', 'signal unit', field='offset'),
    _p('seed', 0, 'noise seed', '', 0, _MAX_INT32, field='seed'),
    _p('phase', 0.0, 'phase of a sine/square', 'rad', field='phase'),
    _p('end_frequency_hz', 10.0, 'chirp end frequency', 'Hz', 0.0, None,
       field='end_frequency_hz'),
    _p('duration', 10.0, 'chirp sweep duration', 's', 1e-9, None, field='duration'),
    _p('hold_time', 1e-3, 'noise hold time', 's', 1e-9, None, field='hold_time'),
    _p('components', '', 'sum: JSON list of profile settings', field='components'),
    _p('sample_time', PAPER_SAMPLE_TIME, 'step of the loop, for the look-ahead', 's', 1e-6, 1.0,
       read_only=_RO),
    _p('lookahead', True,
       'publish ahead of the loop: on step k, the values through step k + lookahead_steps',
       read_only=_RO),
    _p('lookahead_steps', 1, "how many steps ahead of the loop to publish (>= the plant's "
       'clock_every)', 'steps', 1, MAX_SOURCE_BURST_STEPS, read_only=_RO),
    _p('trigger', 'auto', 'what marks a step: the ROS clock (use_sim_time) or the joint states',
       choices=('auto', 'clock', 'joint_states'), read_only=_RO),
    _p('mode', 'lockstep', "the loop's run mode: in realtime the writer is volatile "
       "(ros2_control's default QoS), in lockstep transient-local", choices=RUN_MODES,
       read_only=_RO),
    _p('wait_for_readers', 1, 'realtime: publish the start-up steps once the topic has '
       'this many matched readers (a volatile writer loses what it sends before)', '',
       0, 100, read_only=_RO),
)

#: Parameters of the recorder node.
RECORDER_PARAMETERS = (
    _p('output', '', 'Bag directory to create (rosbag2 layout); empty: '
       'bag_<YYYY_MM_DD-HH_MM_SS> in the current directory', read_only=_RO),
    _p('topics', [''], 'Topics to record; empty: every servo topic incl. /clock',
       read_only=_RO),
    _p('compression', 'zstd', 'Chunk compression', choices=('zstd', 'lz4', 'none'),
       read_only=_RO),
    _p('chunk_size', 1024 * 1024, 'Uncompressed size at which a chunk is written', 'bytes', 1,
       None, read_only=_RO),
    _p('chunk_period', 0.5, 'Age at which the open chunk is written whatever its size, so a '
       'killed recorder loses at most about this long (bag recover); 0: on size only', 's',
       0.0, None, read_only=_RO),
    _p('max_bag_size', 0, 'Size at which the open MCAP file is finished and the next one '
       'begun (ros2 bag record --max-bag-size); 0: one file', 'bytes', 0, None, read_only=_RO),
    _p('max_bag_duration', 0.0, 'Log-time span at which the next MCAP file is begun '
       '(ros2 bag record --max-bag-duration); 0: one file', 's', 0.0, None, read_only=_RO),
    _p('overwrite', False, 'Replace an existing bag directory', read_only=_RO),
    _p('storage_id', 'mcap', 'Storage plugin', choices=('mcap',), read_only=_RO),
    _p('queue_depth', 10000, 'Keep-last depth of each subscription: how far (messages) the '
       'recorder may fall behind a topic before it loses one (10 s at 1 kHz)', 'messages', 1,
       None,
       read_only=_RO),
    _p('discovery_period', 0.5, 'Period of topic discovery (types, offered QoS), > 0', 's', 0.0,
       None, read_only=_RO),
    _p('ready_file', '', 'Create this file once ready_publishers publishers are matched '
       '(summed over the recorded topics), for scripts to wait on', read_only=_RO),
    _p('ready_publishers', 0, 'Matched publishers that make the recorder ready', 'publishers',
       0, None, read_only=_RO),
    _p('parameter_nodes', ['plant', 'controller', 'reference', 'disturbance'],
       'Nodes whose parameters are stored in the bag (metadata dob_servo.parameters), '
       "relative names in the recorder's namespace; [''] for none", read_only=_RO),
    _p('parameter_timeout', 5.0, 'Time a node has to answer once it appears, then it is '
       'recorded as missing', 's', 0.0, None, read_only=_RO),
)

#: Parameters of the player node.
PLAYER_PARAMETERS = (
    _p('bag', '', 'Bag directory to play (required)', read_only=_RO),
    _p('topics', [''], 'Topics to play; empty: all topics of the bag', read_only=_RO),
    _p('remap', [''], 'Topic remappings, each /from:=/to', read_only=_RO),
    _p('rate', 1.0, 'Playback speed factor (paced mode), > 0', '', 0.0, None, read_only=_RO),
    _p('clock', False, 'Publish /clock with the log time of each message (paced)',
       read_only=_RO),
    _p('loop', False, 'Start over at the end (paced)', read_only=_RO),
    # Not read-only: a player started paused is started by setting this false.
    _p('start_paused', False,
       'Wait with the first message until the parameter start_paused is set false'),
    _p('wait_for_subscribers', 0, 'Before starting, wait until every played topic (and /clock, '
       'with clock true) has this many subscribers', 'subscriptions', 0, None, read_only=_RO),
    _p('sync_to_clock', False,
       'Publish each message when the live /clock reaches its stamp (lockstep source)',
       read_only=_RO),
    _p('sync_lookahead', 0.0, 'sync_to_clock: also publish the messages stamped up to this '
       'long after the live /clock (>= clock_every * sample_time of the plant)', 's', 0.0, None,
       read_only=_RO),
    _p('queue_depth', 1000, 'Publisher keep-last depth', 'messages', 1, None, read_only=_RO),
)

#: Node name -> its table, in the order of the docs.
NODE_PARAMETERS: Dict[str, Tuple[Parameter, ...]] = {
    'plant': PLANT_PARAMETERS,
    'controller': CONTROLLER_PARAMETERS,
    'reference': SOURCE_PARAMETERS,
    'disturbance': SOURCE_PARAMETERS,
    'recorder': RECORDER_PARAMETERS,
    'player': PLAYER_PARAMETERS,
}


def table_names(table: Iterable[Parameter]) -> Tuple[str, ...]:
    """Return the parameter names of a table."""
    return tuple(p.name for p in table)


def config_values(table: Iterable[Parameter], params: Mapping[str, Any]) -> Dict[str, Any]:
    """
    Map node parameters onto core config fields through a table.

    Returns
    -------
    dict
        ``{field: value}`` for each parameter of `params` with a ``field``
        (lists as tuples); other names are left out.

    """
    return {p.field: p.coerce(params[p.name]) for p in table
            if p.field and p.name in params}


def unknown_parameters(table: Iterable[Parameter], params: Iterable[str]) -> List[str]:
    """Return the names of `params` that are neither in `table` nor built into every node."""
    known = set(table_names(table)) | set(BUILTIN_PARAMETERS)
    return sorted(name for name in params
                  if name not in known and not name.startswith('qos_overrides.'))


def wrong_types(tables: Iterable[Iterable[Parameter]], params: Mapping[str, Any]) -> List[str]:
    """
    Return a type error for each value of `params` that its parameter cannot take.

    A name is looked up in the `tables` in order (the first that has it
    decides); unknown names are left to :func:`unknown_parameters`.
    """
    by_name: Dict[str, Parameter] = {}
    for table in tables:
        for entry in table:
            by_name.setdefault(entry.name, entry)
    errors = []
    for name, value in params.items():
        found = by_name.get(name)
        error = found.type_error(value) if found is not None else None
        if error:
            errors.append(error)
    return errors


def _rows(table: Iterable[Parameter]) -> List[Tuple[str, ...]]:
    return [(p.name, p.type_name, p.default_text(), p.unit, p.range_text(),
             'ro' if p.read_only else '', p.description) for p in table]


_HEADER = ('name', 'type', 'default', 'unit', 'range / choices', 'ro', 'description')


def parameter_help(table: Sequence[Parameter]) -> str:
    """Return a table's parameters as plain text, one per line (for ``--help``)."""
    rows = [_HEADER] + _rows(table)
    widths = [max(len(row[i]) for row in rows) for i in range(len(_HEADER) - 1)]
    lines = []
    for row in rows:
        cells = [cell.ljust(width) for cell, width in zip(row, widths)]
        lines.append('  '.join(cells + [row[-1]]).rstrip())
    return '\n'.join(lines)


def parameters_markdown() -> str:
    """Return the parameters of every node as markdown (``docs/PARAMETERS.md``)."""
    lines = ['# Node parameters', '',
             'Generated from the tables in `dob_servo/core/param_tables.py` by '
             '`dob-servo params --markdown > docs/PARAMETERS.md`; do not edit by hand.',
             'Every executable prints its own table with `--help`. '
             '`ro`: read-only (settable at start-up only); a range is inclusive and '
             'enforced by ROS.', '']
    done = set()
    for node, table in NODE_PARAMETERS.items():
        if id(table) in done:
            continue
        done.add(id(table))
        names = [n for n, t in NODE_PARAMETERS.items() if t is table]
        lines += ['## ' + ', '.join(f'`{n}`' for n in names), '',
                  '| ' + ' | '.join(_HEADER) + ' |',
                  '|' + ' --- |' * len(_HEADER)]
        for row in _rows(table):
            cells = [f'`{row[0]}`'] + [cell.replace('|', '\\|') for cell in row[1:]]
            lines.append('| ' + ' | '.join(cells) + ' |')
        lines.append('')
    return '\n'.join(lines + _control_toolbox_markdown())


def _control_toolbox_markdown() -> List[str]:
    lines = ['## control_toolbox names', '',
             "control_toolbox's PID (`pid_ros.cpp`) names and the controller's. Where the "
             'meaning is the same, the controller accepts its name too: setting either sets '
             'both (at start-up and with `ros2 param set`, bumplessly); one params file or '
             'one set giving both different values is refused, naming both.', '',
             '| control_toolbox | ours | alias | meaning |', '| --- | --- | --- | --- |']
    for theirs, ours, same, note in CONTROL_TOOLBOX_NAMES:
        lines.append(f"| `{theirs}` | {f'`{ours}`' if ours else '(none)'} | "
                     f"{'yes' if same else 'no'} | {note.replace('|', chr(92) + '|')} |")
    lines.append('')
    return lines
