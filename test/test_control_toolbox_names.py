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

"""control_toolbox's PID names on the controller: the mapping, with numbers."""

import math

from dob_servo.core.config import experiment_files, experiment_from_files
from dob_servo.core.errors import ConfigError
from dob_servo.core.param_tables import (CONTROL_TOOLBOX_NAMES, CONTROLLER_ALIASES,
                                         CONTROLLER_PARAMETERS, mirror_aliases,
                                         parameters_markdown)
from dob_servo.core.pid import Pid, PidGains
from dob_servo.runtime.declare_params import command_line_rules
import numpy as np
import pytest
import yaml


def control_toolbox_pid(errors, dt, p, i, d, u_max, u_min, strategy, tracking):
    """
    control_toolbox's Pid::compute_command(error, dt) (pid.cpp, 6.x), written from its formulas.

    d_error = (e - e_last) / dt; u_unsat = p e + i_term + d d_error; u = clamp(u_unsat);
    then i_term += dt (i e + (u - u_unsat) / Tt) (back_calculation), dt i e unless
    saturated with e u_unsat > 0 (conditional_integration), dt i e (none).
    """
    if strategy == 'back_calculation' and tracking == 0.0:
        tracking = math.sqrt(d / i) if d else p / i
    i_term, last, out = 0.0, 0.0, []
    for e in errors:
        d_error = (e - last) / dt
        last = e
        u_unsat = p * e + i_term + d * d_error
        u = min(max(u_unsat, u_min), u_max)
        if strategy == 'back_calculation':
            i_term += dt * (i * e + (u - u_unsat) / tracking)
        elif strategy == 'conditional_integration':
            if not (u_unsat != u and e * u_unsat > 0):
                i_term += dt * i * e
        else:
            i_term += dt * i * e
        out.append(u)
    return np.array(out)


def ours(errors, dt, p, i, d, u_max, u_min, strategy, tracking):
    """Our Pid under the aliased names' values, derivative unfiltered, r = e, y = 0."""
    pid = Pid(PidGains(p, i, d, derivative_filter_time=0.0), dt, u_min, u_max, strategy,
              tracking)
    out = []
    for e in errors:
        terms = pid.compute(e, 0.0)
        u = pid.saturate(terms.u_r)
        pid.advance(terms, terms.u_r, u)
        out.append(u)
    return np.array(out)


@pytest.mark.parametrize('strategy, tracking', [('none', 0.0), ('back_calculation', 0.0),
                                                ('back_calculation', 0.02),
                                                ('conditional_integration', 0.0)])
def test_the_aliased_names_mean_the_same_pid(strategy, tracking):
    # The paper's gains, limits either side of 0 V, an error that saturates both ways.
    rng = np.random.default_rng(7)
    errors = np.concatenate([np.full(300, 2.0), np.full(300, -3.0), rng.normal(0, 0.5, 400)])
    args = (1e-3, 10.0, 40.0, 0.2, 30.0, -25.0, strategy, tracking)
    theirs, mine = control_toolbox_pid(errors, *args), ours(errors, *args)
    assert np.max(np.abs(theirs)) == 30.0, 'the test must saturate'
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9,
                               err_msg=f'{strategy}: our PID under the control_toolbox values')


def test_table_and_aliases():
    names = [row[0] for row in CONTROL_TOOLBOX_NAMES]
    for wanted in ('p', 'i', 'd', 'u_clamp_max', 'u_clamp_min', 'antiwindup_strategy',
                   'tracking_time_constant'):
        assert wanted in names, f'{wanted} missing from the table'
    assert CONTROLLER_ALIASES == {'p': 'kp', 'i': 'ki', 'd': 'kd', 'u_clamp_max': 'u_max',
                                  'u_clamp_min': 'u_min', 'antiwindup_strategy': 'anti_windup',
                                  'tracking_time_constant': 'tracking_time'}, CONTROLLER_ALIASES
    table = {p.name: p for p in CONTROLLER_PARAMETERS}
    for alias, name in CONTROLLER_ALIASES.items():
        a, b = table[alias], table[name]
        assert (a.default, a.unit, a.minimum, a.maximum, a.choices, a.alias_of) == \
            (b.default, b.unit, b.minimum, b.maximum, b.choices, name), (a, b)
    assert 'i_clamp_max' not in table, 'a name of another meaning must not be accepted'
    text = parameters_markdown()
    assert '| `i` | `ki` | yes |' in text and '| `i_clamp_max` | (none) | no |' in text, \
        text[-3000:]


def test_mirror_sets_both_and_refuses_a_conflict_naming_both():
    assert mirror_aliases({'p': 20.0, 'dob.tau': 0.002}) == \
        {'p': 20.0, 'kp': 20.0, 'dob.tau': 0.002}, 'p sets kp'
    assert mirror_aliases({'anti_windup': 'back_calculation'}) == \
        {'anti_windup': 'back_calculation', 'antiwindup_strategy': 'back_calculation'}
    assert mirror_aliases({'u_clamp_max': 12.0, 'u_max': 12.0}) == \
        {'u_clamp_max': 12.0, 'u_max': 12.0}, 'both alike are fine'
    with pytest.raises(ConfigError) as caught:
        mirror_aliases({'kp': 10.0, 'p': 20.0})
    assert 'p=20.0 and kp=10.0' in str(caught.value), str(caught.value)


def write(path, controller):
    """Write a params file with a /**/controller section `controller`."""
    path.write_text(yaml.safe_dump({'/**/controller': {'ros__parameters': controller}}))
    return path


def test_params_files_a_later_file_wins_one_file_may_not_conflict(tmp_path):
    files = experiment_files('step_disturbance', 'pid_dob')  # paper.yaml sets kp: 10.0
    config = experiment_from_files(files + [write(tmp_path / 'a.yaml', {'p': 20.0, 'i': 5.0})])
    assert (config.controller.kp, config.controller.ki) == (20.0, 5.0), config.controller
    config = experiment_from_files(files + [write(tmp_path / 'b.yaml', {'p': 20.0}),
                                            write(tmp_path / 'c.yaml', {'kp': 15.0})])
    assert config.controller.kp == 15.0, 'the later file wins, whichever name it uses'
    bad = write(tmp_path / 'bad.yaml', {'kp': 12.0, 'p': 13.0})
    with pytest.raises(ConfigError) as caught:
        experiment_from_files(files + [bad])
    assert str(bad) in str(caught.value) and 'p=13.0 and kp=12.0' in str(caught.value), \
        str(caught.value)


def test_command_line_rules():
    argv = ['controller', '--ros-args', '--params-file', 'a.yaml', '-p', 'p:=20.0',
            '-p', 'plant:duration:=2.0', '-p', 'controller:antiwindup_strategy:=none',
            '--param', 'u_clamp_max:=.inf']
    files, rules = command_line_rules(argv, 'controller')
    assert files == ['a.yaml'], files
    assert rules == {'p': 20.0, 'antiwindup_strategy': 'none', 'u_clamp_max': math.inf}, rules
