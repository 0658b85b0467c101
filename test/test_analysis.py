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
Tests of dob_servo.core.analysis against python-control and closed forms.

python-control (test-only dependency) builds the same loops with its own
transfer-function algebra (``minreal`` removes the common factors its products
create); its poles, frequency responses and time responses are the reference
(requirement 11a: closed-loop poles and |Y/D(j 2 pi 1 Hz)| to 1e-6 relative).
"""

import math

import control as ct
from dob_servo.core import analysis as an
from dob_servo.core.errors import ConfigError, ModelError
from dob_servo.core.lti import TransferFunction
import numpy as np
import pytest

RTOL = 1e-6


def ct_tf(model):
    """Convert a dob_servo model to a python-control transfer function."""
    return ct.tf(list(model.num), list(model.den))


def ct_models(derivative_tf=0.0):
    """Return python-control P, Pn, Q, C of the paper."""
    s = ct.tf('s')
    p = ct.tf([15.985, 18.75], [0.239, 10.107, 0.634, 0.00677])
    pn = ct.tf([1.53], [0.0254, 1.0, 0.0])
    q = ct.tf([1.0], [1e-6, 0.002, 1.0])
    if derivative_tf == 0.0:
        c = 10.0 + 40.0 / s + 0.2 * s
    else:
        c = 10.0 + 40.0 / s + 0.2 * s / (derivative_tf * s + 1.0)
    return p, pn, q, c


def ct_loops(derivative_tf=0.0):
    """Return python-control (T_ry, T_yd) without and with the DOB."""
    p, pn, q, c = ct_models(derivative_tf)
    gur = ct.minreal(p * pn / (pn + (p - pn) * q), verbose=False)
    gyd = ct.minreal(p * pn * (1 - q) / (pn + (p - pn) * q), verbose=False)
    without = (ct.feedback(c * p, 1), ct.feedback(p, c))
    with_dob = (ct.minreal(ct.feedback(c * gur, 1), verbose=False),
                ct.minreal(gyd / (1 + c * gur), verbose=False))
    return without, with_dob


def assert_same_poles(got, expected, what):
    """Pair the poles one to one (sorted) and compare each to RTOL of its magnitude."""
    got = np.sort_complex(np.asarray(got))
    expected = np.sort_complex(np.asarray(expected))
    assert got.size == expected.size, \
        f'{what}: {got.size} poles, python-control has {expected.size}: {got} vs {expected}'
    err = np.abs(got - expected) / np.abs(expected)
    assert np.all(err < RTOL), f'{what}: poles {got} differ from python-control {expected}'


@pytest.mark.parametrize('derivative_tf', [0.0, 5e-4, 0.01])
def test_closed_loop_poles_match_python_control(derivative_tf):
    """Requirement 11a: closed-loop poles with and without the DOB."""
    without, with_dob = an.paper_closed_loops(derivative_tf=derivative_tf)
    (ct_ry0, _), (ct_ry1, _) = ct_loops(derivative_tf)
    assert_same_poles(without.poles(), ct.poles(ct_ry0), f'PID, Tf={derivative_tf}')
    assert_same_poles(with_dob.poles(), ct.poles(ct_ry1), f'PID+DOB, Tf={derivative_tf}')
    assert without.is_stable() and with_dob.is_stable(), 'the paper loops are stable'
    assert not without.with_dob and with_dob.with_dob, 'with_dob flag'


def test_cancelled_mode_is_kept_when_tf_equals_tau():
    """
    With Tf = tau = 1 ms the mode at -1/tau cancels in T_ry but is a real internal mode.

    python-control's minreal drops it; the characteristic polynomial keeps it
    (s (tau s + 1) Den + Nc Np Nn (tau s + 1)^2 has the factor tau s + 1).
    """
    _, with_dob = an.paper_closed_loops(derivative_tf=1e-3)
    (_, _), (ct_ry1, _) = ct_loops(1e-3)
    poles = with_dob.poles()
    k = int(np.argmin(np.abs(poles + 1000.0)))
    assert abs(poles[k] + 1000.0) < 1e-6, f'expected a closed-loop pole at -1000, got {poles}'
    assert_same_poles(np.delete(poles, k), ct.poles(ct_ry1), 'PID+DOB, Tf=tau, minus -1/tau')
    assert abs(np.polyval(with_dob.t_ry.num, -1000.0)) < 1e-9 * np.max(np.abs(with_dob.t_ry.num)) \
        * 1000.0 ** (with_dob.t_ry.num.size - 1), 'T_ry has the matching zero at -1/tau'


def test_paper_pole_values():
    """The poles quoted in the brief (ideal derivative), to the printed digits."""
    without, with_dob = an.paper_closed_loops()
    assert_close = np.testing.assert_allclose
    assert_close(without.poles(), np.sort_complex([-40.88, -6.82 + 4.54j, -6.82 - 4.54j, -1.143]),
                 atol=0.01, err_msg='poles without DOB')
    assert_close(with_dob.poles(),
                 np.sort_complex([-1001.67 + 336.94j, -1001.67 - 336.94j, -36.55, -7.30 + 3.49j,
                                  -7.30 - 3.49j, -1.173]),
                 atol=0.01, err_msg='poles with DOB')


@pytest.mark.parametrize('derivative_tf', [0.0, 1e-3])
def test_disturbance_gain_at_1hz_matches_python_control(derivative_tf):
    """Requirement 11a: |Y/D(j 2 pi 1 Hz)| with and without the DOB."""
    without, with_dob = an.paper_closed_loops(derivative_tf=derivative_tf)
    (_, ct_yd0), (_, ct_yd1) = ct_loops(derivative_tf)
    w = 2.0 * math.pi
    for ours, ref, what in ((without.t_yd, ct_yd0, 'PID'), (with_dob.t_yd, ct_yd1, 'PID+DOB')):
        expected = abs(ref(1j * w))
        got = an.sine_amplitude(ours, 1.0, 1.0)
        assert got == pytest.approx(expected, rel=RTOL), \
            f'{what}: |Y/D(j2pi)| = {got}, python-control {expected} (Tf={derivative_tf})'
    if derivative_tf == 0.0:
        ratio, ratio_db = an.attenuation_ratio(without.t_yd, with_dob.t_yd, 1.0)
        expected = abs(ct_yd0(1j * w)) / abs(ct_yd1(1j * w))
        assert ratio == pytest.approx(expected, rel=RTOL), f'attenuation {ratio} vs {expected}'
        assert ratio == pytest.approx(84.48, abs=0.01), f'attenuation {ratio}, brief says 84.48'
        assert ratio_db == pytest.approx(20.0 * math.log10(expected), rel=RTOL), 'ratio in dB'


def test_reference_and_disturbance_paths_over_frequency():
    """T_ry and T_yd agree with python-control on a grid 0.01 Hz .. 1 kHz."""
    without, with_dob = an.paper_closed_loops()
    (ct_ry0, ct_yd0), (ct_ry1, ct_yd1) = ct_loops()
    omega = an.log_frequency_grid(0.01, 1000.0, points_per_decade=20)
    for ours, ref, what in ((without.t_ry, ct_ry0, 'T_ry PID'), (without.t_yd, ct_yd0, 'T_yd PID'),
                            (with_dob.t_ry, ct_ry1, 'T_ry DOB'),
                            (with_dob.t_yd, ct_yd1, 'T_yd DOB')):
        fr = an.frequency_response(ours, omega)
        expected = ref(1j * omega)
        np.testing.assert_allclose(fr.response, expected, rtol=RTOL,
                                   err_msg=f'{what} frequency response')
        np.testing.assert_allclose(fr.magnitude_db, 20 * np.log10(np.abs(expected)), atol=1e-5,
                                   err_msg=f'{what} magnitude in dB')
        wrapped = np.angle(np.exp(1j * (fr.phase - np.angle(expected))))
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-6, err_msg=f'{what} phase (mod 2 pi)')
        np.testing.assert_allclose(fr.phase_deg, np.degrees(fr.phase), rtol=1e-15,
                                   err_msg='phase_deg is the phase in degrees')
        np.testing.assert_allclose(fr.frequency_hz, omega / (2 * np.pi), rtol=1e-15,
                                   err_msg='frequency_hz = omega / 2 pi')
        assert np.all(np.abs(np.diff(fr.phase)) < np.pi), f'{what}: phase is not unwrapped'


def test_dob_loop_identities():
    """S_DOB / P + T_DOB = 1; Gyd = S_DOB; Gyn = -T_DOB; Gur as in eq. (1)."""
    m = an.paper_models()
    loop = an.dob_loop(m.plant, m.nominal, m.q)
    s = 1j * np.logspace(-3, 5, 41)
    p, pn, q = (m.plant.evaluate(s), m.nominal.evaluate(s), m.q.evaluate(s))
    e = pn + (p - pn) * q
    np.testing.assert_allclose(loop.gur.evaluate(s), p * pn / e, rtol=1e-9, err_msg='Gur')
    np.testing.assert_allclose(loop.gyd.evaluate(s), p * pn * (1 - q) / e, rtol=1e-9,
                               err_msg='Gyd')
    np.testing.assert_allclose(loop.gyn.evaluate(s), -p * q / e, rtol=1e-9, err_msg='Gyn')
    np.testing.assert_allclose(loop.s_dob.evaluate(s) / p + loop.t_dob.evaluate(s), 1.0,
                               rtol=1e-9, err_msg='S_DOB / P + T_DOB = 1')
    np.testing.assert_allclose(loop.t_dob.evaluate(s), -loop.gyn.evaluate(s), rtol=1e-15,
                               err_msg='T_DOB = -Gyn')
    cp, cpn, cq, _ = ct_models()
    ct_gur = ct.minreal(cp * cpn / (cpn + (cp - cpn) * cq), verbose=False)
    got, expected = np.sort_complex(loop.poles()), np.sort_complex(ct.poles(ct_gur))
    assert got.size == expected.size, f'inner-loop poles {got} vs python-control {expected}'
    np.testing.assert_allclose(got, expected, rtol=RTOL, atol=1e-9,
                               err_msg='inner-loop poles against python-control Gur')
    # The paper's Pn has an integrator and Q(0) = 1: Den(0) = 0, Gyd(0) finite.
    assert loop.characteristic[-1] == 0.0, 'inner loop keeps the integrator of Pn'
    assert math.isfinite(loop.gyd.dc_gain()), 'the s factor of Gyd is cancelled'


def test_dob_with_exact_model_reduces_to_nominal():
    """With P = Pn: Gur = Pn, T_DOB = Q, S_DOB = Pn (1 - Q)."""
    m = an.paper_models()
    loop = an.dob_loop(m.nominal, m.nominal, m.q)
    s = 1j * np.logspace(-2, 4, 25)
    pn, q = m.nominal.evaluate(s), m.q.evaluate(s)
    np.testing.assert_allclose(loop.gur.evaluate(s), pn, rtol=1e-9, err_msg='Gur = Pn')
    np.testing.assert_allclose(loop.t_dob.evaluate(s), q, rtol=1e-9, err_msg='T_DOB = Q')
    np.testing.assert_allclose(loop.s_dob.evaluate(s), pn * (1 - q), rtol=1e-9,
                               err_msg='S_DOB = Pn (1 - Q)')


def test_noise_path_matches_block_algebra():
    """T_yn = (Gyn - C Gur)/(1 + C Gur) with DOB, -CP/(1+CP) without."""
    m = an.paper_models()
    without, with_dob = an.paper_closed_loops()
    inner = an.dob_loop(m.plant, m.nominal, m.q)
    s = 1j * np.logspace(-2, 4, 25)
    c = m.controller.evaluate(s)
    p = m.plant.evaluate(s)
    gur, gyn = inner.gur.evaluate(s), inner.gyn.evaluate(s)
    np.testing.assert_allclose(with_dob.t_yn.evaluate(s), (gyn - c * gur) / (1 + c * gur),
                               rtol=1e-9, err_msg='noise path with DOB')
    np.testing.assert_allclose(without.t_yn.evaluate(s), -c * p / (1 + c * p), rtol=1e-9,
                               err_msg='noise path without DOB')


def test_step_peaks_match_python_control():
    """Step peak and peak time of T_ry against a dense python-control step response."""
    without, with_dob = an.paper_closed_loops()
    (ct_ry0, _), (ct_ry1, _) = ct_loops()
    t = np.linspace(0.0, 1.5, 150001)
    for ours, ref, what, quoted in ((without.t_ry, ct_ry0, 'PID', (1.20571, 0.243)),
                                    (with_dob.t_ry, ct_ry1, 'PID+DOB', (1.16456, 0.258))):
        y = ct.step_response(ref, T=t).outputs
        k = int(np.argmax(y))
        pred = an.step_peak(ours)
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
    without, with_dob = an.paper_closed_loops()
    (ct_ry0, ct_yd0), (ct_ry1, ct_yd1) = ct_loops()
    t = np.linspace(0.0, 3.0, 30001)
    r = np.ones_like(t)
    d = 3.0 * np.sin(2 * np.pi * t)
    for ours, ry, yd, what in ((without, ct_ry0, ct_yd0, 'PID'),
                               (with_dob, ct_ry1, ct_yd1, 'PID+DOB')):
        y = an.simulate_closed_loop(ours, t, r=r, d=d)
        expected = (ct.forced_response(ry, T=t, U=r).outputs
                    + ct.forced_response(yd, T=t, U=d).outputs)
        np.testing.assert_allclose(y, expected, rtol=0.0, atol=1e-7,
                                   err_msg=f'{what} continuous response')
        y_callable = an.simulate_closed_loop(ours, t, r=lambda tk: 1.0,
                                             d=lambda tk: 3.0 * math.sin(2 * math.pi * tk))
        np.testing.assert_allclose(y_callable, y, rtol=0.0, atol=1e-12,
                                   err_msg='callable signals give the same response')


def test_step_value_is_exact():
    """The matrix-exponential step equals the closed form of a first-order lag."""
    g = TransferFunction([2.0], [0.5, 1.0])
    t = np.array([0.0, 0.1, 0.5, 2.0])
    np.testing.assert_allclose(an.step_value(g, t), 2.0 * (1 - np.exp(-t / 0.5)), rtol=1e-12,
                               atol=1e-15, err_msg='step of 2/(0.5 s + 1)')
    assert an.step_value(g, 0.5) == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-12), \
        'scalar time gives a scalar'


def delta_q_dense(plant, nominal, q, omega):
    """|Delta Q| on a grid with python-control, Delta = P / Pn - 1."""
    delta_q = (ct_tf(plant) / ct_tf(nominal) - 1) * ct_tf(q)
    return np.abs(delta_q(1j * omega))


def test_hinf_norm_delta_q_paper():
    """||Delta Q||_inf of eq. (12) for the paper's models against a dense evaluation."""
    m = an.paper_models()
    result = an.hinf_norm_delta_q(m.plant, m.nominal, m.q)
    omega = np.logspace(-5, 5, 400001)
    dense = delta_q_dense(m.plant, m.nominal, m.q, omega)
    k = int(np.argmax(dense))
    assert result.norm == pytest.approx(dense[k], rel=1e-6), \
        f'norm {result.norm}, dense python-control {dense[k]}'
    assert result.norm >= dense[k] * (1 - 1e-12), 'refined peak below the dense grid maximum'
    assert result.omega == pytest.approx(omega[k], rel=1e-3), \
        f'peak at {result.omega} rad/s, dense grid {omega[k]}'
    assert result.norm == pytest.approx(18.339, abs=1e-3), f'norm {result.norm}, expected 18.339'
    assert result.omega == pytest.approx(0.02588, rel=1e-3), f'peak at {result.omega} rad/s'


