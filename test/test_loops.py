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
Tests of dob_servo.core.loops (and the paper's loops) against python-control and block algebra.

See control_reference for the python-control models.
"""

import math

import control as ct
from control_reference import assert_same_poles, ct_loops, ct_models, ct_tf, RTOL
from dob_servo.core import loops, paper
from dob_servo.core.errors import ConfigError, ModelError
import numpy as np
import pytest


@pytest.mark.parametrize('derivative_tf', [0.0, 5e-4, 0.01])
def test_closed_loop_poles_match_python_control(derivative_tf):
    """Requirement 11a: closed-loop poles with and without the DOB."""
    without, with_dob = paper.paper_closed_loops(derivative_tf=derivative_tf)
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
    _, with_dob = paper.paper_closed_loops(derivative_tf=1e-3)
    (_, _), (ct_ry1, _) = ct_loops(1e-3)
    poles = with_dob.poles()
    k = int(np.argmin(np.abs(poles + 1000.0)))
    assert abs(poles[k] + 1000.0) < 1e-6, f'expected a closed-loop pole at -1000, got {poles}'
    assert_same_poles(np.delete(poles, k), ct.poles(ct_ry1), 'PID+DOB, Tf=tau, minus -1/tau')
    assert abs(np.polyval(with_dob.t_ry.num, -1000.0)) < 1e-9 * np.max(np.abs(with_dob.t_ry.num)) \
        * 1000.0 ** (with_dob.t_ry.num.size - 1), 'T_ry has the matching zero at -1/tau'


def test_paper_pole_values():
    """The poles quoted in the brief (ideal derivative), to the printed digits."""
    without, with_dob = paper.paper_closed_loops()
    assert_close = np.testing.assert_allclose
    assert_close(without.poles(), np.sort_complex([-40.88, -6.82 + 4.54j, -6.82 - 4.54j, -1.143]),
                 atol=0.01, err_msg='poles without DOB')
    assert_close(with_dob.poles(),
                 np.sort_complex([-1001.67 + 336.94j, -1001.67 - 336.94j, -36.55, -7.30 + 3.49j,
                                  -7.30 - 3.49j, -1.173]),
                 atol=0.01, err_msg='poles with DOB')


def test_dob_loop_identities():
    """S_DOB / P + T_DOB = 1; Gyd = S_DOB; Gyn = -T_DOB; Gur as in eq. (1)."""
    m = paper.paper_models()
    loop = loops.dob_loop(m.plant, m.nominal, m.q)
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
    m = paper.paper_models()
    loop = loops.dob_loop(m.nominal, m.nominal, m.q)
    s = 1j * np.logspace(-2, 4, 25)
    pn, q = m.nominal.evaluate(s), m.q.evaluate(s)
    np.testing.assert_allclose(loop.gur.evaluate(s), pn, rtol=1e-9, err_msg='Gur = Pn')
    np.testing.assert_allclose(loop.t_dob.evaluate(s), q, rtol=1e-9, err_msg='T_DOB = Q')
    np.testing.assert_allclose(loop.s_dob.evaluate(s), pn * (1 - q), rtol=1e-9,
                               err_msg='S_DOB = Pn (1 - Q)')


def test_noise_path_matches_block_algebra():
    """T_yn = (Gyn - C Gur)/(1 + C Gur) with DOB, -CP/(1+CP) without."""
    m = paper.paper_models()
    without, with_dob = paper.paper_closed_loops()
    inner = loops.dob_loop(m.plant, m.nominal, m.q)
    s = 1j * np.logspace(-2, 4, 25)
    c = m.controller.evaluate(s)
    p = m.plant.evaluate(s)
    gur, gyn = inner.gur.evaluate(s), inner.gyn.evaluate(s)
    np.testing.assert_allclose(with_dob.t_yn.evaluate(s), (gyn - c * gur) / (1 + c * gur),
                               rtol=1e-9, err_msg='noise path with DOB')
    np.testing.assert_allclose(without.t_yn.evaluate(s), -c * p / (1 + c * p), rtol=1e-9,
                               err_msg='noise path without DOB')


def test_pid_controller():
    """Ideal and filtered PID coefficients, evaluated against the parallel form."""
    s = np.array([0.3j, 5.0j, 1.0 + 1.0j])
    ideal = loops.pid_controller(10.0, 40.0, 0.2)
    np.testing.assert_allclose(ideal.evaluate(s), 10.0 + 40.0 / s + 0.2 * s, rtol=1e-14,
                               err_msg='ideal PID')
    filtered = loops.pid_controller(10.0, 40.0, 0.2, tf=0.01)
    np.testing.assert_allclose(filtered.evaluate(s), 10.0 + 40.0 / s + 0.2 * s / (0.01 * s + 1),
                               rtol=1e-14, err_msg='filtered PID')
    for kwargs, fragment in (({'tf': -1.0}, 'tf must be >= 0'), ({'kp': math.nan}, 'finite'),
                             ({'kd': 'x'}, 'number')):
        args = {'kp': 1.0, 'ki': 1.0, 'kd': 1.0, **kwargs}
        with pytest.raises(ConfigError, match=fragment):
            loops.pid_controller(**args)


def test_unstable_loop_is_reported():
    """A negative proportional gain destabilises the loop; poles match python-control."""
    m = paper.paper_models()
    c = loops.pid_controller(-10.0, 40.0, 0.2)
    loop = loops.closed_loop(m.plant, c)
    s = ct.tf('s')
    ref = ct.feedback((-10.0 + 40.0 / s + 0.2 * s) * ct_tf(m.plant), 1)
    assert_same_poles(loop.poles(), ct.poles(ref), 'Kp = -10')
    assert not loop.is_stable(), f'poles {loop.poles()} include the right half plane'
    assert paper.paper_closed_loops()[1].is_stable(margin=1.0), 'DOB loop poles are left of -1'
    assert not paper.paper_closed_loops()[1].is_stable(margin=1.2), 'slowest DOB pole is -1.173'


def test_half_a_dob_is_refused():
    """closed_loop needs both Pn and Q, or neither."""
    m = paper.paper_models()
    with pytest.raises(ModelError, match='both nominal and q'):
        loops.closed_loop(m.plant, m.controller, nominal=m.nominal)
