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
python-control references for the tests of the continuous-time analysis modules.

python-control (test-only dependency) builds the paper's loops with its own
transfer-function algebra (``minreal`` removes the common factors its products
create); its poles, frequency responses and time responses are the reference
(requirement 11a: closed-loop poles and |Y/D(j 2 pi 1 Hz)| to 1e-6 relative).
"""

import control as ct
import numpy as np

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


def delta_q_dense(plant, nominal, q, omega):
    """|Delta Q| on a grid with python-control, Delta = P / Pn - 1."""
    delta_q = (ct_tf(plant) / ct_tf(nominal) - 1) * ct_tf(q)
    return np.abs(delta_q(1j * omega))
