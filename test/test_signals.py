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
Tests of dob_servo.core.signals: profiles against their closed forms.

Every profile is ``offset`` before ``start_time`` and ``offset + shape(t - start)``
after; frequencies are in Hz. References are written out with numpy; the chirp's
instantaneous frequency is measured from the zero crossings, the noise
statistics are checked against bounds of a few standard errors.
"""

import json
import math

from dob_servo.core.errors import ConfigError
from dob_servo.core.signals import make_profile, Profile
import numpy as np
import pytest
from scipy import signal, stats

T = np.linspace(0.0, 5.0, 5001)


def sample(spec, t=T):
    """Return the profile of `spec` sampled at `t`."""
    return make_profile(spec).sample(t)


def test_none_and_constant():
    """'none' is 0; 'constant' is its offset (or amplitude) at all times."""
    np.testing.assert_array_equal(sample({'profile': 'none'}), np.zeros_like(T),
                                  err_msg='none must be zero')
    np.testing.assert_array_equal(sample({'profile': 'constant', 'offset': -0.3}),
                                  np.full_like(T, -0.3), err_msg='constant offset')
    np.testing.assert_array_equal(sample({'profile': 'constant', 'amplitude': 2.5}),
                                  np.full_like(T, 2.5), err_msg='constant from amplitude')
    assert isinstance(make_profile({}), Profile), 'an empty spec is the none profile'


def test_step_start_time_amplitude_offset():
    """Step: offset before start_time, offset + amplitude from start_time on (inclusive)."""
    spec = {'profile': 'step', 'amplitude': 0.5, 'start_time': 4.0, 'offset': 0.1}
    expected = np.where(T >= 4.0, 0.6, 0.1)
    np.testing.assert_allclose(sample(spec), expected, rtol=0.0, atol=1e-15,
                               err_msg='step 0.5 at 4 s on offset 0.1')
    profile = make_profile(spec)
    assert profile(4.0) == pytest.approx(0.6) and profile(4.0 - 1e-9) == 0.1, \
        'the step starts exactly at start_time'


@pytest.mark.parametrize('frequency_hz', [1.0, 2.0 * math.pi, 37.5])
def test_sine_in_hz_with_start_and_phase(frequency_hz):
    """Sine: offset + A sin(2 pi f (t - t0) + phase), f in Hz; offset only before t0."""
    spec = {'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': frequency_hz,
            'start_time': 0.25, 'offset': -1.0, 'phase': 0.3}
    expected = np.where(T >= 0.25,
                        -1.0 + 3.0 * np.sin(2.0 * np.pi * frequency_hz * (T - 0.25) + 0.3), -1.0)
    np.testing.assert_allclose(sample(spec), expected, rtol=0.0, atol=1e-12,
                               err_msg=f'sine at {frequency_hz} Hz')


def test_square_is_sign_of_sine():
    """Square: offset +- amplitude with the sine's sign, duty 50 %, +amplitude at zero."""
    spec = {'profile': 'square', 'amplitude': 2.0, 'frequency_hz': 2.0, 'offset': 0.5}
    t = (np.arange(20000) + 0.5) * 2.5e-4  # midpoints avoid the exact edges
    expected = 0.5 + 2.0 * signal.square(2.0 * np.pi * 2.0 * t)
    np.testing.assert_allclose(sample(spec, t), expected, rtol=0.0, atol=1e-15,
                               err_msg='square wave vs scipy.signal.square')
    assert make_profile(spec)(0.0) == 2.5, 'square starts high at t = 0'