def test_smallest_tau_paper_is_none_with_reason():
    """For the paper's models no practical tau passes eq. (12); the reason says why."""
    m = an.paper_models()
    result = an.smallest_tau(m.plant, m.nominal, 2, 2, tau_min=1e-5, tau_max=10.0)
    assert result.tau is None, f'no tau in [1e-5, 10] s passes, got {result.tau}'
    assert result.norm > 1.0, f'smallest norm seen {result.norm} must exceed 1'
    assert result.delta_stable, 'Delta = P/Pn - 1 is stable for the paper models'
    assert result.delta_dc == pytest.approx(1.0, rel=1e-12), '|Delta(0)| = 1'
    assert 'no tau' in result.reason and 'sufficient, not necessary' in result.reason, \
        f'reason should explain the failure: {result.reason!r}'
    dense = delta_q_dense(m.plant, m.nominal, m.q, np.logspace(-4, 4, 20001))
    assert np.max(dense) > 1.0, 'independent check: |Delta Q| > 1 somewhere at tau = 1 ms'


def test_smallest_tau_paper_extended_range():
    """Far beyond the paper's 1 ms only a Q slower than the plant itself passes."""
    m = an.paper_models()
    result = an.smallest_tau(m.plant, m.nominal, 2, 2, tau_min=1.0, tau_max=1e5)
    assert result.tau is not None and result.tau > 100.0, f'threshold tau {result.tau}'
    omega = np.concatenate(([1e-9], np.logspace(-8, 2, 200001)))
    at = an.umeno_hori(2, 2, result.tau)
    below = an.umeno_hori(2, 2, result.tau * 0.99)
    assert np.max(delta_q_dense(m.plant, m.nominal, at, omega)) <= 1.0 + 1e-8, \
        'at the returned tau the dense |Delta Q| stays <= 1'
    assert np.max(delta_q_dense(m.plant, m.nominal, below, omega)) > 1.0, \
        '1 % below the returned tau the test fails'


