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
Loop health as ROS diagnostics: measured values and thresholds -> level, message, key-values.

No ROS here: the plant and the controller node gather a :class:`HealthSample`
once per ``diagnostics.period`` (off their step path) and map
:func:`health_status` onto a ``diagnostic_msgs/DiagnosticStatus`` on
``/diagnostics``, as ``diagnostic_updater`` and controller_manager do.

Rules (a value *exceeding* its threshold raises the level, as controller_manager's
``diagnostics.threshold.*`` do):

- realtime only (lockstep runs off the wall clock by design): the period error
  |measured - target| / target (%), the missed periods (% of the periods of
  the run: the plant's missed deadlines, the controller's skipped joint
  states), the command age p99 (periods, the plant's);
- both modes: the watchdog's zeroings (% of the steps);
- the supervisor: the DOB switched off is WARN, the command held at 0 V ERROR;
- a fault counted since the last status (a rejected input, a held joint
  state) is WARN, named in the message.
"""

from dataclasses import dataclass, fields
import math
from typing import List, Mapping, Optional, Tuple

import numpy as np

from .errors import ConfigError

__all__ = ['ERROR', 'HealthSample', 'health_status', 'HealthThresholds', 'LEVEL_NAMES',
           'missed_periods', 'new_faults', 'NOT_MEASURED', 'OK', 'percentiles', 'STATUS_KEYS',
           'WARN']

#: The levels of diagnostic_msgs/DiagnosticStatus.
OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}

#: The keys of every status, in order (a node writes 'n/a' for what it does not measure).
STATUS_KEYS = ('mode', 'period target (s)', 'measured period (s)', 'missed periods (%)',
               'command age p50 (periods)', 'command age p99 (periods)', 'skipped samples',
               'watchdog zeroings', 'DOB enabled', 'supervisor state', 'last fault', 'steps')

NOT_MEASURED = 'n/a'


@dataclass(frozen=True)
class HealthThresholds:
    """
    Warn and error thresholds of the loop health; a value above one raises the level.

    Attributes
    ----------
    period_error_warn, period_error_error : float
        Realtime: |measured period - target| / target (%).
    missed_periods_warn, missed_periods_error : float
        Realtime: missed periods, share of the run's periods (%).
    command_age_warn, command_age_error : float
        Realtime: command age p99 (periods).
    watchdog_warn, watchdog_error : float
        Watchdog zeroings, share of the run's steps (%).

    """

    period_error_warn: float = 5.0
    period_error_error: float = 10.0
    missed_periods_warn: float = 1.0
    missed_periods_error: float = 5.0
    command_age_warn: float = 1.0
    command_age_error: float = 3.0
    watchdog_warn: float = 0.0
    watchdog_error: float = 1.0

    def __post_init__(self) -> None:
        """Refuse NaN, negative values and a warn threshold not below its error threshold."""
        for item in fields(self):
            value = float(getattr(self, item.name))
            if math.isnan(value) or value < 0.0:
                raise ConfigError(f'diagnostics threshold {item.name} must be >= 0, got {value}')
        for quantity in ('period_error', 'missed_periods', 'command_age', 'watchdog'):
            warn = getattr(self, f'{quantity}_warn')
            error = getattr(self, f'{quantity}_error')
            if not warn < error:
                raise ConfigError(
                    f'diagnostics.{quantity}.warn ({warn:g}) must be below '
                    f'diagnostics.{quantity}.error ({error:g})')

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> 'HealthThresholds':
        """Return the thresholds of node parameters ``diagnostics.<quantity>.<warn|error>``."""
        values = {}
        for item in fields(cls):
            quantity, level = item.name.rsplit('_', 1)
            name = f'diagnostics.{quantity}.{level}'
            if name in params:
                values[item.name] = float(params[name])
        return cls(**values)


@dataclass(frozen=True)
class HealthSample:
    """
    What a node measured of its loop, for one status.

    Attributes
    ----------
    mode : str
        'lockstep' or 'realtime'.
    period_target : float
        The step period dt (s).
    measured_period : float or None
        Wall time per step over the last status period (s); None: no step in it.
    missed_percent : float or None
        Missed periods, share of the run's periods (%); None: not measured here.
    command_age : tuple of float or None
        Command age p50 and p99 (periods) over the last status period; None: not measured.
    skipped : int or None
        Samples skipped in the run (None: not measured here).
    watchdog : int or None
        Steps the watchdog zeroed the command (None: not measured here).
    steps : int
        Steps of the run so far.
    dob_enabled : bool or None
        Whether the DOB compensates (None: not this node's).
    supervisor : str or None
        The supervisor's state ('armed', 'DOB switched off', 'command held'), None: not here.
    last_fault : str
        The last fault seen ('' none).
    new_faults : str
        The faults counted since the last status, in words ('' none).
    started : bool
        The loop has begun stepping.

    """

    mode: str
    period_target: float
    measured_period: Optional[float] = None
    missed_percent: Optional[float] = None
    command_age: Optional[Tuple[float, float]] = None
    skipped: Optional[int] = None
    watchdog: Optional[int] = None
    steps: int = 0
    dob_enabled: Optional[bool] = None
    supervisor: Optional[str] = None
    last_fault: str = ''
    new_faults: str = ''
    started: bool = True


def missed_periods(periods_ns: np.ndarray, dt_ns: int) -> int:
    """Return the periods the step intervals `periods_ns` span beyond their own (rounded)."""
    periods = np.asarray(periods_ns, dtype=float)
    if periods.size == 0:
        return 0
    return int(np.maximum(np.rint(periods / dt_ns) - 1.0, 0.0).sum())


def percentiles(values: np.ndarray) -> Optional[Tuple[float, float]]:
    """Return (p50, p99) of `values`, None if empty."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return None
    p50, p99 = np.percentile(values, [50.0, 99.0])
    return float(p50), float(p99)


def new_faults(before: Mapping[str, int], after: Mapping[str, int]) -> str:
    """Return the counts that grew from `before` to `after`, in words ('' if none)."""
    grown = [(name, count - before.get(name, 0)) for name, count in after.items()
             if count > before.get(name, 0)]
    return ', '.join(f'{name} +{delta}' for name, delta in grown)


def _text(value: Optional[object], digits: int = 6) -> str:
    if value is None:
        return NOT_MEASURED
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def _grade(value: Optional[float], warn: float, error: float, what: str,
           unit: str) -> Tuple[int, str]:
    if value is None or not value > warn:
        return OK, ''
    level, bound = (ERROR, error) if value > error else (WARN, warn)
    name = 'error' if level == ERROR else 'warn'
    return level, f'{what} {value:.3g} {unit} above its {name} threshold {bound:g} {unit}'


def health_status(sample: HealthSample,
                  thresholds: HealthThresholds) -> Tuple[int, str, List[Tuple[str, str]]]:
    """
    Return the level, message and key-values of one node's status.

    Returns
    -------
    level : int
        OK, WARN or ERROR.
    message : str
        'OK' or what raised the level (the worst first), '; '-separated.
    values : list of (str, str)
        :data:`STATUS_KEYS` with their values as text ('n/a': not this node's).

    """
    s, t = sample, thresholds
    findings: List[Tuple[int, str]] = []
    realtime = s.mode == 'realtime'
    if realtime and s.measured_period is not None and s.period_target > 0.0:
        # Rounded to 1e-9 %: a period of 1.1 ms against 1 ms is 10 %, not 10.000000000000009.
        error = round(100.0 * abs(s.measured_period - s.period_target) / s.period_target, 9)
        findings.append(_grade(error, t.period_error_warn, t.period_error_error,
                               'period error', '%'))
    if realtime:
        findings.append(_grade(s.missed_percent, t.missed_periods_warn,
                               t.missed_periods_error, 'missed periods', '%'))
        findings.append(_grade(None if s.command_age is None else s.command_age[1],
                               t.command_age_warn, t.command_age_error, 'command age p99',
                               'periods'))
    if s.watchdog is not None and s.steps > 0:
        findings.append(_grade(100.0 * s.watchdog / s.steps, t.watchdog_warn,
                               t.watchdog_error, 'watchdog zeroings', '% of the steps'))
    if s.supervisor == 'command held':
        findings.append((ERROR, 'supervisor: command held at 0 V'))
    elif s.supervisor == 'DOB switched off':
        findings.append((WARN, 'supervisor: DOB switched off'))
    if s.new_faults:
        findings.append((WARN, s.new_faults))
    findings = sorted((f for f in findings if f[1]), key=lambda f: -f[0])
    level = max((f[0] for f in findings), default=OK)
    if findings:
        message = '; '.join(f[1] for f in findings)
    elif not s.started:
        message = 'OK, waiting for the first step'
    else:
        message = 'OK'
    age = s.command_age
    values = [
        ('mode', s.mode),
        ('period target (s)', _text(float(s.period_target))),
        ('measured period (s)', _text(s.measured_period)),
        ('missed periods (%)', _text(s.missed_percent, 4)),
        ('command age p50 (periods)', _text(None if age is None else age[0], 4)),
        ('command age p99 (periods)', _text(None if age is None else age[1], 4)),
        ('skipped samples', _text(s.skipped)),
        ('watchdog zeroings', _text(s.watchdog)),
        ('DOB enabled', _text(s.dob_enabled)),
        ('supervisor state', _text(s.supervisor)),
        ('last fault', s.last_fault or 'none'),
        ('steps', str(s.steps)),
    ]
    return level, message, values
