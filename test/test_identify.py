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
``dob-servo identify``: Pn(s) from a recorded run, by output error.

References are independent of the fit: records are made with scipy's ZOH
discretisation (``cont2discrete`` + ``dlsim``) of a made-up axis, or by the
package's simulator of the paper's third-order plant P, whose best
second-order model over the excited band comes from a least-squares fit of
P's frequency response (scipy ``least_squares``). Positions are quantised
as a 4096-count encoder quantises them (1.5 mrad), where a naive fit fails.
"""

import dataclasses
import json
import math

from dob_servo.bag.writer import BagWriter
from dob_servo.core.config import controller_config_from_params, load_params_file
from dob_servo.core.config import paper_experiment
from dob_servo.core.identify import fit_nominal_model, IdentificationError, model_position
from dob_servo.core.simulate import simulate
from dob_servo.tools.identify import main as identify_main
from dob_servo.wire.cdr import encode_float64_multi_array, encode_joint_state
from dob_servo.wire.topics import JOINT_STATE_TYPE, MULTI_ARRAY_TYPE
import numpy as np
import pytest
from scipy import optimize, signal

DT = 1e-3
COUNT = 2 * math.pi / 4096
#: A made-up axis: K (rad/(V s)), T (s).
K_AXIS, T_AXIS = 2.0, 0.05


def quantise(y):
    """Return y as a 4096-count encoder reports it."""
    return np.round(np.asarray(y) / COUNT) * COUNT


def scipy_position(u, gain, time_constants):
    """Return the position of K / (s prod(T s + 1)) under the held input, by scipy's ZOH."""
    den = np.array([1.0, 0.0])
    for tc in time_constants:
        den = np.polymul(den, [tc, 1.0])
    num, den_d, _ = signal.cont2discrete(([gain], den), DT, method='zoh')
    return signal.dlsim((np.ravel(num), den_d, DT), u)[1][:, 0]


def chirp_input(seconds=8.0, amplitude=2.0, f0=0.2, f1=20.0):
    """Return a linear chirp (V) sampled at DT."""
    t = np.arange(int(round(seconds / DT))) * DT
    return amplitude * signal.chirp(t, f0, t[-1], f1)


def test_model_position_equals_scipy_zoh():
    """The fit's model simulation equals scipy's ZOH discretisation to 1e-9 of its range."""
    u = chirp_input()
    for tcs in ([T_AXIS], [T_AXIS, 0.01]):
        ours, ref = model_position(u, DT, K_AXIS, tcs), scipy_position(u, K_AXIS, tcs)
        np.testing.assert_allclose(ours, ref, rtol=0.0, atol=1e-9 * np.ptp(ref),
                                   err_msg=f'time constants {tcs}')


@pytest.mark.parametrize('time_constants', [[T_AXIS], [T_AXIS, 0.01]])
def test_quantised_record_gives_the_axis_back(time_constants):
    """On 4096-count encoder data K and each T come back within 0.1 % (0.01 % for order 2)."""
    u = chirp_input()
    y = quantise(scipy_position(u, K_AXIS, time_constants))
    model = fit_nominal_model(y, u, DT, order=len(time_constants) + 1)
    tolerance = 1e-4 if len(time_constants) == 1 else 1e-3
    assert model.gain == pytest.approx(K_AXIS, rel=tolerance), f'K = {model.gain}'
    for fitted, true in zip(model.time_constants, time_constants):
        assert fitted == pytest.approx(true, rel=tolerance), f'T = {model.time_constants}'
    assert model.delay_steps == 0, f'delay {model.delay_steps} samples for an undelayed record'
    expected_den = np.polymul([1.0, 0.0], np.poly1d([1.0]))
    for tc in model.time_constants:
        expected_den = np.polymul(expected_den, [tc, 1.0])
    np.testing.assert_allclose(model.den, expected_den, rtol=1e-12,
                               err_msg='nominal.den is not s prod(T s + 1)')
    assert model.num == [model.gain], f'nominal.num {model.num}'
    # Quantisation is the only error: uniform, COUNT / sqrt(12) rms.
    rms = model.nrmse * np.linalg.norm(y - y.mean()) / math.sqrt(y.size)
    assert 0.5 * COUNT / math.sqrt(12) < rms < 1.5 * COUNT / math.sqrt(12), \
        f'residual rms {rms} rad, quantisation {COUNT / math.sqrt(12)} rad'


