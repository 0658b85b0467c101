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
Tests of dob_servo.core.metrics on signals with closed-form figures.

Tolerances: crossing times are interpolated linearly, so a 1e-4 s grid gives
errors of order dt^2 |y''| / |y'| (well below 1e-6 s here); trapezoid
integrals err by O(dt^2).
"""

import math

from dob_servo.core import metrics
from dob_servo.core.errors import ConfigError
import numpy as np
import pytest
from scipy import optimize

DT = 1e-4


def first_order(t, time_constant, t_step=0.0, gain=1.0):
    """Return gain (1 - exp(-(t - t_step)/T)) for t >= t_step, 0 before."""
    x = np.clip(t - t_step, 0.0, None)
    return gain * (1.0 - np.exp(-x / time_constant))


def second_order(t, zeta, wn):
    """Return the unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    phi = math.acos(zeta)
    return 1.0 - np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * t + phi)


@pytest.mark.parametrize('time_constant', [0.05, 0.3])
@pytest.mark.parametrize('t_step', [0.0, 0.5])
def test_first_order_rise_and_settling(time_constant, t_step):
    """1 - exp(-t/T): 10-90 % rise T ln 9, 2 % settling T ln 50, 5 % T ln 20, no overshoot."""
    t = np.arange(0.0, t_step + 12 * time_constant, DT)
    y = first_order(t, time_constant, t_step)
    rise = metrics.rise_time(t, y, t_step=t_step, initial=0.0, final=1.0)
    assert rise == pytest.approx(time_constant * math.log(9.0), abs=1e-6), \
        f'rise time {rise}, expected T ln 9 = {time_constant * math.log(9.0)}'
    settle = metrics.settling_time(t, y, t_step=t_step, initial=0.0, final=1.0)
    assert settle == pytest.approx(time_constant * math.log(50.0), abs=1e-6), \
        f'2 % settling {settle}, expected T ln 50 = {time_constant * math.log(50.0)}'
    settle5 = metrics.settling_time(t, y, t_step=t_step, initial=0.0, final=1.0, band=0.05)
    assert settle5 == pytest.approx(time_constant * math.log(20.0), abs=1e-6), \
        f'5 % settling {settle5}, expected T ln 20'
    assert metrics.overshoot(t, y, t_step=t_step, initial=0.0, final=1.0) == 0.0, \
        'a first-order lag does not overshoot'


def test_negative_step_is_handled_by_direction():
    """A step down of -2 has the same rise and settling times as the step up."""
    time_constant = 0.1
    t = np.arange(0.0, 2.0, DT)
    y = first_order(t, time_constant, gain=-2.0)
    rise = metrics.rise_time(t, y, initial=0.0, final=-2.0)
    assert rise == pytest.approx(time_constant * math.log(9.0), abs=1e-6), f'rise {rise}'
    settle = metrics.settling_time(t, y, initial=0.0, final=-2.0)
    assert settle == pytest.approx(time_constant * math.log(50.0), abs=1e-6), f'settle {settle}'


@pytest.mark.parametrize('zeta', [0.2, 0.45, 0.7])
def test_second_order_overshoot_and_peak(zeta):
    """Overshoot 100 exp(-zeta pi / sqrt(1 - zeta^2)) at t_p = pi / wd."""
    wn = 12.0
    t = np.arange(0.0, 3.0, DT)
    y = second_order(t, zeta, wn)
    expected_os = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))
    os_ = metrics.overshoot(t, y, initial=0.0, final=1.0)
    # The sampled maximum misses the true peak by at most ~ y'' dt^2 / 8 (relative ~1e-6).
    assert os_ == pytest.approx(expected_os, abs=1e-5), \
        f'overshoot {os_} %, expected {expected_os} % (zeta={zeta})'
    value, time = metrics.peak(t, y, initial=0.0, final=1.0)
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    assert time == pytest.approx(math.pi / wd, abs=DT), f'peak time {time}, expected pi/wd'
    assert value == pytest.approx(1.0 + expected_os / 100.0, abs=1e-7), f'peak value {value}'
    # 10-90 % rise from the closed form by root finding.
    t10 = optimize.brentq(lambda x: second_order(np.array([x]), zeta, wn)[0] - 0.1, 0.0,
                          math.pi / wd)
    t90 = optimize.brentq(lambda x: second_order(np.array([x]), zeta, wn)[0] - 0.9, 0.0,
                          math.pi / wd)
    rise = metrics.rise_time(t, y, initial=0.0, final=1.0)
    assert rise == pytest.approx(t90 - t10, abs=1e-6), f'rise {rise}, expected {t90 - t10}'


