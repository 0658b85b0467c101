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
Tests of the command delay line and the applied-input DOB (issue 10, requirements 1 and 2).

References: the delay line against a brute-force search of the newest
arrived command; the applied-input estimate against the identity
y - Pn_zoh u_applied = Pn_zoh d for P = Pn (so delta is 0 without a
disturbance, whatever the delay); the attenuation targets against the
PID-alone run at the same delay, both measured with core.metrics.fit_sine.
"""

import dataclasses
import math

from dob_servo.core.config import ExperimentConfig, paper_experiment, PlantConfig
from dob_servo.core.controller import ControllerConfig, ServoController
from dob_servo.core.delay import CommandDelay
from dob_servo.core.errors import ConfigError
from dob_servo.core.paper import PAPER_NOMINAL_DEN, PAPER_NOMINAL_NUM
from dob_servo.core.simulate import simulate, steady_sine_amplitude
import numpy as np
import pytest

PID = paper_experiment('sine_disturbance', 'pid')
# The raw structures, without the supervisor (it would catch the divergent ones:
# test/test_supervisor.py).
_PAPER_DOB = paper_experiment('sine_disturbance', 'pid_dob')
DOB = dataclasses.replace(_PAPER_DOB,
                          controller=_PAPER_DOB.controller.with_changes(supervisor_enabled=False))
APPLIED = dataclasses.replace(DOB.controller, dob_input='applied')


def attenuation(controller, delay_steps):
    """Return PID-alone / DOB amplitude of y at 1 Hz after 4 s, at one constant delay."""
    pid = steady_sine_amplitude(dataclasses.replace(PID, delay_steps=delay_steps), 1.0, 4.0)
    dob = steady_sine_amplitude(
        dataclasses.replace(DOB, controller=controller, delay_steps=delay_steps), 1.0, 4.0)
    return pid / dob


@pytest.mark.parametrize('delay, bound, seed', [(0, 0, 0), (3, 0, 0), (0, 5, 1), (2, 4, 7)])
def test_delay_line_applies_the_newest_arrived_command(delay, bound, seed):
    """Each step the plant gets the newest command that has arrived, never an older one."""
    line = CommandDelay(delay, bound, seed)
    steps = 300
    commands = np.arange(1.0, steps + 1.0)
    applied = [line.apply(k, commands[k]) for k in range(steps)]
    arrivals = [k + line.delay_of(k) for k in range(steps)]
    for j in range(steps):
        arrived = [i for i in range(steps) if arrivals[i] <= j]
        expected = commands[max(arrived)] if arrived else 0.0
        assert applied[j] == expected, f'step {j}: applied {applied[j]}, expected {expected}'
    assert np.all(np.diff(applied) >= 0.0), 'a command went back in time'
    if bound == 0:
        assert applied[delay:] == list(commands[:steps - delay]), 'constant delay is u_k-D'
    else:
        delays = {line.delay_of(k) for k in range(steps)}
        assert delays == set(range(delay, delay + bound + 1)), f'delays drawn {delays}'


def test_delay_line_rejects_bad_settings():
    """Delays are whole non-negative steps."""
    for bad in (-1, 1.5, True):
        with pytest.raises(ConfigError, match='steps'):
            CommandDelay(bad)


@pytest.mark.parametrize('delay', [0, 1, 4])
def test_applied_estimate_is_zero_for_the_nominal_plant(delay):
    """P = Pn, no disturbance: y - Pn_zoh u_applied = 0, so delta = 0 at any delay."""
    experiment = ExperimentConfig(
        plant=PlantConfig(num=PAPER_NOMINAL_NUM, den=PAPER_NOMINAL_DEN),
        controller=APPLIED, reference={'profile': 'step', 'amplitude': 1.0},
        delay_steps=delay)
    result = simulate(experiment, steps=2000)
    worst = float(np.max(np.abs(result.delta)))
    assert worst < 1e-9 * float(np.max(np.abs(result.u))), \
        f'delay {delay}: |delta| reached {worst} V without a disturbance'


def test_applied_estimate_recovers_a_constant_disturbance():
    """P = Pn, d = 0.7 V from 0.5 s with a 3-step delay: delta -> 0.7 V."""
    experiment = ExperimentConfig(
        plant=PlantConfig(num=PAPER_NOMINAL_NUM, den=PAPER_NOMINAL_DEN), controller=APPLIED,
        disturbance={'profile': 'step', 'amplitude': 0.7, 'start_time': 0.5}, delay_steps=3)
    result = simulate(experiment, steps=1500)
    np.testing.assert_allclose(result.delta[-1], 0.7, rtol=1e-9,
                               err_msg='the applied-input DOB must recover a constant d')


def test_without_a_report_the_last_command_counts_as_applied():
    """step(r, y) equals step(r, y, u_applied=last u) in the applied structure."""
    subject, twin = ServoController(APPLIED), ServoController(APPLIED)
    last = 0.0
    for k in range(300):
        y = 0.2 * math.sin(0.01 * k)
        a, b = subject.step(1.0, y), twin.step(1.0, y, u_applied=last)
        last = b.u
        assert a == b, f'step {k}: {a} != {b}'


def test_zero_delay_keeps_the_paper_run():
    """The commanded default with a zero delay line is the run it was (the paper's numbers)."""
    result = simulate(DOB)
    amplitude = steady_sine_amplitude(DOB, 1.0, 4.0)
    assert result.u[1:].tolist() != result.u[:-1].tolist(), 'the run moves'
    np.testing.assert_allclose(attenuation(DOB.controller, 0), 84.6, rtol=1e-3,
                               err_msg='paper: 1 Hz attenuation 84.6x (DESIGN.md)')
    assert amplitude < 0.0041, f'paper DOB amplitude {amplitude} rad'


@pytest.mark.parametrize('delay', range(11))
def test_applied_dob_is_stable_for_constant_delays(delay):
    """The paper's design, applied-input DOB: bounded (|y| < 0.05 rad after 1 s) at 0..10 steps."""
    result = simulate(dataclasses.replace(DOB, controller=APPLIED, delay_steps=delay))
    worst = float(np.max(np.abs(result.y[result.t >= 1.0])))
    assert worst < 0.05, f'delay {delay} steps: |y| reached {worst} rad after 1 s'


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_applied_dob_is_stable_for_random_delays(seed):
    """Random delays of 0..5 steps: bounded and still attenuating (> 30x)."""
    worst_case = dataclasses.replace(DOB, controller=APPLIED, random_delay=5, delay_seed=seed)
    result = simulate(worst_case)
    worst = float(np.max(np.abs(result.y[result.t >= 1.0])))
    assert worst < 0.02, f'seed {seed}: |y| reached {worst} rad after 1 s'
    pid = steady_sine_amplitude(dataclasses.replace(PID, random_delay=5, delay_seed=seed),
                                1.0, 4.0)
    ratio = pid / steady_sine_amplitude(worst_case, 1.0, 4.0)
    assert ratio > 30.0, f'seed {seed}: attenuation {ratio:.1f}x'


@pytest.mark.parametrize('delay, target, measured', [(1, 40.0, 48.3), (5, 20.0, 22.5)])
def test_applied_dob_attenuation_targets(delay, target, measured):
    """1 Hz, amplitude 3: >= 40x at 1 step, >= 20x at 5 steps (measured 48.3x, 22.5x)."""
    ratio = attenuation(APPLIED, delay)
    assert ratio >= target, f'delay {delay}: attenuation {ratio:.2f}x < {target}x'
    np.testing.assert_allclose(ratio, measured, rtol=2e-3,
                               err_msg=f'delay {delay}: docs/DELAY.md gives {measured}x')


@pytest.mark.parametrize('delay, measured', [(1, 67.58), (5, 67.41), (10, 66.38)])
def test_prediction_over_the_delay_restores_the_attenuation(delay, measured):
    """dob_prediction_steps = D: about the zero-delay 67.6x at every delay."""
    controller = dataclasses.replace(APPLIED, dob_prediction_steps=float(delay))
    ratio = attenuation(controller, delay)
    np.testing.assert_allclose(ratio, measured, rtol=2e-3,
                               err_msg=f'delay {delay}: predicted DOB attenuation {ratio:.2f}x')


def test_commanded_dob_diverges_at_two_steps():
    """The paper's structure holds one step of delay and diverges with two."""
    one = steady_sine_amplitude(dataclasses.replace(DOB, delay_steps=1), 1.0, 4.0)
    assert one < 0.005, f'commanded DOB at 1 step: amplitude {one} rad'
    result = simulate(dataclasses.replace(DOB, delay_steps=2), steps=4000)
    assert np.max(np.abs(result.y)) > 1e6, \
        f'commanded DOB at 2 steps should diverge, |y| max {np.max(np.abs(result.y))}'
    assert steady_sine_amplitude(dataclasses.replace(DOB, delay_steps=2), 1.0, 4.0) == math.inf


@pytest.mark.parametrize('changes, fragment', [
    ({'dob_input': 'measured'}, 'dob.input'),
    ({'dob_prediction_steps': 2.0}, 'dob_prediction_steps'),
    ({'dob_input': 'applied', 'dob_prediction_steps': -1.0}, 'dob_prediction_steps'),
])
def test_bad_structure_settings_are_refused(changes, fragment):
    """Unknown structures and a prediction without the applied input are ConfigErrors."""
    with pytest.raises(ConfigError, match=fragment):
        ControllerConfig().with_changes(**changes)
