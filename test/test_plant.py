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
Tests of dob_servo.core.plant and core.plant_side: plant, noise, delay, clip, watchdog.

The exact ZOH plant, the seeded measurement noise, and the plant side of a
step (command delay, amplifier clip, watchdog).

References are scipy's: ``cont2discrete(..., 'zoh')`` + ``dlsim`` for a held
random input and an initial state, ``signal.step``/``signal.impulse`` of the
continuous P(s) at the sample instants for a unit step (position and velocity).
"""

import math

from dob_servo.core.config import PlantConfig
from dob_servo.core.errors import ConfigError, ModelError
from dob_servo.core.plant import MeasurementNoise, Plant
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest
from scipy import signal

P_NUM = [15.985, 18.75]
P_DEN = [0.239, 10.107, 0.634, 0.00677]
DT = 1e-3


def plant(substeps=1, x0=None, dt=DT):
    """Return the paper's plant P(s)."""
    return Plant(TransferFunction(P_NUM, P_DEN), dt, substeps, x0)


def run(model, u):
    """Return y[k] (before applying u[k]) for the inputs `u`."""
    y = []
    for uk in u:
        y.append(model.position())
        model.step(uk)
    return np.array(y)


@pytest.mark.parametrize('dt', [1e-3, 1e-2])
def test_held_input_matches_scipy_zoh(dt):
    """A random held input and a non-zero initial state: y equals scipy's ZOH dlsim."""
    rng = np.random.default_rng(2)
    u = rng.normal(size=600)
    x0 = np.array([0.3, -0.2, 0.1])
    a, b, c, d = signal.tf2ss(P_NUM, P_DEN)
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), dt, method='zoh')
    _, expected, _ = signal.dlsim((ad, bd, cd, dd, dt), u, x0=x0)
    got = run(plant(x0=x0, dt=dt), u)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(got, expected[:, 0], rtol=0.0, atol=1e-11 * scale,
                               err_msg=f'plant (dt={dt}) differs from scipy ZOH + dlsim')


def test_unit_step_matches_continuous_step_at_samples():
    """y[k] for u = 1 equals the continuous step response at t = k dt; dy/dt the impulse."""
    n = 3000
    model = plant()
    y, v = [], []
    for _ in range(n):
        model.step(1.0)
        y.append(model.position())
        v.append(model.velocity())
    t = np.arange(n + 1) * DT  # scipy starts the input at T[0]
    expected = signal.step((P_NUM, P_DEN), T=t)[1][1:]
    rate = signal.impulse((P_NUM, P_DEN), T=t)[1][1:]
    np.testing.assert_allclose(y, expected, rtol=1e-9, atol=1e-12,
                               err_msg='ZOH step response is not the sampled continuous one')
    np.testing.assert_allclose(v, rate, rtol=1e-9, atol=1e-12,
                               err_msg='velocity() is not dy/dt of the continuous response')


@pytest.mark.parametrize('substeps', [2, 7])
def test_substeps_give_the_same_result(substeps):
    """For a held input, substeps only sample inside the step: the same y at every dt."""
    u = np.random.default_rng(4).normal(size=400)
    single = run(plant(), u)
    split = run(plant(substeps=substeps), u)
    np.testing.assert_allclose(split, single, rtol=0.0, atol=1e-12 * np.max(np.abs(single)),
                               err_msg=f'{substeps} substeps change the held-input response')


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_rejected_without_state_change(bad):
    """step(nan/inf) raises ConfigError; state, position and last input stay as they were."""
    model = plant()
    for _ in range(20):
        model.step(0.5)
    state, position, velocity = model.state, model.position(), model.velocity()
    with pytest.raises(ConfigError, match='finite'):
        model.step(bad)
    np.testing.assert_array_equal(model.state, state, err_msg='a rejected input moved the state')
    assert model.position() == position and model.velocity() == velocity, \
        'position or velocity changed after a rejected input'


def test_reset_returns_to_initial_state():
    """reset() restores the zero (or given) state and clears the last input."""
    model = plant()
    for _ in range(10):
        model.step(1.0)
    model.reset()
    np.testing.assert_array_equal(model.state, np.zeros(3), err_msg='reset to zeros')
    assert model.velocity() == 0.0, 'velocity after reset uses no input'
    model.reset([1.0, 0.0, 0.0])
    expected = signal.tf2ss(P_NUM, P_DEN)[2] @ np.array([1.0, 0.0, 0.0])
    assert model.position() == pytest.approx(expected[0], rel=1e-15), 'y = C x0 after reset'


