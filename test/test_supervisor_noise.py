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
The supervisor against measurement noise and encoder quantisation (issue 19, requirement 1).

References: the noise gain of delta_k - delta_k-1 against scipy's own
discretisation and impulse response of Q Pn^-1, and against white noise
filtered by it (scipy.signal.lfilter); the noise estimate against white
noise of known standard deviation; the detection of divergent loops against
the trip steps the supervisor had before the noise floor (measured on
d9e0162 without noise: the same loops, the same steps) and, with noise,
against the bound ln(F_n / F) / ln(rho) of the module docstring, with rho
from ``core.stability``.
"""

import dataclasses
import math

from dob_servo.core import supervisor as supervisor_module
from dob_servo.core.config import EXPERIMENTS, paper_experiment
from dob_servo.core.controller import ServoController
from dob_servo.core.paper import (PAPER_NOMINAL_DEN, PAPER_NOMINAL_NUM, PAPER_SAMPLE_TIME,
                                  PAPER_TAU)
from dob_servo.core.simulate import simulate
from dob_servo.core.stability import sampled_loop_spectral_radius
from dob_servo.core.supervisor import NOISE_SIGMAS, NoiseLevel
import numpy as np
import pytest
from scipy import signal

COUNTS = 4096
QUANTUM = 2.0 * math.pi / COUNTS
#: name -> (noise.stddev in rad, encoder.counts_per_rev)
SENSORS = {'white 1e-4 rad': (1e-4, 0), '4096 counts': (0.0, COUNTS),
           'both': (1e-4, COUNTS)}
SEEDS = range(10)


def with_sensor(experiment, stddev, counts, seed=0, **changes):
    """Return `experiment` with the plant's noise and encoder set (and controller changes)."""
    plant = dataclasses.replace(experiment.plant, noise_stddev=stddev, noise_seed=seed,
                                encoder_counts_per_rev=counts)
    controller = experiment.controller.with_changes(**changes) if changes \
        else experiment.controller
    return dataclasses.replace(experiment, plant=plant, controller=controller)


def first_trip(result, code=1):
    """Return the first step whose supervisor fault is >= `code` (None if none)."""
    hits = np.flatnonzero(result.supervisor_fault >= code)
    return int(hits[0]) if hits.size else None


def scipy_noise_gain():
    """Return ||(1 - z^-1) Q Pn^-1||_2 from scipy's bilinear discretisation and impulse."""
    tau = PAPER_TAU
    q_den = [tau * tau, 2.0 * tau, 1.0]
    num = np.polymul(PAPER_NOMINAL_DEN, [1.0])  # Q Pn^-1 = Pn_den / (Pn_num Q_den)
    den = np.polymul(PAPER_NOMINAL_NUM, q_den)
    num_d, den_d, _ = signal.cont2discrete((num, den), PAPER_SAMPLE_TIME, method='bilinear')
    return np.ravel(num_d), np.ravel(den_d)


def test_noise_gain_matches_scipy_and_filtered_noise():
    """2.119e4 V/rad: scipy's impulse response of the same filter, and noise through it."""
    num, den = scipy_noise_gain()
    impulse = np.zeros(2000)
    impulse[0] = 1.0
    response = signal.lfilter(num, den, impulse)
    expected = float(np.linalg.norm(np.diff(response, prepend=0.0)))
    gain = ServoController().supervisor.noise_gain
    np.testing.assert_allclose(gain, expected, rtol=1e-9,
                               err_msg='noise gain against scipy bilinear + lfilter')
    np.testing.assert_allclose(gain, 2.119e4, rtol=1e-3, err_msg='the documented value')
    # White noise through the filter: the standard deviation of the differences, to 1 %
    # (2e5 samples of correlated noise: relative error of a std below 0.3 %).
    noise = np.random.default_rng(11).standard_normal(200_000)
    measured = np.std(np.diff(signal.lfilter(num, den, noise)))
    np.testing.assert_allclose(measured, gain, rtol=0.01,
                               err_msg='the std of filtered unit noise is not the gain')


@pytest.mark.parametrize('seed', [3, 4])
def test_noise_estimate_is_unbiased_for_white_noise(seed):
    """On white noise plus slow motion the estimate's variance averages sigma^2 (to 3 %)."""
    sigma = 1e-4
    k = np.arange(200_000)
    y = 0.8 * np.sin(2.0 * np.pi * 1.0 * k * 1e-3) + sigma * \
        np.random.default_rng(seed).standard_normal(k.size)
    level = NoiseLevel()
    estimates = []
    for value in y:
        blocks = level.blocks
        level.update(float(value))
        if level.blocks != blocks and level.blocks >= NoiseLevel.BLOCKS:
            estimates.append(level.stddev)
    estimates = np.asarray(estimates)
    np.testing.assert_allclose(np.mean(estimates ** 2), sigma ** 2, rtol=0.03,
                               err_msg=f'mean estimated variance (MIN_BIAS '
                                       f'{NoiseLevel.MIN_BIAS})')
    assert np.all(estimates > 0.4 * sigma), \
        f'the estimate fell to {estimates.min() / sigma:.3f} sigma'


