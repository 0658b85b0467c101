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
Tests of dob_servo.core.stability: the sampled loop's spectral radius (issue 10, requirement 5).

Independent references: the PID-only loop built with python-control
(``c2d`` of the plant by ZOH, the PID's difference equations written as
transfer functions, ``feedback``), and the growth rate per step of the
simulated full loop.
"""

import dataclasses
import math

import control
from dob_servo import cli
from dob_servo.core.config import ExperimentConfig, PlantConfig
from dob_servo.core.controller import ControllerConfig, ServoController
from dob_servo.core.errors import ConfigError
from dob_servo.core.simulate import simulate
from dob_servo.core.stability import (check_design_stability, check_sampled_stability,
                                      model_error_set, sampled_loop_spectral_radius)
import numpy as np
import pytest

DT = 1e-3
P = PlantConfig().model()
PAPER = ControllerConfig()
APPLIED = dataclasses.replace(PAPER, dob_input='applied')


def pid_only_radius(config, plant, delay):
    """Return max |pole| of the PID-only loop from python-control, with a delay of z^-delay."""
    z = control.tf([1.0, 0.0], [1.0], DT)
    tf = config.derivative_filter_time
    rate_pole, rate_gain = (2 * tf - DT) / (2 * tf + DT), 2 / (2 * tf + DT)
    pid = (config.kp + config.ki * DT / (z - 1)
           + config.kd * rate_gain * (z - 1) / (z - rate_pole))
    sampled = control.c2d(control.tf([float(v) for v in plant.num],
                                     [float(v) for v in plant.den]), DT, 'zoh')
    delay_line = control.tf([1.0], [1.0] + [0.0] * delay, DT)
    loop = control.feedback(pid * sampled * delay_line, 1)
    return float(np.max(np.abs(control.poles(loop))))


@pytest.mark.parametrize('plant', ['nominal', 'actual'])
@pytest.mark.parametrize('delay', [0, 1, 3])
def test_pid_only_radius_matches_python_control(plant, delay):
    """DOB off: the identified radius is the PID loop's (the DOB filters only run open loop)."""
    config = dataclasses.replace(PAPER, dob_enabled=False)
    model = config.nominal() if plant == 'nominal' else P
    expected = pid_only_radius(config, model, delay)
    measured = sampled_loop_spectral_radius(config, delay, None if plant == 'nominal' else P)
    np.testing.assert_allclose(measured, expected, rtol=1e-9,
                               err_msg=f'{plant} plant, delay {delay}')


@pytest.mark.parametrize('changes, expected', [({'dob_order': 4}, 1.05431), ({}, 0.99883)])
def test_full_loop_radius_matches_the_simulated_growth(changes, expected):
    """The growth per step of |y - r| in a step response equals the spectral radius."""
    config = PAPER.with_changes(**changes)
    radius = sampled_loop_spectral_radius(config, 0, P)
    np.testing.assert_allclose(radius, expected, atol=1e-5, err_msg=f'radius for {changes}')
    if radius > 1.0:
        # The raw loop: the supervisor would switch this DOB off (test_supervisor.py).
        raw = config.with_changes(supervisor_enabled=False)
        result = simulate(ExperimentConfig(controller=raw,
                                           reference={'profile': 'step', 'amplitude': 1.0}),
                          steps=3000)
        envelope = [np.max(np.abs(result.y[k - 100:k] - 1.0)) for k in (2000, 3000)]
        growth = (envelope[1] / envelope[0]) ** (1.0 / 1000)
        np.testing.assert_allclose(growth, radius, rtol=1e-3, err_msg='simulated growth rate')


@pytest.mark.parametrize('changes, plant, radius', [
    ({'dob_order': 4}, P, '1.054'),
    ({'dob_order': 3, 'dob_tau': 5e-4}, None, '1.152'),
    ({'dob_order': 3, 'dob_tau': 5e-4}, P, '1.243'),
])
def test_unstable_designs_are_refused_with_their_radius(changes, plant, radius):
    """N = 4 / r = 2 at 1 ms (real plant) and N = 3 / r = 2 at 0.5 ms are refused."""
    config = PAPER.with_changes(**changes)
    with pytest.raises(ConfigError, match=f'spectral radius {radius}') as info:
        check_sampled_stability(config, 0, plant)
    message = str(info.value)
    for part in (f'N={config.dob_order}', 'r=2', f'tau={config.dob_tau:g}', 'dt=0.001',
                 'tustin', 'delay 0'):
        assert part in message, f'{part!r} missing from {message!r}'


def test_design_check_refuses_an_unstable_nominal_loop():
    """The design check runs on the nominal model; the controller object does not check itself."""
    bad = PAPER.with_changes(dob_order=3, dob_tau=5e-4)
    with pytest.raises(ConfigError, match='spectral radius 1.152'):
        check_design_stability(bad)
    with pytest.raises(ConfigError, match='spectral radius 1.0000'):
        check_design_stability(PAPER.with_changes(kp=0.0, ki=0.0, kd=0.0))
    controller = ServoController()
    controller.step(0.0, 0.0)
    assert controller.check(bad) == bad, 'check() validates only; stability is asked before'
    with pytest.raises(ConfigError, match='sample_time cannot change'):
        controller.check(PAPER.with_changes(sample_time=2e-3))
    assert controller.config == PAPER, 'check() must change nothing'


def test_design_check_names_the_delay():
    """A refusal at dob.design_delay 1 names that delay (the node's on-set reason)."""
    with pytest.raises(ConfigError, match=r'spectral radius 1\.\d+ .* command delay 1 step'):
        check_design_stability(PAPER.with_changes(dob_order=3, dob_tau=5e-4), 1)
    assert check_design_stability(PAPER.with_changes(dob_tau=2e-3), 1) < 1.0, 'tau 2 ms at 1'


