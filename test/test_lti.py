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
Tests of dob_servo.core.lti: validation, discretisation invariants, runtime filter.

The discretisation checks follow scipy's ``TestC2dInvariants``: a ZOH model
reproduces the continuous step response at the sample instants, poles map as
z = exp(p dt) (ZOH) or by the bilinear map (Tustin), DC gains are preserved.
Continuous step responses come from closed forms (partial fractions).
"""

import math

from dob_servo.core.errors import ModelError
from dob_servo.core.lti import DiscreteStateSpace, StateSpaceFilter
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest
from scipy import signal

P_NUM = [15.985, 18.75]
P_DEN = [0.239, 10.107, 0.634, 0.00677]
PN_NUM = [1.53]
PN_DEN = [0.0254, 1.0, 0.0]
PN_T = 0.0254
PN_K = 1.53
DTS = [1e-4, 1e-3, 5e-3, 2e-2]


def plant_step_closed_form(t):
    """Step response of P (distinct real poles): G(0) + sum_i N(p_i)/(p_i D'(p_i)) e^(p_i t)."""
    poles = np.roots(P_DEN)
    assert np.all(np.abs(poles.imag) < 1e-12), 'P is expected to have real poles'
    poles = poles.real
    y = np.full_like(t, P_NUM[-1] / P_DEN[-1])
    dden = np.polyder(P_DEN)
    for p in poles:
        y += np.polyval(P_NUM, p) / (p * np.polyval(dden, p)) * np.exp(p * t)
    return y


def nominal_step_closed_form(t):
    """Step response of Pn = K / (s (T s + 1)): K (t - T (1 - exp(-t/T)))."""
    return PN_K * (t - PN_T * (1.0 - np.exp(-t / PN_T)))


@pytest.mark.parametrize('num, den, fragment', [
    ([1.0, math.nan], [1.0, 1.0], 'finite'),
    ([1.0], [1.0, math.inf], 'finite'),
    ([1.0, 2.0, 3.0], [1.0, 1.0], 'improper'),
    ([1.0], [0.0, 1.0, 1.0], 'leading denominator coefficient is zero'),
    ([0.0, 0.0], [1.0, 1.0], 'identically zero'),
    ([], [1.0, 1.0], 'no coefficients'),
    (['a'], [1.0, 1.0], 'must be numbers'),
])
def test_transfer_function_rejects_bad_models(num, den, fragment):
    """Every invalid model raises ModelError (a ValueError) naming the problem."""
    with pytest.raises(ModelError) as info:
        TransferFunction(num, den, name='G')
    assert fragment in str(info.value), \
        f'error message {str(info.value)!r} should mention {fragment!r}'
    assert isinstance(info.value, ValueError), 'ModelError must also be a ValueError'


def test_transfer_function_basic_properties():
    """Leading numerator zeros are stripped; degrees, DC gain and poles are right."""
    g = TransferFunction([0.0, 0.0, 2.0, 4.0], [1.0, 3.0, 2.0])
    np.testing.assert_array_equal(g.num, [2.0, 4.0], err_msg='leading zeros not stripped')
    assert g.relative_degree == 1, f'relative degree {g.relative_degree}, expected 1'
    assert g.order == 2, f'order {g.order}, expected 2'
    assert g.dc_gain() == pytest.approx(2.0, rel=1e-15), f'DC gain {g.dc_gain()} != 4/2'
    np.testing.assert_allclose(np.sort(g.poles().real), [-2.0, -1.0], rtol=1e-12,
                               err_msg='poles of s^2 + 3 s + 2')
    pn = TransferFunction(PN_NUM, PN_DEN)
    assert pn.dc_gain() == math.inf, 'a model with a pole at s = 0 has an infinite DC gain'
    s = np.array([0.3j, 2.0 + 1.0j])
    np.testing.assert_allclose(g.evaluate(s), (2.0 * s + 4.0) / ((s + 1.0) * (s + 2.0)),
                               rtol=1e-14, err_msg='evaluate(s) differs from the closed form')


@pytest.mark.parametrize('dt', DTS)
@pytest.mark.parametrize('which', ['plant', 'nominal'])
def test_zoh_is_step_invariant(which, dt):
    """ZOH discretisation reproduces the continuous step response at t = k dt."""
    if which == 'plant':
        tf, closed_form, horizon = TransferFunction(P_NUM, P_DEN), plant_step_closed_form, 2.0
    else:
        tf, closed_form, horizon = TransferFunction(PN_NUM, PN_DEN), nominal_step_closed_form, 2.0
    model = DiscreteStateSpace.from_tf(tf, dt, 'zoh')
    n = int(round(horizon / dt)) + 1
    t = np.arange(n) * dt
    _, y, _ = signal.dlsim((model.A, model.B, model.C, model.D, dt), np.ones(n), t)
    expected = closed_form(t)
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(
        y[:, 0], expected, rtol=0.0, atol=1e-10 * scale,
        err_msg=f'ZOH {which} step response (dt={dt}) is not the sampled continuous one')


@pytest.mark.parametrize('dt', DTS)
def test_discrete_poles_and_dc_gain(dt):
    """Poles map by exp(p dt) (ZOH, FOH) or (1 + p dt/2)/(1 - p dt/2) (Tustin); DC gain kept."""
    tf = TransferFunction(P_NUM, P_DEN)
    p = np.roots(P_DEN)
    expected = {'zoh': np.exp(p * dt), 'foh': np.exp(p * dt),
                'tustin': (1.0 + p * dt / 2.0) / (1.0 - p * dt / 2.0)}
    for method, poles in expected.items():
        model = DiscreteStateSpace.from_tf(tf, dt, method)
        assert model.method == method and model.dt == dt, 'method / dt not recorded'
        got = np.sort_complex(np.linalg.eigvals(model.A))
        np.testing.assert_allclose(got, np.sort_complex(poles), rtol=1e-9,
                                   err_msg=f'{method} poles at dt={dt}')
        dc = (model.C @ np.linalg.solve(np.eye(model.order) - model.A, model.B) + model.D)[0, 0]
        assert dc == pytest.approx(tf.dc_gain(), rel=1e-8), \
            f'{method} DC gain {dc} != continuous {tf.dc_gain()} at dt={dt}'


def test_tustin_matches_prewarped_frequency_response():
    """Tustin: H_d(exp(j w dt)) = H_c(j (2/dt) tan(w dt / 2))."""
    dt = 1e-3
    tf = TransferFunction(P_NUM, P_DEN)
    model = DiscreteStateSpace.from_tf(tf, dt, 'tustin')
    omega = np.array([0.1, 3.0, 60.0, 900.0])
    z = np.exp(1j * omega * dt)
    hd = np.array([(model.C @ np.linalg.solve(zk * np.eye(model.order) - model.A, model.B)
                    + model.D)[0, 0] for zk in z])
    hc = tf.frequency_response(2.0 / dt * np.tan(omega * dt / 2.0))
    np.testing.assert_allclose(hd, hc, rtol=1e-8, err_msg='Tustin frequency warping')


def test_discretisation_rejects_bad_arguments():
    """Unknown methods and non-positive sample times raise ModelError."""
    tf = TransferFunction(PN_NUM, PN_DEN)
    with pytest.raises(ModelError, match='unknown discretisation method'):
        DiscreteStateSpace.from_tf(tf, 1e-3, 'euler')
    for dt in (0.0, -1e-3, math.inf, math.nan):
        with pytest.raises(ModelError, match='sample time'):
            DiscreteStateSpace.from_tf(tf, dt)


@pytest.mark.parametrize('method', ['zoh', 'tustin'])
def test_state_space_filter_matches_dlsim(method):
    """StateSpaceFilter.step over a random input equals scipy.signal.dlsim."""
    # Q Pn^-1 of the paper (biproper after Tustin, so the feed-through is exercised).
    tf = TransferFunction(np.polymul([1.0], PN_DEN), np.polymul([1e-6, 2e-3, 1.0], PN_NUM))
    dt = 1e-3
    model = DiscreteStateSpace.from_tf(tf, dt, method)
    rng = np.random.default_rng(7)
    u = rng.normal(size=500)
    _, expected, _ = signal.dlsim((model.A, model.B, model.C, model.D, dt), u)
    filt = StateSpaceFilter(model)
    got = np.array([filt.step(uk) for uk in u])
    scale = np.max(np.abs(expected))
    np.testing.assert_allclose(got, expected[:, 0], rtol=0.0, atol=1e-12 * scale,
                               err_msg=f'StateSpaceFilter ({method}) differs from dlsim')


def test_state_space_filter_output_is_pure_and_reset_works():
    """output() leaves the state alone; reset() restores zeros or a given state."""
    model = DiscreteStateSpace.from_tf(TransferFunction(P_NUM, P_DEN), 1e-3, 'zoh')
    filt = StateSpaceFilter(model)
    for _ in range(5):
        filt.advance(1.0)
    before = filt.state
    first = filt.output(2.0)
    second = filt.output(2.0)
    np.testing.assert_array_equal(filt.state, before, err_msg='output() changed the state')
    assert first == second, 'output() is not repeatable'
    filt.reset()
    np.testing.assert_array_equal(filt.state, np.zeros(model.order), err_msg='reset to zeros')
    filt.reset(before)
    np.testing.assert_array_equal(filt.state, before, err_msg='reset to a given state')
    with pytest.raises(ModelError, match='initial state'):
        filt.reset([1.0])
    with pytest.raises(ModelError, match='initial state'):
        filt.reset([math.nan] * model.order)