def test_an_extra_lag_stays_in_the_search_range_and_keeps_k_and_t():
    """
    An order-3 fit of a one-lag axis keeps K and T; its second lag stays >= dt / 2.

    The refinement is bounded by the grid's range: unbounded, the second time
    constant of such a fit ran to 1e-17 s with a standard error of 1e-18 (the
    position does not depend on it there).
    """
    u = chirp_input(f1=10.0)
    y = quantise(scipy_position(u, K_AXIS, [T_AXIS]))
    model = fit_nominal_model(y, u, DT, order=3)
    assert model.gain == pytest.approx(K_AXIS, rel=1e-3), f'K = {model.gain}'
    assert model.time_constants[0] == pytest.approx(T_AXIS, rel=1e-3), \
        f'T = {model.time_constants}'
    assert model.time_constants[1] >= 0.5 * DT * (1.0 - 1e-9), \
        f'the second lag {model.time_constants[1]} s left the search range (>= {0.5 * DT} s)'


def test_a_delayed_input_is_found():
    """A record whose position lags the input by 2 samples is fitted with delay 2."""
    u = chirp_input()
    y = quantise(scipy_position(np.concatenate((np.zeros(2), u[:-2])), K_AXIS, [T_AXIS]))
    model = fit_nominal_model(y, u, DT)
    assert model.delay_steps == 2, f'delay {model.delay_steps}'
    assert model.gain == pytest.approx(K_AXIS, rel=1e-3), f'K = {model.gain}'


def test_the_paper_plant_matches_a_frequency_response_fit_over_the_band():
    """
    The paper's third-order P in closed loop (chirp set-point, encoder data).

    Its best second-order model over the excited band, by a least-squares fit
    of P(jw), misfits P by up to eps (15.9 % here). Two second-order
    approximations of the same P, weighted differently (the output error by
    the input's spectrum), must lie closer to each other than that.
    """
    experiment = dataclasses.replace(
        paper_experiment('sine_disturbance', 'pid'), disturbance={'profile': 'none'},
        reference={'profile': 'chirp', 'amplitude': 0.5, 'frequency_hz': 0.2,
                   'end_frequency_hz': 10.0, 'duration': 8.0})
    run = simulate(experiment)
    model = fit_nominal_model(quantise(run.y), run.u, DT)
    low, high = model.excited_band_hz
    assert 0.5 < low < 2.0 and 5.0 < high < 10.5, f'excited band {model.excited_band_hz} Hz'
    s = 2j * math.pi * np.geomspace(low, high, 200)
    plant = np.polyval(experiment.plant.num, s) / np.polyval(experiment.plant.den, s)

    def misfit(theta):
        gain, tc = np.exp(theta)
        d = np.log(gain / (s * (tc * s + 1)) / plant)
        return np.concatenate((d.real, d.imag))

    gain_fr, tc_fr = np.exp(optimize.least_squares(misfit, np.log([1.0, 0.01])).x)
    fr_model = gain_fr / (s * (tc_fr * s + 1))
    oe_model = model.gain / (s * (model.time_constants[0] * s + 1))
    eps = np.max(np.abs(fr_model / plant - 1))
    apart = np.max(np.abs(oe_model / fr_model - 1))
    assert apart <= eps, \
        f'output-error fit K={model.gain}, T={model.time_constants[0]} is {apart:.3g} off ' \
        f'the frequency fit K={gain_fr}, T={tc_fr}, whose own misfit is {eps:.3g}'


def test_too_little_excitation_names_the_band():
    """
    A 2 mV step moves the axis a count or so in T's window: refused, naming the band.

    T then rests on the first 1.5-mrad counts after the step; its standard
    error (8.7 % here) exceeds the 5 % the fit accepts. A 1 V step fixes T
    to 0.02 %.
    """
    t = np.arange(8000) * DT
    u = np.where(t >= 1.0, 0.002, 0.0)
    y = quantise(scipy_position(u, K_AXIS, [T_AXIS]))
    with pytest.raises(IdentificationError, match=r'too little excitation: the input excites '
                       r'0\.\d+-\d\.\d+ Hz'):
        fit_nominal_model(y, u, DT)
    strong = np.where(t >= 1.0, 1.0, 0.0)
    model = fit_nominal_model(quantise(scipy_position(strong, K_AXIS, [T_AXIS])), strong, DT)
    assert model.time_constants[0] == pytest.approx(T_AXIS, rel=1e-3), model
    with pytest.raises(IdentificationError, match='no input signal'):
        fit_nominal_model(y, np.full_like(u, 0.3), DT)
    bad = y.copy()
    bad[10] = np.nan
    with pytest.raises(IdentificationError, match='non-finite'):
        fit_nominal_model(bad, u, DT)