@pytest.mark.parametrize('num, den, fragment', [
    ((1.0, math.nan), (1.0, 2.0, 1.0), 'finite'),
    ((1.0,), (1.0, math.inf), 'finite'),
    ((1.0, 2.0, 3.0), (1.0, 1.0), 'improper'),
    ((1.0,), (0.0, 1.0, 1.0), 'leading denominator coefficient is zero'),
])
def test_bad_plant_models_raise_model_error(num, den, fragment):
    """The plant node's settings: non-finite, improper, zero-leading models raise ModelError."""
    with pytest.raises(ModelError) as info:
        PlantConfig.from_params({'model.num': num, 'model.den': den})
    assert fragment in str(info.value), f'message {info.value} should mention {fragment!r}'
    assert 'plant model P' in str(info.value), f'message {info.value} should name the plant'
    assert isinstance(info.value, ValueError), 'ModelError must also be a ValueError'


def test_plant_must_be_strictly_proper_and_substeps_integral():
    """A biproper model and bad substeps are rejected."""
    with pytest.raises(ConfigError, match='strictly proper'):
        Plant(TransferFunction([1.0, 1.0], [1.0, 2.0]), DT)
    for substeps in (0, 1.5, True, -2):
        with pytest.raises(ConfigError, match='substeps'):
            plant(substeps=substeps)


def test_measurement_noise_seeded_and_order_independent():
    """Sample k depends on (seed, k) only: any order, any instance; seeds differ."""
    n = 10000  # spans three 4096-sample blocks
    forward = MeasurementNoise(0.01, seed=5)
    values = np.array([forward.sample(k) for k in range(n)])
    backward = MeasurementNoise(0.01, seed=5)
    reverse = np.array([backward.sample(k) for k in range(n - 1, -1, -1)])[::-1]
    np.testing.assert_array_equal(values, reverse, err_msg='values depend on the call order')
    jumping = MeasurementNoise(0.01, seed=5)
    for k in np.random.default_rng(0).integers(0, n, size=300):
        assert jumping.sample(k) == values[k], f'sample {k} differs after random access'
    other = np.array([MeasurementNoise(0.01, seed=6).sample(k) for k in range(n)])
    assert abs(np.corrcoef(values, other)[0, 1]) < 4.0 / math.sqrt(n), \
        'different seeds give correlated noise'
    assert abs(np.std(values) / 0.01 - 1.0) < 4.0 / math.sqrt(2.0 * n), \
        f'std {np.std(values)} vs 0.01'
    assert abs(np.mean(values)) < 4.0 * 0.01 / math.sqrt(n), f'mean {np.mean(values)}'


def test_measurement_noise_zero_and_bad_settings():
    """Zero stddev gives exact zeros; a negative or non-finite one raises ConfigError."""
    quiet = MeasurementNoise(0.0, seed=1)
    assert all(quiet.sample(k) == 0.0 for k in range(100)), 'stddev 0 must be silent'
    for stddev in (-0.1, math.nan, math.inf):
        with pytest.raises(ConfigError, match='standard deviation'):
            MeasurementNoise(stddev)


@pytest.mark.parametrize('stddev', [0.0, 1e-4])
def test_encoder_rounds_to_the_nearest_count(stddev):
    """4096 counts: y = q round((y_true + zeta) / q), q = 2 pi / 4096; 0 counts: y_true + zeta."""
    counts = 4096
    quantum = 2.0 * math.pi / counts
    encoder = MeasurementNoise(stddev, seed=3, counts_per_rev=counts)
    plain = MeasurementNoise(stddev, seed=3)
    positions = np.linspace(-7.0, 7.0, 20001)
    measured = np.array([encoder.measure(y, k) for k, y in enumerate(positions)])
    unrounded = np.array([plain.measure(y, k) for k, y in enumerate(positions)])
    np.testing.assert_array_equal(
        unrounded, positions + np.array([plain.sample(k) for k in range(positions.size)]),
        err_msg='without an encoder the measurement is y_true + zeta, bit for bit')
    counts_seen = measured / quantum
    np.testing.assert_allclose(counts_seen, np.round(counts_seen), rtol=0, atol=1e-9,
                               err_msg='measured positions are not whole counts')
    np.testing.assert_allclose(counts_seen, np.round(unrounded / quantum), rtol=0, atol=1e-9,
                               err_msg='not the nearest count to y_true + zeta')
    error = measured - unrounded
    assert np.max(np.abs(error)) <= quantum / 2.0 * (1.0 + 1e-12), \
        f'rounding error {np.max(np.abs(error))} rad beyond q/2 = {quantum / 2.0} rad'
    # Over a uniform sweep the rounding error is uniform on +-q/2: std q / sqrt(12), to 2 %.
    np.testing.assert_allclose(np.std(error), quantum / math.sqrt(12.0), rtol=0.02,
                               err_msg='rounding error is not uniform over one count')


