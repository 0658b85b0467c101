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

"""Tests of dob_servo.core.timeresp against python-control and closed forms."""

import math

import control as ct
from control_reference import ct_loops, RTOL
from dob_servo.core import paper, timeresp
from dob_servo.core.errors import ConfigError, ModelError
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest


@pytest.mark.parametrize('derivative_tf', [0.0, 1e-3])
def test_disturbance_gain_at_1hz_matches_python_control(derivative_tf):
    """Requirement 11a: |Y/D(j 2 pi 1 Hz)| with and without the DOB."""
    without, with_dob = paper.paper_closed_loops(derivative_tf=derivative_tf)
    (_, ct_yd0), (_, ct_yd1) = ct_loops(derivative_tf)
    w = 2.0 * math.pi
    for ours, ref, what in ((without.t_yd, ct_yd0, 'PID'), (with_dob.t_yd, ct_yd1, 'PID+DOB')):
        expected = abs(ref(1j * w))
        got = timeresp.sine_amplitude(ours, 1.0, 1.0)
        assert got == pytest.approx(expected, rel=RTOL), \
            f'{what}: |Y/D(j2pi)| = {got}, python-control {expected} (Tf={derivative_tf})'
    if derivative_tf == 0.0:
        ratio, ratio_db = timeresp.attenuation_ratio(without.t_yd, with_dob.t_yd, 1.0)
        expected = abs(ct_yd0(1j * w)) / abs(ct_yd1(1j * w))
        assert ratio == pytest.approx(expected, rel=RTOL), f'attenuation {ratio} vs {expected}'
        assert ratio == pytest.approx(84.48, abs=0.01), f'attenuation {ratio}, brief says 84.48'
        assert ratio_db == pytest.approx(20.0 * math.log10(expected), rel=RTOL), 'ratio in dB'


def test_step_peaks_match_python_control():
    """Step peak and peak time of T_ry against a dense python-control step response."""
    without, with_dob = paper.paper_closed_loops()
    (ct_ry0, _), (ct_ry1, _) = ct_loops()
    t = np.linspace(0.0, 1.5, 150001)
    for ours, ref, what, quoted in ((without.t_ry, ct_ry0, 'PID', (1.20571, 0.243)),
                                    (with_dob.t_ry, ct_ry1, 'PID+DOB', (1.16456, 0.258))):
        y = ct.step_response(ref, T=t).outputs
        k = int(np.argmax(y))
        pred = timeresp.step_peak(ours)
        assert pred.peak == pytest.approx(y[k], rel=1e-7), \
            f'{what}: predicted peak {pred.peak}, python-control {y[k]}'
        assert pred.peak >= y[k] - 1e-12, f'{what}: the refined peak must not be below the grid'
        assert pred.peak_time == pytest.approx(t[k], abs=2e-5), \
            f'{what}: peak time {pred.peak_time}, python-control {t[k]}'
        assert (round(pred.peak, 5), round(pred.peak_time, 3)) == quoted, \
            f'{what}: {pred} vs the brief {quoted}'
        assert pred.final_value == pytest.approx(1.0, rel=1e-12), 'integral action: T_ry(0) = 1'
        assert pred.overshoot_percent == pytest.approx(100 * (pred.peak - 1.0), rel=1e-12), \
            'overshoot from peak and final value'


def test_simulate_closed_loop_matches_forced_response():
    """Continuous response to a step reference and a sine disturbance (superposition)."""
    without, with_dob = paper.paper_closed_loops()
    (ct_ry0, ct_yd0), (ct_ry1, ct_yd1) = ct_loops()
    t = np.linspace(0.0, 3.0, 30001)
    r = np.ones_like(t)
    d = 3.0 * np.sin(2 * np.pi * t)
    for ours, ry, yd, what in ((without, ct_ry0, ct_yd0, 'PID'),
                               (with_dob, ct_ry1, ct_yd1, 'PID+DOB')):
        y = timeresp.simulate_closed_loop(ours, t, r=r, d=d)
        expected = (ct.forced_response(ry, T=t, U=r).outputs
                    + ct.forced_response(yd, T=t, U=d).outputs)
        np.testing.assert_allclose(y, expected, rtol=0.0, atol=1e-7,
                                   err_msg=f'{what} continuous response')
        y_callable = timeresp.simulate_closed_loop(ours, t, r=lambda tk: 1.0,
                                                   d=lambda tk: 3.0 * math.sin(2 * math.pi * tk))
        np.testing.assert_allclose(y_callable, y, rtol=0.0, atol=1e-12,
                                   err_msg='callable signals give the same response')


def test_step_value_is_exact():
    """The matrix-exponential step equals the closed form of a first-order lag."""
    g = TransferFunction([2.0], [0.5, 1.0])
    t = np.array([0.0, 0.1, 0.5, 2.0])
    np.testing.assert_allclose(timeresp.step_value(g, t), 2.0 * (1 - np.exp(-t / 0.5)), rtol=1e-12,
                               atol=1e-15, err_msg='step of 2/(0.5 s + 1)')
    assert timeresp.step_value(g, 0.5) == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-12), \
        'scalar time gives a scalar'


def test_bad_time_response_inputs():
    """A non-increasing time vector, a non-finite signal, an improper model to simulate."""
    m = paper.paper_models()
    without, _ = paper.paper_closed_loops()
    with pytest.raises(ConfigError, match='strictly increasing'):
        timeresp.simulate_closed_loop(without, [0.0, 0.2, 0.1], r=1.0)
    with pytest.raises(ConfigError, match='non-finite'):
        timeresp.simulate_closed_loop(without, [0.0, 0.1, 0.2], r=[1.0, math.nan, 1.0])
    with pytest.raises(ModelError, match='improper'):
        timeresp.lsim(m.controller, [0.0, 0.1], [1.0, 1.0])
