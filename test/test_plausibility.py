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
Tests of core.plausibility and the amplifier limit of the offline loop (issue 12, req. 3).

The saturated loop's reference is scipy's: ``cont2discrete(P, dt, 'zoh')`` +
``dlsim`` driven by ``clip(u, -limit, limit) + d`` with the simulator's own
commands u, so a simulator that did not clip (or clipped anything else) differs.
"""

import dataclasses
import math

from dob_servo.core.config import paper_experiment, PlantConfig
from dob_servo.core.errors import ConfigError
from dob_servo.core.plausibility import joint_entry, REJECTION_KINDS, saturate
from dob_servo.core.simulate import ClosedLoop, simulate
import numpy as np
import pytest
from scipy import signal

JOINT = 'servo'


@pytest.mark.parametrize('names, values, kind', [
    (['servo'], [], 'empty'),
    ([], [], 'empty'),
    (['other'], [1.0], 'wrong_joint'),
    ([], [1.0, 2.0], 'wrong_joint'),
    (['servo'], [1.0, 2.0, 3.0, 4.0, 5.0], 'wrong_length'),
    (['other', 'servo'], [1.0], 'wrong_length'),
    (['servo', 'other'], [1.0, 2.0, 3.0], 'wrong_length'),
    (['other', 'servo'], [1.0, math.nan], 'non_finite'),
    (['servo'], [math.nan], 'non_finite'),
    (['servo'], [math.inf], 'non_finite'),
    (['servo'], [-math.inf], 'non_finite'),
    (['servo'], [1e12], 'implausible'),
    (['servo'], [-1e12], 'implausible'),
])
def test_bad_entries_are_rejected_by_kind(names, values, kind):
    value, got, reason = joint_entry(names, values, 'effort', JOINT, limit=1e4)
    assert (value, got) == (None, kind), \
        f'{names} {values}: got ({value}, {got!r}), expected (None, {kind!r})'
    assert got in REJECTION_KINDS and reason, f'kind {got!r} unnamed or no reason: {reason!r}'


@pytest.mark.parametrize('value', [0.0, 3.5, -1e4, 1e4])
def test_plausible_entries_pass(value):
    got = joint_entry([JOINT], [value], 'effort', JOINT, limit=1e4)
    assert got == (value, '', ''), f'{value} V within the 1e4 V bound rejected: {got}'


def test_the_joint_is_taken_by_name_from_a_multi_joint_message():
    names = ['shoulder', 'servo', 'wrist']
    got = joint_entry(names, [1.0, -2.5, 3.0], 'position', JOINT)
    assert got == (-2.5, '', ''), f'servo is the 2nd of {names}: got {got}'
    value, kind, reason = joint_entry(names, [1.0, -2.5, 3.0], 'position', 'elbow')
    assert (value, kind) == (None, 'wrong_joint') and 'shoulder, servo, wrist' in reason, \
        f'a missing joint must name the joints seen: {(value, kind, reason)}'


def test_an_empty_joint_takes_the_only_joint_and_refuses_several():
    assert joint_entry(['joint1'], [0.25], 'position', '') == (0.25, '', ''), \
        "joint '' must take the one joint, whatever its name"
    value, kind, reason = joint_entry(['a', 'b'], [0.25, 0.5], 'position', '')
    assert (value, kind) == (None, 'wrong_joint') and 'a, b' in reason, \
        f"joint '' with two joints must be refused naming them: {(value, kind, reason)}"


def test_saturate_clips_symmetrically_and_inf_is_the_identity():
    assert [saturate(u, 10.0) for u in (-25.0, -10.0, 3.0, 10.0, 25.0)] == \
        [-10.0, -10.0, 3.0, 10.0, 10.0], 'clip to [-10, 10] V'
    for u in (386.25, -1e300, 5e-324):
        assert saturate(u, math.inf) == u, f'input_limit inf changed {u!r}'


def zoh_response(plant_config, u_total):
    """Return y_k (position before step k) of the ZOH plant driven by `u_total` (scipy)."""
    model = plant_config.model()
    a, b, c, d = signal.tf2ss(model.num, model.den)
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), plant_config.sample_time, 'zoh')
    _, y, _ = signal.dlsim((ad, bd, cd, dd, plant_config.sample_time), u_total)
    return y.ravel()


@pytest.mark.parametrize('variant', ['pid', 'pid_dob'])
def test_simulator_applies_the_amplifier_limit(variant):
    base = paper_experiment('step_disturbance', variant)
    limit = 10.0
    experiment = dataclasses.replace(
        base, plant=dataclasses.replace(base.plant, input_limit=limit, duration=1.0))
    result = simulate(experiment)
    assert np.max(np.abs(result.u)) > 10 * limit, \
        f'{variant}: the step run should command far beyond {limit} V'
    expected = zoh_response(experiment.plant, np.clip(result.u, -limit, limit) + result.d)
    np.testing.assert_allclose(result.y, expected, rtol=0, atol=1e-9,
                               err_msg=f'{variant}: y is not the plant driven by clip(u) + d')
    unlimited = simulate(dataclasses.replace(
        base, plant=dataclasses.replace(base.plant, duration=1.0)))
    assert np.max(np.abs(unlimited.y - result.y)) > 1e-3, \
        f'{variant}: a 10 V limit should change the step response'


def test_the_loop_reports_the_clipped_input_as_applied():
    base = paper_experiment('step_disturbance', 'pid_dob')
    loop = ClosedLoop.from_experiment(dataclasses.replace(
        base, plant=dataclasses.replace(base.plant, input_limit=10.0)))
    row = loop.step()
    u = row[10]  # RESULT_FIELDS: ..., 'delta', 'u', ...
    assert u > 10.0 and loop.applied() == 10.0, \
        f'commanded {u} V, reported applied {loop.applied()} V; expected the clip, 10 V'


@pytest.mark.parametrize('changes, fragment', [
    ({'input_limit': 0.0}, 'input_limit must be > 0'),
    ({'input_limit': 10.0, 'command_plausible_limit': 5.0}, 'command_plausible_limit (5.0 V)'),
])
def test_bad_limits_are_refused(changes, fragment):
    with pytest.raises(ConfigError) as error:
        dataclasses.replace(PlantConfig(), **changes).validate()
    assert fragment in str(error.value), f'{changes}: {error.value}'


def test_default_limits_keep_the_papers_commands():
    config = PlantConfig()
    assert config.input_limit == math.inf, 'the paper needs 386 V: no default amplifier limit'
    worst = max(float(np.max(np.abs(simulate(paper_experiment(e, v)).u)))
                for e in ('step_disturbance', 'sine_disturbance', 'sine_tracking')
                for v in ('pid', 'pid_dob'))
    assert 300.0 < worst < config.command_plausible_limit, \
        f'largest paper command {worst} V vs plausible bound {config.command_plausible_limit} V'