@pytest.mark.parametrize('a', [0.01, 0.2])
def test_smallest_tau_closed_form(a):
    """P = Pn (a s + 1): Delta Q = a s / (tau s + 1)^2, peak a / (2 tau) at 1/tau -> tau* = a/2."""
    pn = TransferFunction([1.53], [0.0254, 1.0, 0.0])
    p = TransferFunction(np.polymul([1.53], [a, 1.0]), [0.0254, 1.0, 0.0])
    result = an.smallest_tau(p, pn, 2, 2)
    assert result.tau == pytest.approx(a / 2, rel=1e-5), f'tau* {result.tau}, expected {a / 2}'
    assert result.omega == pytest.approx(2 / a, rel=1e-4), f'peak at {result.omega} rad/s'
    assert result.delta_stable, 'Delta = a s has no poles'
    norm = an.hinf_norm_delta_q(p, pn, an.umeno_hori(2, 2, a))
    assert norm.norm == pytest.approx(0.5, rel=1e-9), f'||Delta Q|| at tau = a is {norm.norm}'


def test_hinf_norm_limits_and_axis_poles():
    """DC and high-frequency limits count; a pole on the axis gives inf."""
    biproper = TransferFunction([3.0, 1.0], [1.0, 1.0])  # |G| rises from 1 to 3
    result = an.hinf_norm(biproper)
    assert result == (3.0, math.inf), f'biproper limit: {result}'
    lag = TransferFunction([2.0], [1.0, 1.0])
    assert an.hinf_norm(lag) == (2.0, 0.0), 'DC is the peak of a first-order lag'
    integrator = TransferFunction([1.0], [1.0, 0.0])
    assert an.hinf_norm(integrator).norm == math.inf, 'integrator has no finite norm'
    resonance = TransferFunction([1.0], [1.0, 0.0, 4.0])
    norm, omega = an.hinf_norm(resonance)
    assert norm == math.inf and omega == pytest.approx(2.0, rel=1e-12), \
        f'undamped pole at 2 rad/s, got {norm}, {omega}'


