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

"""Tests of dob_servo.core.freqresp against python-control's frequency responses."""

from control_reference import ct_loops, RTOL
from dob_servo.core import freqresp, paper
from dob_servo.core.errors import ConfigError
import numpy as np
import pytest


def test_reference_and_disturbance_paths_over_frequency():
    """T_ry and T_yd agree with python-control on a grid 0.01 Hz .. 1 kHz."""
    without, with_dob = paper.paper_closed_loops()
    (ct_ry0, ct_yd0), (ct_ry1, ct_yd1) = ct_loops()
    omega = freqresp.log_frequency_grid(0.01, 1000.0, points_per_decade=20)
    for ours, ref, what in ((without.t_ry, ct_ry0, 'T_ry PID'), (without.t_yd, ct_yd0, 'T_yd PID'),
                            (with_dob.t_ry, ct_ry1, 'T_ry DOB'),
                            (with_dob.t_yd, ct_yd1, 'T_yd DOB')):
        fr = freqresp.frequency_response(ours, omega)
        expected = ref(1j * omega)
        np.testing.assert_allclose(fr.response, expected, rtol=RTOL,
                                   err_msg=f'{what} frequency response')
        np.testing.assert_allclose(fr.magnitude, np.abs(expected), rtol=RTOL,
                                   err_msg=f'{what} magnitude')
        wrapped = np.angle(np.exp(1j * (fr.phase - np.angle(expected))))
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-6, err_msg=f'{what} phase (mod 2 pi)')
        np.testing.assert_allclose(fr.frequency_hz, omega / (2 * np.pi), rtol=1e-15,
                                   err_msg='frequency_hz = omega / 2 pi')
        assert np.all(np.abs(np.diff(fr.phase)) < np.pi), f'{what}: phase is not unwrapped'


def test_bad_frequency_grid():
    """A grid with f_min >= f_max is refused."""
    with pytest.raises(ConfigError, match='f_min < f_max'):
        freqresp.log_frequency_grid(10.0, 1.0)