def test_noise_estimate_lags_a_growing_signal():
    """A sine growing 1.0154x per step (2 steps of delay) outgrows the estimate by 1.0154^224."""
    rho = 1.0154
    k = np.arange(600)
    y = 1e-9 * rho ** k * np.sin(2.0 * np.pi * 70.0 * k * 1e-3)
    level = NoiseLevel()
    for value in y:
        level.update(float(value))
    # The least block is the oldest of the 8 kept: samples 600 - 8 * 32 - 3 .. + 32.
    e = np.diff(y, 3)
    newest = np.sqrt(np.mean(e[-32:] ** 2) / (20.0 * NoiseLevel.MIN_BIAS))
    assert level.stddev < newest / rho ** (6 * NoiseLevel.BLOCK), \
        f'estimate {level.stddev:.3g} rad against {newest:.3g} rad in the newest block'


@pytest.mark.slow
@pytest.mark.parametrize('experiment', EXPERIMENTS)
@pytest.mark.parametrize('sensor', SENSORS)
def test_noise_and_quantisation_never_trip(sensor, experiment):
    """10 seeds of each sensor case on each paper experiment: no trip, and a floor in use."""
    stddev, counts = SENSORS[sensor]
    base = paper_experiment(experiment, 'pid_dob')
    for seed in SEEDS:
        floors = []
        result = simulate(with_sensor(base, stddev, counts, seed), on_step=lambda k, loop: (
            floors.append(loop.controller.supervisor.delta_step_floor())))
        trip = first_trip(result)
        assert trip is None, \
            f'{sensor}, {experiment}, seed {seed}: tripped at t = {result.t[trip]:.3f} s'
        # The floor is the noise floor, well above delta_step_floor (1 V): white 1e-4 rad
        # gives 6 x 2.12 V, the encoder 6 x 2.12e4 x q / sqrt(12) = 56 V.
        settled = np.median(floors[1000:])
        rounding = QUANTUM / math.sqrt(12.0) if counts else 0.0
        expected = NOISE_SIGMAS * 2.119e4 * math.hypot(stddev, rounding)
        assert 0.5 * expected < settled < 2.0 * expected, \
            f'{sensor}, {experiment}, seed {seed}: noise floor {settled:.3g} V, ' \
            f'expected about {expected:.3g} V'


def test_the_step_run_that_tripped_on_noise_needs_the_floor(monkeypatch):
    """Without the noise floor, 1e-4 rad on the step experiment trips at 4.680 s (issue 19)."""
    config = with_sensor(paper_experiment('step_disturbance', 'pid_dob'), 1e-4, 0)
    assert first_trip(simulate(config)) is None, 'with the noise floor the run must not trip'
    monkeypatch.setattr(supervisor_module, 'NOISE_SIGMAS', 0.0)
    trip = first_trip(simulate(config))
    assert trip is not None and abs(trip * 1e-3 - 4.680) < 0.0015, \
        f'without the noise floor the run should trip at 4.680 s, got step {trip}'


#: Divergent loops (sine disturbance) and the first DOB_OFF step on d9e0162 without noise:
#: name -> (controller changes, command delay in steps, trip step).
DIVERGENT = {
    'commanded, 2 steps of delay': ({}, 2, 270),
    'commanded, 3 steps of delay': ({}, 3, 70),
    'Pn gain 0.3 (5x too low)': ({'nominal_num': (0.3,)}, 0, 50),
    'tau 0.2 ms': ({'dob_tau': 2e-4}, 0, 47),
}


@pytest.mark.parametrize('name', DIVERGENT)
def test_divergent_loops_are_caught_as_before_without_noise(name):
    """Without noise the floor is delta_step_floor: the trip steps of d9e0162, to the step."""
    changes, delay, before = DIVERGENT[name]
    base = paper_experiment('sine_disturbance', 'pid_dob')
    config = dataclasses.replace(with_sensor(base, 0.0, 0, **changes), delay_steps=delay)
    result = simulate(config)
    assert first_trip(result) == before, \
        f'{name}: tripped at step {first_trip(result)}, on d9e0162 at {before}'


@pytest.mark.slow
@pytest.mark.parametrize('sensor', SENSORS)
@pytest.mark.parametrize('name', DIVERGENT)
def test_divergent_loops_are_caught_with_noise_within_the_bound(name, sensor):
    """With noise: caught no later than ln(F_n / F) / ln(rho) steps after the noise-free trip."""
    changes, delay, before = DIVERGENT[name]
    stddev, counts = SENSORS[sensor]
    base = paper_experiment('sine_disturbance', 'pid_dob')
    config = dataclasses.replace(with_sensor(base, stddev, counts, **changes),
                                 delay_steps=delay, plant=dataclasses.replace(
                                     with_sensor(base, stddev, counts).plant, duration=2.0))
    rho = sampled_loop_spectral_radius(config.controller, delay, config.plant.model())
    assert rho > 1.0, f'{name}: the loop should diverge (rho {rho})'
    floors = {}
    result = simulate(config, on_step=lambda k, loop: floors.setdefault(
        k, loop.controller.supervisor.delta_step_floor()))
    trip = first_trip(result)
    assert trip is not None, f'{name}, {sensor}: not caught'
    floor = max(floors[k] for k in range(trip + 1))
    window = config.controller.supervisor_window
    bound = before + math.ceil(math.log(floor / 1.0) / math.log(rho)) + window
    assert trip <= bound, \
        f'{name}, {sensor}: caught at step {trip}, bound {bound} (noise-free {before}, ' \
        f'floor {floor:.3g} V, rho {rho:.4f})'
