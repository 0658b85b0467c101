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
Tests of the Q filters, eqs. (5), (8), (9), (10) and (13) of the paper.

Reference polynomials are built independently: with binomial a_k the
denominator of eq. (5) is (tau s + 1)^N (repeated polynomial products), and
the numerator is its truncation to the powers 0..N-r.
"""

import math

from dob_servo.core.errors import ConfigError
from dob_servo.core.paper import paper_q
from dob_servo.core.qfilter import (balanced_relative_degree, check_realizable, kim_chung_first,
                                    kim_chung_second, umeno_hori)
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest

NOMINAL = TransferFunction([1.53], [0.0254, 1.0, 0.0], name='Pn')


def binomial_power(tau, order):
    """Return (tau s + 1)^order, descending powers of s, by repeated products."""
    poly = np.ones(1)
    for _ in range(order):
        poly = np.polymul(poly, [tau, 1.0])
    return poly


def log_slope(tf, omega, use_complement=False):
    """
    Return d log|G| / d log(omega) at omega (central difference over +-1 %).

    With `use_complement`, G = 1 - Q formed as (den - num) / den, so that the
    tiny low-frequency values are not lost to cancellation.
    """
    num = np.polysub(tf.den, tf.num) if use_complement else tf.num

    def mag(w):
        return abs(np.polyval(num, 1j * w) / np.polyval(tf.den, 1j * w))
    h = 0.01
    return (math.log(mag(omega * math.exp(h))) - math.log(mag(omega * math.exp(-h)))) / (2 * h)


@pytest.mark.parametrize('order, r', [(1, 1), (2, 1), (2, 2), (3, 1), (3, 2), (3, 3), (4, 2),
                                      (5, 3), (6, 4)])
@pytest.mark.parametrize('tau', [1e-3, 0.02])
def test_umeno_hori_matches_binomial_expansion(order, r, tau):
    """Eq. (5) with binomial a_k: den = (tau s + 1)^N, num = its powers 0..N-r."""
    q = umeno_hori(order, r, tau)
    den = binomial_power(tau, order)
    num = den[r:]  # descending order: dropping the r highest powers keeps 0..N-r
    np.testing.assert_allclose(q.den, den, rtol=1e-14, atol=0.0,
                               err_msg=f'denominator of eq. (5), N={order}, r={r}, tau={tau}')
    np.testing.assert_allclose(q.num, num, rtol=1e-14, atol=0.0,
                               err_msg=f'numerator of eq. (5), N={order}, r={r}, tau={tau}')
    assert q.relative_degree == r, f'relative degree {q.relative_degree}, expected r={r}'
    assert q.order == order, f'order {q.order}, expected N={order}'
    assert q.dc_gain() == 1.0, f'Q(0) = {q.dc_gain()}, expected exactly 1'
    # An N-fold root is only determined to about eps^(1/N) relative.
    np.testing.assert_allclose(q.poles(), np.full(order, -1.0 / tau),
                               rtol=50.0 * np.finfo(float).eps ** (1.0 / order),
                               err_msg='binomial Q has all its poles at -1/tau')


def test_umeno_hori_with_given_coefficients():
    """Explicit a_k are used as a_k tau^k; the DC gain stays 1."""
    tau = 0.01
    a = [1.4, 1.0]
    q = umeno_hori(2, 1, tau, coefficients=a)
    np.testing.assert_allclose(q.den, [1.0 * tau ** 2, 1.4 * tau, 1.0], rtol=1e-15,
                               err_msg='den = a_2 tau^2 s^2 + a_1 tau s + 1')
    np.testing.assert_allclose(q.num, [1.4 * tau, 1.0], rtol=1e-15,
                               err_msg='num = a_1 tau s + 1')
    assert q.dc_gain() == 1.0, f'Q(0) = {q.dc_gain()}, expected 1'


@pytest.mark.parametrize('tau', [1e-3, 0.05, 2.0])
def test_kim_chung_filters(tau):
    """Eqs. (9) and (10), coefficient by coefficient."""
    q1 = kim_chung_first(tau)
    np.testing.assert_allclose(q1.num, [1.0], rtol=0.0, err_msg='eq. (9) numerator')
    np.testing.assert_allclose(q1.den, [tau, 1.0], rtol=1e-15, err_msg='eq. (9) denominator')
    q2 = kim_chung_second(tau)
    np.testing.assert_allclose(q2.num, [3.0 * tau, 1.0], rtol=1e-15,
                               err_msg='eq. (10) numerator 3 tau s + 1')
    np.testing.assert_allclose(q2.den, [tau ** 3, 3.0 * tau ** 2, 3.0 * tau, 1.0], rtol=1e-15,
                               err_msg='eq. (10) denominator (tau s + 1)^3')
    assert (q1.relative_degree, q2.relative_degree) == (1, 2), 'relative degrees of (9), (10)'


def test_paper_filter_eq13():
    """Eq. (13): tau = 1 ms gives 1 / (1e-6 s^2 + 0.002 s + 1)."""
    q = paper_q()
    np.testing.assert_allclose(q.num, [1.0], rtol=0.0, err_msg='eq. (13) numerator')
    np.testing.assert_allclose(q.den, [1e-6, 0.002, 1.0], rtol=1e-15,
                               err_msg='eq. (13) denominator')
    assert q.relative_degree == 2, 'eq. (13) has relative degree 2'
    q_other = paper_q(2e-3)
    np.testing.assert_allclose(q_other.den, [4e-6, 4e-3, 1.0], rtol=1e-15,
                               err_msg='eq. (13) form at tau = 2 ms')


@pytest.mark.parametrize('order, expected', [(1, 1.0), (2, 1.5), (3, 2.0), (5, 3.0), (6, 3.5)])
def test_balanced_relative_degree_eq8(order, expected):
    """Eq. (8): r = (N + 1) / 2."""
    assert balanced_relative_degree(order) == expected, \
        f'balanced r for N={order} is {balanced_relative_degree(order)}, expected {expected}'


@pytest.mark.parametrize('order, r', [(3, 2), (5, 3), (4, 1), (2, 2)])
def test_slopes_behind_eq8(order, r):
    """
    Check that |Q| falls as omega^-r (eq. 7) and |1 - Q| rises as omega^(N-r+1) (eq. 6).

    Note: the paper prints N - r - 1 in eq. (6); N - r + 1 is the slope that
    makes eq. (8) r = (N + 1) / 2 follow, and it is what the filter shows.
    """
    tau = 1e-3
    q = umeno_hori(order, r, tau)
    high = log_slope(q, 1e4 / tau)
    low = log_slope(q, 1e-4 / tau, use_complement=True)
    assert high == pytest.approx(-r, abs=1e-3), f'high-frequency slope of |Q| {high} != -{r}'
    assert low == pytest.approx(order - r + 1, abs=1e-3), \
        f'low-frequency slope of |1-Q| {low} != N-r+1 = {order - r + 1}'
    balanced = balanced_relative_degree(order) == r
    assert (abs(high) == pytest.approx(low, abs=1e-3)) == balanced, \
        f'slopes {high}, {low} should match exactly when r = (N+1)/2 (N={order}, r={r})'


@pytest.mark.parametrize('kwargs, fragment', [
    ({'order': 0, 'relative_degree': 1, 'tau': 1e-3}, 'order N'),
    ({'order': 1.5, 'relative_degree': 1, 'tau': 1e-3}, 'order N'),
    ({'order': True, 'relative_degree': 1, 'tau': 1e-3}, 'order N'),
    ({'order': 2, 'relative_degree': 0, 'tau': 1e-3}, 'relative degree r'),
    ({'order': 2, 'relative_degree': 3, 'tau': 1e-3}, 'relative degree r'),
    ({'order': 2, 'relative_degree': 1.5, 'tau': 1e-3}, 'relative degree r'),
    ({'order': 2, 'relative_degree': 2, 'tau': 0.0}, 'tau'),
    ({'order': 2, 'relative_degree': 2, 'tau': -1e-3}, 'tau'),
    ({'order': 2, 'relative_degree': 2, 'tau': math.nan}, 'tau'),
    ({'order': 2, 'relative_degree': 2, 'tau': math.inf}, 'tau'),
    ({'order': 2, 'relative_degree': 2, 'tau': 'fast'}, 'tau'),
    ({'order': 2, 'relative_degree': 2, 'tau': 1e-3, 'coefficients': [2.0]}, 'coefficients'),
    ({'order': 2, 'relative_degree': 2, 'tau': 1e-3, 'coefficients': [2.0, -1.0]},
     'coefficients'),
])
def test_bad_filter_settings_raise(kwargs, fragment):
    """Bad N, r, tau or a_k raise ConfigError naming the setting."""
    with pytest.raises(ConfigError) as info:
        umeno_hori(**kwargs)
    assert fragment in str(info.value), f'{str(info.value)!r} should mention {fragment!r}'


def test_bad_order_for_eq8_raises():
    """Eq. (8) needs an integer N >= 1."""
    for order in (0, 2.5, False):
        with pytest.raises(ConfigError, match='order N'):
            balanced_relative_degree(order)


def test_check_realizable():
    """Q Pn^-1 must be proper: r(Q) >= r(Pn) = 2 for the paper's nominal model."""
    with pytest.raises(ConfigError, match='smaller than the nominal'):
        check_realizable(kim_chung_first(1e-3), NOMINAL)
    with pytest.raises(ConfigError, match='smaller than the nominal'):
        check_realizable(umeno_hori(4, 1, 1e-3), NOMINAL)
    for q in (paper_q(), kim_chung_second(1e-3), umeno_hori(4, 3, 1e-3)):
        check_realizable(q, NOMINAL)  # must not raise
        q_over_pn = NOMINAL.inverse_times(q)
        assert q_over_pn.relative_degree >= 0, \
            f'Q Pn^-1 should be proper for r = {q.relative_degree}'