def test_rational_algebra():
    """Rational +, -, *, / and feedback against direct evaluation; cancellation lowers degree."""
    a = an.Rational([1.0, 2.0], [1.0, 3.0, 1.0])
    b = an.Rational([2.0, 0.0, 1.0], [1.0, 0.5])
    s = np.array([0.5j, 1.0 + 2.0j, 7.0j])
    av, bv = a.evaluate(s), b.evaluate(s)
    for got, expected, what in (((a + b).evaluate(s), av + bv, '+'),
                                ((a - b).evaluate(s), av - bv, '-'),
                                ((a * b).evaluate(s), av * bv, '*'),
                                ((a / b).evaluate(s), av / bv, '/'),
                                ((2.0 - a).evaluate(s), 2.0 - av, 'scalar -'),
                                (a.feedback(b).evaluate(s), av / (1 + av * bv), 'feedback')):
        np.testing.assert_allclose(got, expected, rtol=1e-12, err_msg=f'Rational {what}')
    assert not b.is_proper and b.relative_degree == -1, 'improper rational allowed'
    diff = an.Rational([1.0, 1.0], [1.0, 2.0]) - an.Rational([1.0, 0.0], [1.0, 2.0])
    np.testing.assert_array_equal(diff.num, [1.0], err_msg='(s+1 - s)/(s+2) has numerator 1')
    np.testing.assert_array_equal(an.poly_sub([0.1 + 0.2, 1.0], [0.3, 0.0]), [1.0],
                                  err_msg='rounding-level cancellation of the leading term')
    with pytest.raises(ModelError, match='improper'):
        b.to_transfer_function()