JOINTS = ['shoulder', 'elbow', 'wrist']


def write_ros2_control_bag(path, u, y_elbow, drop=()):
    """
    Write a bag laid out as ros2_control's: 3 joints, effort commands as Float64MultiArray.

    ``/joint_states`` (joint_state_broadcaster) has no effort; the
    ``/effort_controller/commands`` command for step k is recorded 0.3 ms
    after the joint state k it answers. Steps in `drop` have no joint state.
    """
    with BagWriter(str(path)) as bag:
        js = bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        cmd = bag.add_topic('/effort_controller/commands', MULTI_ARRAY_TYPE)
        batch = []
        for k, (command, elbow) in enumerate(zip(u, y_elbow)):
            stamp = 1_000_000_000 + k * 1_000_000
            if k not in drop:
                batch.append((js, stamp, encode_joint_state(
                    stamp, JOINTS, [0.1 * k * DT, elbow, -0.2]), stamp))
            batch.append((cmd, stamp + 300_000, encode_float64_multi_array('', [command]), 0))
        bag.write_many(batch)


def test_cli_on_a_ros2_control_bag_writes_a_loadable_params_file(tmp_path, capsys):
    """The elbow of a 3-joint bag, input from the effort controller's commands."""
    u = chirp_input()
    # The command recorded after joint state k acts over step k: y[k + 1] sees u[k].
    write_ros2_control_bag(tmp_path / 'bag', u, quantise(scipy_position(u, K_AXIS, [T_AXIS])))
    out, params = tmp_path / 'fit.json', tmp_path / 'pn.yaml'
    code = identify_main([str(tmp_path / 'bag'), '--joint', 'elbow', '--command-topic',
                          '/effort_controller/commands', '--json', str(out),
                          '--params-out', str(params)])
    printed = capsys.readouterr()
    assert code == 0, f'identify exited {code}:\n{printed.out}{printed.err}'
    result = json.loads(out.read_text(encoding='utf-8'))
    for key in ('K', 'T', 'nominal.num', 'nominal.den', 'nrmse', 'samples', 'excited_band_hz'):
        assert key in result, f'{key} missing from {sorted(result)}'
    assert result['K'] == pytest.approx(K_AXIS, rel=1e-3), result
    assert result['T'] == pytest.approx(T_AXIS, rel=1e-3), result
    assert result['samples'] == u.size, result
    assert result['input'] == '/effort_controller/commands', result
    sections = load_params_file(params)
    config = controller_config_from_params(sections['controller'])
    assert list(config.nominal_num) == result['nominal.num'], config
    assert list(config.nominal_den) == result['nominal.den'], config
    code = identify_main([str(tmp_path / 'bag'), '--joint', 'elbow', '--command-topic',
                          '/effort_controller/commands', '--json', str(out)])
    assert code == 2 and 'will not overwrite' in capsys.readouterr().err, \
        'an existing --json file was overwritten'


@pytest.mark.parametrize('args, message', [
    (['--joint', 'knee'], "no joint 'knee' in /joint_states (joints seen: shoulder, elbow, "
                          'wrist)'),
    ([], '/joint_states has 3 joints'),
    (['--joint', 'elbow'], 'no input signal'),
    (['--joint', 'elbow', '--command-topic', '/effort_controller/commands'],
     'the bag has gaps: 3 joint states missing in 2 gaps'),
])
def test_cli_names_what_is_wrong(tmp_path, capsys, args, message):
    """Each bad input is one line on stderr and exit code 2."""
    u = chirp_input(seconds=2.0)
    write_ros2_control_bag(tmp_path / 'bag', u, quantise(scipy_position(u, K_AXIS, [T_AXIS])),
                           drop=(500, 1200, 1201))
    code = identify_main([str(tmp_path / 'bag'), *args])
    err = capsys.readouterr().err
    assert code == 2, f'exit {code} for {args}: {err}'
    assert message in err, f'{args}: expected {message!r} in:\n{err}'
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1, err