def test_integral_criteria_known_values():
    """Check IAE of sin over a period = 4, ISE = pi, ITAE of 1 = L^2/2, RMS of sin = 1/sqrt2."""
    t = np.linspace(0.0, 2.0 * math.pi, 200001)
    e = np.sin(t)
    assert metrics.iae(t, e) == pytest.approx(4.0, abs=1e-8), 'IAE of sin over [0, 2 pi]'
    assert metrics.ise(t, e) == pytest.approx(math.pi, abs=1e-8), 'ISE of sin over [0, 2 pi]'
    assert metrics.rms(t, e) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-9), 'RMS of sin'
    t = np.linspace(1.0, 4.0, 3001)
    assert metrics.itae(t, np.ones_like(t)) == pytest.approx(4.5, rel=1e-12), \
        'ITAE of 1 over 3 s measured from t[0] is 9/2'
    assert metrics.itae(t, np.ones_like(t), t0=0.0) == pytest.approx(7.5, rel=1e-12), \
        'ITAE of 1 over [1, 4] from t0 = 0 is (16 - 1)/2'
    t = np.linspace(0.0, 5.0, 50001)
    assert metrics.iae(t, -np.exp(-t)) == pytest.approx(1.0 - math.exp(-5.0), abs=1e-8), \
        'IAE of -exp(-t) over [0, 5]'


def test_step_metrics_grouping():
    """step_metrics of a first-order lag: every documented key, closed-form values."""
    time_constant = 0.2
    t = np.arange(0.0, 4.0 + DT / 2, DT)
    y = first_order(t, time_constant)
    m = metrics.step_metrics(t, y, reference=1.0, t_end=3.0)
    d = m.as_dict()
    assert set(d) == {'rise_time', 'peak', 'peak_time', 'overshoot', 'settling_time',
                      'steady_state_error', 'iae', 'ise', 'itae', 'band'}, f'keys {sorted(d)}'
    assert d['rise_time'] == pytest.approx(time_constant * math.log(9.0), abs=1e-6), 'rise'
    assert d['settling_time'] == pytest.approx(time_constant * math.log(50.0), abs=1e-6), 'ts'
    assert d['overshoot'] == 0.0, 'no overshoot'
    assert d['peak_time'] == pytest.approx(3.0, abs=DT), 'monotone: the peak is the window end'
    # e = exp(-t/T): IAE over [0, 3] = T (1 - exp(-3/T)); sse = mean over [2.7, 3].
    assert d['iae'] == pytest.approx(time_constant * (1 - math.exp(-3.0 / time_constant)),
                                     abs=1e-8), 'IAE of the step error'
    assert d['ise'] == pytest.approx(time_constant / 2 * (1 - math.exp(-6.0 / time_constant)),
                                     abs=1e-8), 'ISE of the step error'
    sse = time_constant / 0.3 * (math.exp(-2.7 / time_constant) - math.exp(-3.0 / time_constant))
    assert d['steady_state_error'] == pytest.approx(sse, rel=1e-6), 'steady-state error'
    assert d['band'] == 0.02, 'default band 2 %'


def test_never_reached_and_never_settled_are_inf():
    """A response stuck at 50 % never rises to 90 %; an oscillation never settles."""
    t = np.arange(0.0, 1.0, 1e-3)
    half = first_order(t, 0.05, gain=0.5)
    assert metrics.rise_time(t, half, initial=0.0, final=1.0) == math.inf, 'rise never reached'
    assert metrics.settling_time(t, half, initial=0.0, final=1.0) == math.inf, 'never settles'
    ringing = 1.0 + 0.1 * np.sin(40.0 * t)
    assert metrics.settling_time(t, ringing, initial=0.0, final=1.0) == math.inf, \
        'a sustained 10 % oscillation never enters a 2 % band'


