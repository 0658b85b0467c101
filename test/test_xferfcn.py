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

"""Tests of the arithmetic of dob_servo.core.xferfcn.TransferFunction against direct evaluation."""

from dob_servo.core import xferfcn
from dob_servo.core.errors import ModelError
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest


def test_transfer_function_algebra():
    """+, -, * and / against direct evaluation; cancellation lowers degree."""
    a = TransferFunction([1.0, 2.0], [1.0, 3.0, 1.0], strict=False)
    b = TransferFunction([2.0, 0.0, 1.0], [1.0, 0.5], strict=False)
    s = np.array([0.5j, 1.0 + 2.0j, 7.0j])
    av, bv = a.evaluate(s), b.evaluate(s)
    for got, expected, what in (((a + b).evaluate(s), av + bv, '+'),
                                ((a - b).evaluate(s), av - bv, '-'),
                                ((a * b).evaluate(s), av * bv, '*'),
                                ((a / b).evaluate(s), av / bv, '/'),
                                ((2.0 - a).evaluate(s), 2.0 - av, 'scalar -')):
        np.testing.assert_allclose(got, expected, rtol=1e-12, err_msg=f'TransferFunction {what}')
    assert not b.is_proper and b.relative_degree == -1, 'improper rational function allowed'
    diff = (TransferFunction([1.0, 1.0], [1.0, 2.0], strict=False)
            - TransferFunction([1.0, 0.0], [1.0, 2.0], strict=False))
    np.testing.assert_array_equal(diff.num, [1.0], err_msg='(s+1 - s)/(s+2) has numerator 1')
    np.testing.assert_array_equal(xferfcn.poly_sub([0.1 + 0.2, 1.0], [0.3, 0.0]), [1.0],
                                  err_msg='rounding-level cancellation of the leading term')
    with pytest.raises(ModelError, match='improper'):
        TransferFunction(b.num, b.den)
    with pytest.raises(ModelError, match='improper'):
        b.to_state_space()


def test_conversion_of_gains_and_pairs():
    """TransferFunction.of keeps a transfer function, converts a gain and a (num, den) pair."""
    g = TransferFunction([1.0], [1.0, 1.0])
    assert TransferFunction.of(g) is g, 'a TransferFunction is returned as is'
    gain = TransferFunction.of(2.5)
    assert (gain.num.tolist(), gain.den.tolist()) == ([2.5], [1.0]), f'gain 2.5 gives {gain}'
    pair = TransferFunction.of(([0.0, 1.0], [0.0, 1.0, 2.0]))
    assert (pair.num.tolist(), pair.den.tolist()) == ([1.0], [1.0, 2.0]), \
        f'leading zeros of a pair are trimmed: {pair}'
    with pytest.raises(ModelError, match='identically zero'):
        TransferFunction([1.0], [0.0, 0.0], strict=False)
    with pytest.raises(ModelError, match='cannot use'):
        TransferFunction.of('s')