def test_chirp_instantaneous_frequency():
    """Chirp f0 -> f1 over D: matches scipy.signal.chirp and f(t) = f0 + (f1 - f0) t / D."""
    f0, f1, duration = 0.5, 20.0, 4.0
    spec = {'profile': 'chirp', 'amplitude': 1.5, 'frequency_hz': f0,
            'end_frequency_hz': f1, 'duration': duration, 'start_time': 1.0}
    t = np.arange(0, 7.0, 1e-5)
    values = sample(spec, t)
    inside = (t >= 1.0) & (t <= 1.0 + duration)
    reference = 1.5 * signal.chirp(t[inside] - 1.0, f0, duration, f1, method='linear', phi=-90)
    np.testing.assert_allclose(values[inside], reference, rtol=0.0, atol=1e-9,
                               err_msg='chirp vs scipy.signal.chirp (linear)')
    # Instantaneous frequency from successive upward zero crossings (one period apart).
    tau = t - 1.0
    up = np.flatnonzero((values[:-1] < 0.0) & (values[1:] >= 0.0) & inside[1:])
    crossings = tau[up] - values[up] * (tau[up + 1] - tau[up]) / (values[up + 1] - values[up])
    midpoints = 0.5 * (crossings[1:] + crossings[:-1])
    measured = 1.0 / np.diff(crossings)
    np.testing.assert_allclose(measured, f0 + (f1 - f0) * midpoints / duration, rtol=2e-3,
                               err_msg='instantaneous frequency of the chirp')
    held = (t > 1.0 + duration + 0.2)
    phase_after = 2.0 * np.pi * (f0 * duration + (f1 - f0) * duration / 2.0
                                 + f1 * (tau[held] - duration))
    np.testing.assert_allclose(values[held], 1.5 * np.sin(phase_after), rtol=0.0, atol=1e-8,
                               err_msg='after the sweep the chirp continues at f1')
    np.testing.assert_array_equal(values[t < 1.0], 0.0, err_msg='zero before start_time')


def test_ramp_slope_and_start():
    """Ramp: offset + amplitude (t - t0) from t0 on; amplitude is the slope."""
    spec = {'profile': 'ramp', 'amplitude': 0.4, 'start_time': 1.0, 'offset': 0.2}
    expected = 0.2 + 0.4 * np.clip(T - 1.0, 0.0, None)
    np.testing.assert_allclose(sample(spec), expected, rtol=0.0, atol=1e-14, err_msg='ramp')
    assert make_profile(spec).derivative(3.0) == pytest.approx(0.4, rel=1e-6), \
        'ramp derivative equals its slope'


def noise_samples(seed, order, amplitude=1.0, n=20000):
    """Sample a noise profile at 1 ms steps, visiting the steps in the given order."""
    profile = make_profile({'profile': 'noise', 'amplitude': amplitude, 'seed': seed,
                            'hold_time': 1e-3})
    values = np.empty(n)
    for k in order:
        values[k] = profile(k * 1e-3)
    return values


def test_noise_is_seeded_and_order_independent():
    """Same seed -> same values in any call order (across 4096-sample blocks); seeds differ."""
    n = 10000
    forward = noise_samples(7, range(n), n=n)
    shuffled = noise_samples(7, np.random.default_rng(1).permutation(n), n=n)
    np.testing.assert_array_equal(forward, shuffled, err_msg='values depend on call order')
    np.testing.assert_array_equal(forward, noise_samples(7, range(n - 1, -1, -1), n=n),
                                  err_msg='reverse order differs')
    other = noise_samples(8, range(n), n=n)
    assert np.mean(forward == other) < 1e-3, 'different seeds give the same sequence'
    assert abs(np.corrcoef(forward, other)[0, 1]) < 4.0 / math.sqrt(n), \
        'different seeds give correlated sequences'