def test_sine_fit_recovers_amplitude():
    """Least-squares fit over whole periods recovers amplitude, phase, offset exactly."""
    f = 1.0
    t = np.arange(0.0, 8.0 + 1e-3 / 2, 1e-3)
    transient = 0.8 * np.exp(-t / 0.3)
    y = 0.3 + 2.5 * np.sin(2 * np.pi * f * t + 0.7) + 0.4 * np.sin(2 * np.pi * 3 * f * t) \
        + transient
    fit = metrics.fit_sine(t, y, f, t_min=4.0)
    assert fit.amplitude == pytest.approx(2.5, abs=1e-6), f'amplitude {fit.amplitude}'
    assert fit.phase == pytest.approx(0.7, abs=1e-6), f'phase {fit.phase}'
    assert fit.offset == pytest.approx(0.3, abs=1e-6), f'offset {fit.offset}'
    assert fit.residual_rms == pytest.approx(0.4 / math.sqrt(2), rel=1e-3), \
        'the 3rd harmonic stays in the residual'
    assert fit.end - fit.start == pytest.approx(4.0, abs=2e-3), 'four whole periods used'
    pure = 2.5 * np.sin(2 * np.pi * f * t)
    fit_pure = metrics.fit_sine(t, pure, f, periods=2)
    assert fit_pure.half_peak_to_peak == pytest.approx(2.5, rel=1e-6), 'half peak-to-peak'
    assert fit_pure.amplitude == pytest.approx(2.5, rel=1e-9), 'pure sine amplitude'
    assert fit_pure.start == pytest.approx(6.0, abs=1e-9), 'last two periods'