def test_pid_controller():
    """Ideal and filtered PID coefficients, evaluated against the parallel form."""
    s = np.array([0.3j, 5.0j, 1.0 + 1.0j])
    ideal = an.pid_controller(10.0, 40.0, 0.2)
    np.testing.assert_allclose(ideal.evaluate(s), 10.0 + 40.0 / s + 0.2 * s, rtol=1e-14,
                               err_msg='ideal PID')
    filtered = an.pid_controller(10.0, 40.0, 0.2, tf=0.01)
    np.testing.assert_allclose(filtered.evaluate(s), 10.0 + 40.0 / s + 0.2 * s / (0.01 * s + 1),
                               rtol=1e-14, err_msg='filtered PID')
    for kwargs, fragment in (({'tf': -1.0}, 'tf must be >= 0'), ({'kp': math.nan}, 'finite'),
                             ({'kd': 'x'}, 'number')):
        args = {'kp': 1.0, 'ki': 1.0, 'kd': 1.0, **kwargs}
        with pytest.raises(ConfigError, match=fragment):
            an.pid_controller(**args)


def test_bad_analysis_inputs():
    """Half a DOB, a non-increasing time vector, an improper model to simulate, a bad grid."""
    m = an.paper_models()
    with pytest.raises(ModelError, match='both nominal and q'):
        an.closed_loop(m.plant, m.controller, nominal=m.nominal)
    without, _ = an.paper_closed_loops()
    with pytest.raises(ConfigError, match='strictly increasing'):
        an.simulate_closed_loop(without, [0.0, 0.2, 0.1], r=1.0)
    with pytest.raises(ConfigError, match='non-finite'):
        an.simulate_closed_loop(without, [0.0, 0.1, 0.2], r=[1.0, math.nan, 1.0])
    with pytest.raises(ModelError, match='improper'):
        an.lsim(m.controller, [0.0, 0.1], [1.0, 1.0])
    with pytest.raises(ConfigError, match='f_min < f_max'):
        an.log_frequency_grid(10.0, 1.0)
    with pytest.raises(ConfigError, match='tau_min < tau_max'):
        an.smallest_tau(m.plant, m.nominal, tau_min=1.0, tau_max=0.1)


def test_unstable_loop_is_reported():
    """A negative proportional gain destabilises the loop; poles match python-control."""
    m = an.paper_models()
    c = an.pid_controller(-10.0, 40.0, 0.2)
    loop = an.closed_loop(m.plant, c)
    s = ct.tf('s')
    ref = ct.feedback((-10.0 + 40.0 / s + 0.2 * s) * ct_tf(m.plant), 1)
    assert_same_poles(loop.poles(), ct.poles(ref), 'Kp = -10')
    assert not loop.is_stable(), f'poles {loop.poles()} include the right half plane'
    assert an.paper_closed_loops()[1].is_stable(margin=1.0), 'DOB loop poles are left of -1'
    assert not an.paper_closed_loops()[1].is_stable(margin=1.2), 'slowest DOB pole is -1.173'
