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

"""The loop-health grading of /diagnostics (``core.diagnostics``), with numbers."""

from dob_servo.core.diagnostics import (ERROR, health_status, HealthSample, HealthThresholds,
                                        missed_periods, new_faults, OK, percentiles,
                                        STATUS_KEYS, WARN)
from dob_servo.core.errors import ConfigError
from dob_servo.core.param_tables import diagnostics_thresholds
import numpy as np
import pytest

DT = 0.001
DEFAULTS = HealthThresholds()


def realtime(**changes):
    """Return a healthy realtime sample at 1 kHz with `changes`."""
    values = {'mode': 'realtime', 'period_target': DT, 'measured_period': DT,
              'missed_percent': 0.0, 'command_age': (0.0, 1.0), 'skipped': 0, 'watchdog': 0,
              'steps': 8000}
    values.update(changes)
    return HealthSample(**values)


def level_of(sample, thresholds=DEFAULTS):
    """Return (level, message) of `sample`."""
    level, message, _ = health_status(sample, thresholds)
    return level, message


def test_defaults_follow_controller_manager_and_the_timing_rules():
    # controller_manager: periodicity warn 5 / error 10 (Hz at its 100 Hz default: 5 %, 10 %);
    # timing_rules: 1 % missed periods flags a run, the commanded DOB tolerates 1 period of
    # command age, the others 3; the plant's run fault: watchdog on more than 1 % of steps.
    assert (DEFAULTS.period_error_warn, DEFAULTS.period_error_error) == (5.0, 10.0), DEFAULTS
    assert (DEFAULTS.missed_periods_warn, DEFAULTS.missed_periods_error) == (1.0, 5.0), DEFAULTS
    assert (DEFAULTS.command_age_warn, DEFAULTS.command_age_error) == (1.0, 3.0), DEFAULTS
    assert (DEFAULTS.watchdog_warn, DEFAULTS.watchdog_error) == (0.0, 1.0), DEFAULTS


@pytest.mark.parametrize('period, level', [
    (0.001, OK), (0.00105, OK),            # 5 % exactly: not above the warn threshold
    (0.0010501, WARN), (0.00095, OK), (0.000949, WARN),
    (0.0011, WARN),                        # 10 %: warn, not above error
    (0.0011001, ERROR), (0.0008, ERROR)])
def test_period_error_both_ways_and_at_the_bounds(period, level):
    got, message = level_of(realtime(measured_period=period))
    assert got == level, f'period {period} s against 1 ms: level {got} ({message}), want {level}'
    if level:
        error = 100 * abs(period - DT) / DT
        assert f'period error {error:.3g} %' in message, message


@pytest.mark.parametrize('missed, level', [(0.0, OK), (1.0, OK), (1.01, WARN), (5.0, WARN),
                                           (5.01, ERROR), (40.0, ERROR)])
def test_missed_periods(missed, level):
    got, message = level_of(realtime(missed_percent=missed))
    assert got == level, f'{missed} % missed: level {got} ({message}), want {level}'


@pytest.mark.parametrize('p99, level', [(0.0, OK), (1.0, OK), (2.0, WARN), (3.0, WARN),
                                        (4.0, ERROR)])
def test_command_age_p99(p99, level):
    got, message = level_of(realtime(command_age=(0.0, p99)))
    assert got == level, f'age p99 {p99}: level {got} ({message}), want {level}'


@pytest.mark.parametrize('zeroed, level', [(0, OK), (1, WARN), (80, WARN), (81, ERROR)])
def test_watchdog_share_of_8000_steps(zeroed, level):
    # 80 of 8000 steps is 1 %: the error threshold itself, still WARN; 81 is above it.
    got, message = level_of(realtime(watchdog=zeroed))
    assert got == level, f'{zeroed} zeroings of 8000: level {got} ({message}), want {level}'