def test_sine_fit_with_noise_is_unbiased():
    """White noise of sigma 0.05: amplitude error within 5 sigma sqrt(2/n)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 5.0, 1e-3)
    y = 0.01 * np.sin(2 * np.pi * 2.0 * t + 1.0) + rng.normal(scale=0.05, size=t.size)
    fit = metrics.fit_sine(t, y, 2.0)
    bound = 5 * 0.05 * math.sqrt(2.0 / t.size)
    assert abs(fit.amplitude - 0.01) < bound, f'amplitude {fit.amplitude}, bound {bound}'


def test_disturbance_metrics_closed_form():
    """Check y = 1 + A x exp(-x), x = (t - t_d)/T: peak A/e, closed-form RMS, recovery."""
    amp, tc, t_d, window = 0.5, 0.1, 4.0, 2.0
    t = np.arange(0.0, 8.0, DT)
    x = np.clip((t - t_d) / tc, 0.0, None)
    y = 1.0 + amp * x * np.exp(-x)
    m = metrics.disturbance_metrics(t, y, t_d, window)
    assert m.baseline == pytest.approx(1.0, abs=1e-15), 'pre-disturbance baseline'
    assert m.peak_deviation == pytest.approx(amp / math.e, rel=1e-7), 'peak A / e'
    ell = window / tc
    integral = 0.25 - math.exp(-2 * ell) * (ell ** 2 / 2 + ell / 2 + 0.25)
    expected_rms = math.sqrt(amp ** 2 * tc * integral / window)
    assert m.rms_deviation == pytest.approx(expected_rms, rel=1e-6), 'RMS of A x exp(-x)'
    assert m.iae == pytest.approx(amp * tc * (1 - math.exp(-ell) * (1 + ell)), rel=1e-6), \
        'IAE = A T (1 - e^-L (1 + L))'
    x_rec = optimize.brentq(lambda v: v * math.exp(-v) - 0.02 / math.e, 1.0, 20.0)
    assert m.recovery_time == pytest.approx(x_rec * tc, abs=2 * DT), \
        f'recovery {m.recovery_time}, expected {x_rec * tc}'
    peak, rms, base = metrics.deviation_after(t, y, t_d, window, baseline=0.0)
    assert base == 0.0 and peak == pytest.approx(1.0 + amp / math.e, rel=1e-7), \
        'deviation from a given baseline'


def test_disturbance_metrics_sine():
    """A sine disturbance response: the fit inside the window gives its amplitude."""
    t = np.arange(0.0, 8.0, 1e-3)
    y = np.where(t >= 2.0, 0.003 * np.sin(2 * np.pi * (t - 2.0)), 0.0)
    m = metrics.disturbance_metrics(t, y, 2.0, 6.0, baseline=0.0, frequency_hz=1.0)
    assert m.sine.amplitude == pytest.approx(0.003, rel=1e-6), f'amplitude {m.sine.amplitude}'
    assert m.peak_deviation == pytest.approx(0.003, rel=1e-5), 'peak deviation'
    assert m.as_dict()['sine']['amplitude'] == m.sine.amplitude, 'nested as_dict'


def test_tracking_effort_saturation_attenuation():
    """Tracking error of a 10 % scaled sine; effort peak/RMS; saturated time; ratio in dB."""
    t = np.arange(0.0, 1.0 + 1e-5, 1e-4)
    r = np.sin(2 * np.pi * t)
    y = 0.9 * r
    m = metrics.tracking_metrics(t, r, y)
    assert m.max_error == pytest.approx(0.1, rel=1e-6), 'max |e|'
    assert m.rms_error == pytest.approx(0.1 / math.sqrt(2), rel=1e-6), 'RMS e'
    assert m.iae == pytest.approx(0.1 * 2 / math.pi, rel=1e-6), 'IAE of 0.1 |sin|'
    assert m.ise == pytest.approx(0.01 / 2, rel=1e-6), 'ISE of 0.1 sin'
    peak, rms = metrics.control_effort(t, 2.0 * r)
    assert peak == pytest.approx(2.0, rel=1e-6) and rms == pytest.approx(math.sqrt(2), rel=1e-6), \
        f'effort peak {peak}, RMS {rms}'
    ts = np.arange(1000) * 1e-3
    flags = np.zeros(1000, dtype=bool)
    flags[100:350] = True
    seconds, fraction = metrics.time_in_saturation(ts, flags)
    assert seconds == pytest.approx(0.25, abs=1e-12), f'saturated {seconds} s'
    assert fraction == pytest.approx(0.25, abs=1e-12), f'fraction {fraction}'
    assert metrics.time_in_saturation(ts, flags.astype(int))[0] == pytest.approx(0.25), '0/1'
    ratio, db = metrics.attenuation(3.0, 0.03)
    assert ratio == pytest.approx(100.0, rel=1e-12) and db == pytest.approx(40.0, rel=1e-12), \
        f'attenuation {ratio}, {db} dB'


@pytest.mark.parametrize('call, fragment', [
    (lambda: metrics.iae([0.0, 1.0], [0.0, math.nan]), 'non-finite'),
    (lambda: metrics.iae([], []), 'empty'),
    (lambda: metrics.iae([0.0, 1.0, 2.0], [0.0, 1.0]), 'shape'),
    (lambda: metrics.iae([0.0, 1.0, 1.0], [0.0, 1.0, 2.0]), 'strictly increasing'),
    (lambda: metrics.iae([[0.0, 1.0]], [[0.0, 1.0]]), '1-D'),
    (lambda: metrics.iae([0.0], [1.0]), 'at least 2'),
    (lambda: metrics.rise_time([0.0, 1.0], [1.0, 1.0]), 'final != initial'),
    (lambda: metrics.settling_time([0.0, 1.0], [0.0, 1.0], band=0.0), 'band'),
    (lambda: metrics.rise_time([0.0, 1.0], [0.0, 1.0], low=0.9, high=0.1), 'low < high'),
    (lambda: metrics.step_metrics([0.0, 1.0, 2.0], [0.0, 1.0, 1.0], t_step=5.0), 'window'),
    (lambda: metrics.fit_sine(np.arange(0.0, 1.5, 0.01), np.zeros(150), 1.0, periods=2),
     'whole period'),
    (lambda: metrics.fit_sine([0.0, 1.0], [0.0, 1.0], -1.0), 'frequency'),
    (lambda: metrics.time_in_saturation([0.0, 1.0], [0.5, 1.0]), 'boolean'),
    (lambda: metrics.attenuation(1.0, 0.0), 'amplitude with'),
    (lambda: metrics.deviation_after([1.0, 2.0], [0.0, 0.0], 1.0, 1.0), 'before the disturbance'),
])
def test_bad_inputs_raise_config_error(call, fragment):
    """NaN, empty, mismatched or meaningless inputs raise ConfigError with a clear message."""
    with pytest.raises(ConfigError) as info:
        call()
    assert fragment in str(info.value), f'{str(info.value)!r} should mention {fragment!r}'