def test_encoder_counts_must_be_a_whole_number():
    """counts_per_rev is an integer >= 0; anything else is a ConfigError naming it."""
    for counts in (-1, 1.5, True, math.nan):
        with pytest.raises(ConfigError, match='counts_per_rev'):
            MeasurementNoise(0.0, counts_per_rev=counts)


# -- the plant side of a step (core.plant_side): delay, clip, plant, noise, watchdog ----------
def test_plant_side_applies_the_delayed_clipped_command_plus_d():
    """The plant is scipy's ZOH driven by clip(u_k-D) + d_k; stamps travel with commands."""
    from dob_servo.core.plant_side import PlantSide
    rng = np.random.default_rng(3)
    n, delay, limit = 200, 2, 4.0
    u = rng.uniform(-8.0, 8.0, n)
    d = rng.uniform(-1.0, 1.0, n)
    side = PlantSide(PlantConfig(num=tuple(P_NUM), den=tuple(P_DEN), input_limit=limit),
                     delay_steps=delay)
    y, applied, stamps = [], [], []
    for k in range(n):
        y.append(side.measure().y)
        step = side.step(u[k], d[k], stamp=f'u{k}')
        applied.append(step.applied)
        stamps.append(step.stamp)
    delayed = np.concatenate((np.zeros(delay), u[:n - delay]))
    expected_applied = np.clip(delayed, -limit, limit)
    np.testing.assert_array_equal(applied, expected_applied,
                                  err_msg='applied is not clip(u delayed by 2 steps)')
    assert stamps[:delay] == [None] * delay and stamps[delay:] == [
        f'u{k}' for k in range(n - delay)], f'stamps {stamps[:5]}... do not follow the delay'
    assert side.saturated_steps == int(np.sum(np.abs(delayed) > limit)), \
        f'{side.saturated_steps} saturated steps counted'
    ad, bd, cd, dd, _ = signal.cont2discrete(signal.tf2ss(P_NUM, P_DEN), DT, method='zoh')
    _, expected_y, _ = signal.dlsim((ad, bd, cd, dd, DT), expected_applied + d)
    scale = np.max(np.abs(expected_y))
    np.testing.assert_allclose(y, expected_y[:, 0], rtol=0, atol=1e-11 * scale,
                               err_msg='y is not the ZOH plant driven by clip(u) + d')
    assert side.measure().applied == expected_applied[-1], 'the report is the last input'


def test_plant_side_watchdog_zeroes_a_silent_command():
    """A command silent for longer than command_timeout is zeroed and counted; none is 0 V."""
    from dob_servo.core.plant_side import PlantSide
    side = PlantSide(PlantConfig(), command_timeout=0.05)
    first = side.step(None, 0.5)
    fresh = side.step(2.0, 0.0, stamp=7, silent_for=0.05)
    stale = side.step(2.0, 0.0, stamp=7, silent_for=0.0501)
    assert (first.applied, first.stamp, side.steps_without_command) == (0.0, None, 1), \
        f'no command yet: {first}, {side.steps_without_command} counted'
    assert (fresh.applied, fresh.stamp) == (2.0, 7), f'a 50-ms-old command is held: {fresh}'
    assert (stale.applied, stale.stamp, side.watchdog_steps) == (0.0, None, 1), \
        f'a 50.1-ms-old command must be zeroed and counted: {stale}, {side.watchdog_steps}'
    assert side.k == 3, f'three steps taken, k = {side.k}'