def test_thresholds_move_the_levels():
    strict = HealthThresholds(period_error_warn=0.5, period_error_error=1.0)
    assert level_of(realtime(measured_period=0.001006), strict)[0] == WARN, 'warn at 0.6 %'
    assert level_of(realtime(measured_period=0.001011), strict)[0] == ERROR, 'error at 1.1 %'
    assert level_of(realtime(measured_period=0.001011))[0] == OK, 'defaults: 1.1 % is OK'


def test_lockstep_is_not_graded_on_wall_time():
    # A lockstep loop runs as fast as it can: 0.05 ms per 1 ms step is right, not an error.
    sample = realtime(mode='lockstep', measured_period=5e-5, missed_percent=50.0,
                      command_age=(9.0, 9.0))
    assert level_of(sample) == (OK, 'OK'), level_of(sample)
    assert level_of(realtime(mode='lockstep', watchdog=100))[0] == ERROR, \
        'the watchdog counts in lockstep too'


def test_supervisor_and_new_faults():
    level, message = level_of(realtime(supervisor='DOB switched off', dob_enabled=True))
    assert (level, message) == (WARN, 'supervisor: DOB switched off'), (level, message)
    level, message = level_of(realtime(supervisor='command held', new_faults='bad_command +2',
                                       measured_period=0.0012))
    assert level == ERROR, message
    assert message.split('; ') == ['period error 20 % above its error threshold 10 %',
                                   'supervisor: command held at 0 V', 'bad_command +2'], message


def test_key_values_name_every_quantity_and_what_is_not_measured():
    level, message, values = health_status(
        HealthSample(mode='lockstep', period_target=DT, skipped=3, steps=0, started=False,
                     dob_enabled=False, supervisor='armed'), DEFAULTS)
    assert (level, message) == (OK, 'OK, waiting for the first step'), (level, message)
    assert [k for k, _ in values] == list(STATUS_KEYS), values
    table = dict(values)
    assert table['period target (s)'] == '0.001', table
    assert table['measured period (s)'] == 'n/a' and table['watchdog zeroings'] == 'n/a', table
    assert table['DOB enabled'] == 'false' and table['skipped samples'] == '3', table
    assert table['last fault'] == 'none', table


def test_missed_periods_and_percentiles_against_numpy():
    dt_ns = 1_000_000
    periods = np.array([1_000_000, 1_400_000, 1_600_000, 3_000_000, 2_499_999, 0])
    # round(p / dt) - 1, floored at 0: 0, 0, 1, 2, 1, 0.
    assert missed_periods(periods, dt_ns) == 4, missed_periods(periods, dt_ns)
    assert missed_periods(np.array([], dtype=np.int64), dt_ns) == 0, 'no interval'
    ages = np.arange(101)
    assert percentiles(ages) == (50.0, 99.0), percentiles(ages)
    assert percentiles([]) is None, 'no age'
    assert new_faults({'a': 1, 'b': 2}, {'a': 1, 'b': 5, 'c': 1}) == 'b +3, c +1', 'grown'
    assert new_faults({'a': 1}, {'a': 1}) == '', 'none grown'


@pytest.mark.parametrize('warn, error', [(10.0, 10.0), (12.0, 10.0)])
def test_warn_not_below_error_is_refused_naming_both(warn, error):
    with pytest.raises(ConfigError) as caught:
        diagnostics_thresholds({'diagnostics.period_error.warn': warn,
                                'diagnostics.period_error.error': error})
    text = str(caught.value)
    assert f'diagnostics.period_error.warn ({warn:g})' in text and \
        f'diagnostics.period_error.error ({error:g})' in text, text


def test_thresholds_from_parameters():
    got = diagnostics_thresholds({'diagnostics.command_age.warn': 2.0,
                                  'diagnostics.command_age.error': 6.0, 'kp': 3.0})
    assert (got.command_age_warn, got.command_age_error) == (2.0, 6.0), got
    assert got.watchdog_error == 1.0, got
    with pytest.raises(ConfigError, match='>= 0'):
        HealthThresholds(watchdog_warn=float('nan'))
