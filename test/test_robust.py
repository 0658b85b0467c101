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

"""Tests of dob_servo.core.robust: H-infinity norms and the small-gain test of eq. (12)."""

import math

from control_reference import delta_q_dense
from dob_servo.core import paper, qfilter, robust
from dob_servo.core.errors import ConfigError
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest


def test_hinf_norm_delta_q_paper():
    """||Delta Q||_inf of eq. (12) for the paper's models against a dense evaluation."""
    m = paper.paper_models()
    result = robust.hinf_norm_delta_q(m.plant, m.nominal, m.q)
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
    m = paper.paper_models()
    result = robust.smallest_tau(m.plant, m.nominal, 2, 2, tau_min=1e-5, tau_max=10.0)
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
    m = paper.paper_models()
    result = robust.smallest_tau(m.plant, m.nominal, 2, 2, tau_min=1.0, tau_max=1e5)
    assert result.tau is not None and result.tau > 100.0, f'threshold tau {result.tau}'
    omega = np.concatenate(([1e-9], np.logspace(-8, 2, 200001)))
    at = qfilter.umeno_hori(2, 2, result.tau)
    below = qfilter.umeno_hori(2, 2, result.tau * 0.99)
    assert np.max(delta_q_dense(m.plant, m.nominal, at, omega)) <= 1.0 + 1e-8, \
        'at the returned tau the dense |Delta Q| stays <= 1'
    assert np.max(delta_q_dense(m.plant, m.nominal, below, omega)) > 1.0, \
        '1 % below the returned tau the test fails'


@pytest.mark.parametrize('a', [0.01, 0.2])
def test_smallest_tau_closed_form(a):
    """P = Pn (a s + 1): Delta Q = a s / (tau s + 1)^2, peak a / (2 tau) at 1/tau -> tau* = a/2."""
    pn = TransferFunction([1.53], [0.0254, 1.0, 0.0])
    p = TransferFunction(np.polymul([1.53], [a, 1.0]), [0.0254, 1.0, 0.0])
    result = robust.smallest_tau(p, pn, 2, 2)
    assert result.tau == pytest.approx(a / 2, rel=1e-5), f'tau* {result.tau}, expected {a / 2}'
    assert result.omega == pytest.approx(2 / a, rel=1e-4), f'peak at {result.omega} rad/s'
    assert result.delta_stable, 'Delta = a s has no poles'
    norm = robust.hinf_norm_delta_q(p, pn, qfilter.umeno_hori(2, 2, a))
    assert norm.norm == pytest.approx(0.5, rel=1e-9), f'||Delta Q|| at tau = a is {norm.norm}'


def test_hinf_norm_limits_and_axis_poles():
    """DC and high-frequency limits count; a pole on the axis gives inf."""
    biproper = TransferFunction([3.0, 1.0], [1.0, 1.0])  # |G| rises from 1 to 3
    result = robust.hinf_norm(biproper)
    assert result == (3.0, math.inf), f'biproper limit: {result}'
    lag = TransferFunction([2.0], [1.0, 1.0])
    assert robust.hinf_norm(lag) == (2.0, 0.0), 'DC is the peak of a first-order lag'
    integrator = TransferFunction([1.0], [1.0, 0.0])
    assert robust.hinf_norm(integrator).norm == math.inf, 'integrator has no finite norm'
    resonance = TransferFunction([1.0], [1.0, 0.0, 4.0])
    norm, omega = robust.hinf_norm(resonance)
    assert norm == math.inf and omega == pytest.approx(2.0, rel=1e-12), \
        f'undamped pole at 2 rad/s, got {norm}, {omega}'


def test_bad_tau_range():
    """smallest_tau needs 0 < tau_min < tau_max."""
    m = paper.paper_models()
    with pytest.raises(ConfigError, match='tau_min < tau_max'):
        robust.smallest_tau(m.plant, m.nominal, tau_min=1.0, tau_max=0.1)