def test_noise_statistics_and_hold():
    """Noise: mean 0, std = amplitude within 4 standard errors; normal (KS); held per step."""
    n, amplitude = 20000, 0.3
    values = noise_samples(3, range(n), amplitude=amplitude)
    assert abs(np.mean(values)) < 4.0 * amplitude / math.sqrt(n), \
        f'mean {np.mean(values)} too far from 0'
    assert abs(np.std(values) / amplitude - 1.0) < 4.0 / math.sqrt(2.0 * n), \
        f'std {np.std(values)} vs amplitude {amplitude}'
    p_value = stats.kstest(values / amplitude, 'norm').pvalue
    assert p_value > 1e-3, f'not normal: KS p = {p_value}'
    lag1 = np.corrcoef(values[:-1], values[1:])[0, 1]
    assert abs(lag1) < 4.0 / math.sqrt(n), f'successive samples correlated ({lag1})'
    profile = make_profile({'profile': 'noise', 'seed': 3, 'hold_time': 0.01, 'offset': 2.0})
    inside = [profile(0.02 + j * 1e-3) for j in range(10)]
    assert len(set(inside)) == 1 and profile(0.03) != inside[0], \
        'a sample is held for hold_time, the next one differs'
    assert profile(0.0) - 2.0 == pytest.approx(noise_samples(3, [0], n=1)[0], abs=1e-15), \
        'offset is added; sample 0 depends on the seed only'


def test_sum_of_components_with_offset():
    """A sum adds its components (dicts or JSON text) and its own offset."""
    components = [{'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': 1.0},
                  {'profile': 'step', 'amplitude': 0.5, 'start_time': 2.0},
                  {'profile': 'ramp', 'amplitude': 0.1}]
    expected = (0.25 + np.sin(2.0 * np.pi * T) + np.where(T >= 2.0, 0.5, 0.0) + 0.1 * T)
    for given in (components, json.dumps(components)):
        got = sample({'profile': 'sum', 'components': given, 'offset': 0.25})
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12,
                                   err_msg=f'sum from {type(given).__name__}')


@pytest.mark.parametrize('spec, fragment', [
    ({'profile': 'triangle'}, 'unknown profile'),
    ({'profile': 'sine', 'amplitude': math.nan}, 'amplitude'),
    ({'profile': 'sine', 'frequency_hz': -1.0}, 'frequency_hz'),
    ({'profile': 'sine', 'frequency_hz': math.inf}, 'frequency_hz'),
    ({'profile': 'step', 'start_time': -1.0}, 'start_time'),
    ({'profile': 'step', 'offset': 'high'}, 'offset'),
    ({'profile': 'step', 'amplitude': True}, 'amplitude'),
    ({'profile': 'chirp', 'duration': 0.0}, 'duration'),
    ({'profile': 'chirp', 'end_frequency_hz': -2.0}, 'end_frequency_hz'),
    ({'profile': 'noise', 'seed': -1}, 'seed'),
    ({'profile': 'noise', 'seed': 1.5}, 'seed'),
    ({'profile': 'noise', 'seed': 'x'}, 'seed'),
    ({'profile': 'noise', 'seed': math.nan}, 'seed'),
    ({'profile': 'noise', 'seed': None}, 'seed'),
    ({'profile': 'noise', 'hold_time': 0.0}, 'hold_time'),
    ({'profile': 'sum', 'components': '[{"profile": "sine",'}, 'not valid JSON'),
    ({'profile': 'sum', 'components': '{"profile": "sine"}'}, 'list of profile settings'),
    ({'profile': 'sum', 'components': [1, 2]}, 'list of profile settings'),
    ({'profile': 'sum', 'components': []}, 'at least one component'),
    ({'profile': 'sum', 'components': [{'profile': 'sum', 'components': []}]}, 'another sum'),
    ({'profile': 'sum', 'components': [{'profile': 'sine', 'frequency_hz': -1}]},
     'frequency_hz'),
])
def test_bad_specs_raise_config_error(spec, fragment):
    """Invalid kinds, values and components raise ConfigError naming the problem."""
    with pytest.raises(ConfigError) as info:
        make_profile(spec)
    assert fragment in str(info.value), f'message {str(info.value)!r} should mention {fragment!r}'
    assert isinstance(info.value, ValueError), 'ConfigError must also be a ValueError'