def test_paper_design_accepted_where_the_loop_holds():
    """
    Nominal check: accepted at delays 0..2; the real plant: 0 and 1, refused at 2.

    The controller's check (Pn x/ 1.25) accepts the paper's design at 0 and 1
    steps and refuses 2 (1.0445 with Pn x 1.25), as the real plant does (1.0154).
    """
    for delay in (0, 1, 2):
        assert check_sampled_stability(PAPER, delay) < 0.9928, f'nominal, delay {delay}'
        check_design_stability(PAPER, delay, 1.0)
    for delay in (0, 1):
        assert check_sampled_stability(PAPER, delay, P) < 0.9989, f'real plant, delay {delay}'
        check_design_stability(PAPER, delay)
    with pytest.raises(ConfigError, match='spectral radius 1.0154'):
        check_sampled_stability(PAPER, 2, P)
    with pytest.raises(ConfigError, match=r'spectral radius 1\.0445 >= 1 with the nominal model '
                       r'Pn x 1\.25.* delay 2'):
        check_design_stability(PAPER, 2)
    with pytest.raises(ConfigError, match='delay 3'):
        check_design_stability(PAPER, 3)


@pytest.mark.parametrize('delay', range(11))
def test_applied_structure_accepted_at_every_delay(delay):
    """The applied-input DOB: radius 0.99883 with the real plant at 0..10 steps."""
    radius = check_sampled_stability(APPLIED, delay, P)
    np.testing.assert_allclose(radius, 0.99883, atol=1e-5, err_msg=f'delay {delay}')
    check_sampled_stability(APPLIED.with_changes(dob_prediction_steps=float(delay)), delay, P)
    check_sampled_stability(APPLIED, delay)


def test_simulate_cli_stops_an_unstable_loop(tmp_path, capsys):
    """The simulate command exits 2 with one line naming the spectral radius, no traceback."""
    params = tmp_path / 'n4.yaml'
    params.write_text('/controller:\n  ros__parameters:\n    dob:\n      order: 4\n',
                      encoding='utf-8')
    code = cli.main(['simulate', 'sine_disturbance', '--controller', 'pid_dob',
                     '--params-file', str(params)])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith('dob-servo simulate:')]
    assert code == 2, f'exit code {code}'
    assert len(lines) == 1 and 'spectral radius 1.054' in lines[0], f'stderr {err!r}'
    assert 'Traceback' not in err, 'no traceback'
    assert cli.main(['simulate', 'sine_disturbance', '--delay', '2']) == 2, 'delay 2 refused'
    assert 'spectral radius 1.0154' in capsys.readouterr().err, 'reason at delay 2'
    assert cli.main(['simulate', 'sine_disturbance', '--delay', '5', '--dob-input',
                     'applied', '--dob-prediction', '5']) == 0, 'applied at 5 steps runs'


# -- the controller's check against model error (Pn, Pn x g, Pn / g) ----------------------------
GAIN_SET = [('Pn', 1.0), ('Pn x 1.25', 1.25), ('Pn / 1.25', 0.8)]


@pytest.mark.parametrize('label, gain', GAIN_SET)
@pytest.mark.parametrize('delay', [0, 2])
def test_model_error_set_radius_matches_python_control(label, gain, delay):
    """DOB off: each plant of the set gives the PID loop's radius of python-control."""
    config = dataclasses.replace(PAPER, dob_enabled=False)
    plants = {p.name.replace('nominal model ', ''): p
              for p in model_error_set(config.nominal(), 1.25)}
    assert sorted(plants) == sorted(name for name, _ in GAIN_SET), f'set {sorted(plants)}'
    nominal = config.nominal()
    scaled = nominal.__class__(np.asarray(nominal.num) * gain, nominal.den)
    expected = pid_only_radius(config, scaled, delay)
    measured = sampled_loop_spectral_radius(config, delay, plants[label])
    np.testing.assert_allclose(measured, expected, rtol=1e-9, err_msg=f'{label}, delay {delay}')


@pytest.mark.parametrize('changes, radius, plant', [
    ({'dob_order': 4}, '1.1398', 'Pn x 1.25'),
    ({'dob_order': 3, 'dob_tau': 5e-4}, '1.1521', 'Pn,'),
])
def test_design_check_refuses_designs_unstable_under_model_error(changes, radius, plant):
    """N = 4 / r = 2 at 1 ms (stable with Pn alone: 0.99277) and N = 3 / r = 2 at 0.5 ms."""
    bad = PAPER.with_changes(**changes)
    pattern = f'spectral radius {radius} >= 1 with the nominal model {plant}'
    with pytest.raises(ConfigError, match=pattern.replace('.', r'\.')):
        check_design_stability(bad)
    # Pn alone (g = 1) accepts N = 4 / r = 2: only the model-error set refuses it.
    if changes == {'dob_order': 4}:
        check_design_stability(bad, 0, 1.0)


@pytest.mark.parametrize('changes', [{}, {'dob_tau': 2e-3}, {'dob_input': 'applied'}])
def test_controller_accepts_robust_designs(changes):
    """The paper's design, tau = 2 ms and the applied structure hold for Pn x/ 1.25 (and 2)."""
    config = PAPER.with_changes(**changes)
    for margin in (1.25, 2.0):
        radius = check_design_stability(config, 0, margin)
        assert radius < 0.993, f'{changes}, margin {margin}: radius {radius}'


def test_model_error_check_validates_the_margin():
    """A gain margin below 1, inf or NaN is refused, naming the parameter."""
    for bad in (0.9, math.inf, math.nan):
        with pytest.raises(ConfigError, match='check_gain_margin'):
            check_design_stability(PAPER, 0, bad)
