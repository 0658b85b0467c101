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
``dob-servo design``: Q filters chosen on the sampled loop with its command delay.

References are independent of the design's code: the controller's own
stability check (``stability.sampled_loop_matrix``, which steps the real
objects), the offline simulator (``core.simulate``, the path of ``dob-servo
simulate``) with a least-squares sine fit, and a loop built here with
python-control from transfer functions (``c2d`` of the plant by ZOH, the DOB's
filters by Tustin, the PID's difference equations, a z^-D delay), evaluated
piece by piece on the unit circle; its noise gain is the mean square of the
response over the circle (Parseval), its margins come from scipy's brentq.
"""

import contextlib
import dataclasses
import io
import json
import math

import control
from dob_servo import cli
from dob_servo.core.config import (check_known_names, controller_config_from_params,
                                   experiment_files, experiment_from_files, load_params_file,
                                   PlantConfig)
from dob_servo.core.controller import ControllerConfig
from dob_servo.core.design import Candidate, design
from dob_servo.core.loop_response import LoopResponse, margin_grid, margins
from dob_servo.core.loops import closed_loop, pid_controller
from dob_servo.core.simulate import simulate
from dob_servo.core.stability import (check_design_stability, model_error_set,
                                      sampled_loop_spectral_radius)
from dob_servo.tools.design import main as design_main
import numpy as np
import pytest
from scipy import optimize

DT = 1e-3
P = PlantConfig().model()
PAPER = ControllerConfig()
DELAY_MAX = 2
#: A made-up axis: K / (s (T s + 1) (T2 s + 1)) with an unmodelled 3 ms lag; its
#: nominal model drops the lag; PID gains for it.
AXIS_YAML = """/plant:
  ros__parameters:
    model.num: [2.0]
    model.den: [0.00015, 0.053, 1.0, 0.0]
/controller:
  ros__parameters:
    kp: 30.0
    ki: 60.0
    kd: 0.6
    nominal.num: [2.0]
    nominal.den: [0.05, 1.0, 0.0]
"""
#: A small grid that keeps the test short (the default grid is 72 candidates).
GRID = ['--tau', '0.0005:0.005:3', '--orders', '2/2,3/2', '--delay-max', str(DELAY_MAX)]


def candidate_config(tau, order, degree, dob_input='commanded', base=PAPER):
    """Return `base` with this Q filter and structure."""
    return base.with_changes(dob_tau=tau, dob_order=order, dob_relative_degree=degree,
                             dob_input=dob_input)


class ReferenceLoop:
    """
    The commanded-DOB loop from its equations, each low-order piece by python-control.

    u = -K y_measured with K = (C + F) / (1 - Q) (delta = F y - Q u, u = u_r - delta),
    y = P_zoh (z^-D u + d); C the PID's difference equations, F = [Q / Pn] and Q by
    Tustin, P by ZOH (``control.c2d``). The pieces are evaluated at each frequency and
    combined there (their product as one polynomial loses the digits of |T_yd| with the
    DOB, 1/360 of the PID's).
    """

    def __init__(self, config, plant, delay, dob=True):
        z = control.tf([1.0, 0.0], [1.0], DT)
        tf = config.derivative_filter_time
        self.pid = (config.kp + config.ki * DT / (z - 1) + config.kd * 2 / (2 * tf + DT)
                    * (z - 1) / (z - (2 * tf - DT) / (2 * tf + DT)))
        q, nominal = config.q_filter(), config.nominal()
        self.q = control.c2d(control.tf(list(q.num), list(q.den)), DT, 'tustin')
        self.f = control.c2d(control.tf(list(np.polymul(q.num, nominal.den)),
                                        list(np.polymul(q.den, nominal.num))), DT, 'tustin')
        self.plant = control.c2d(control.tf(list(plant.num), list(plant.den)), DT, 'zoh')
        self.delay, self.dob = delay, dob

    def pieces(self, f):
        """Return (P, K, K of the PID alone, z^-D) at frequencies `f` (Hz)."""
        omega = 2 * np.pi * np.atleast_1d(f)

        def at(tf):
            return tf.frequency_response(omega).complex.ravel()

        pid = at(self.pid)
        k = (pid + at(self.f)) / (1 - at(self.q)) if self.dob else pid
        return at(self.plant), k, pid, np.exp(-1j * omega * DT * self.delay)

    def tracking(self, f):
        """Return T_yr = z^-D P C / (1 - Q) / (1 + L): u = C / (1 - Q) r - K y."""
        plant, k, pid, shift = self.pieces(f)
        feed = pid / (1 - self.at_q(f)) if self.dob else pid
        return shift * plant * feed / (1 + shift * plant * k)

    def at_q(self, f):
        """Return Q(e^(j w dt)) by Tustin."""
        return self.q.frequency_response(2 * np.pi * np.atleast_1d(f)).complex.ravel()

    def loop_gain(self, f):
        """Return L = z^-D P K at the plant's input."""
        plant, k, _, shift = self.pieces(f)
        return shift * plant * k

    def attenuation(self, f):
        """Return |T_yd| of the PID alone over |T_yd| of the loop, T_yd = P / (1 + L)."""
        plant, k, pid, shift = self.pieces(f)
        return np.abs(1 + shift * plant * k) / np.abs(1 + shift * plant * pid)

    def noise_gain(self, points=2 ** 18):
        """Return the H2 norm of zeta -> u, -K / (1 + L): the mean of |.|^2 over the circle."""
        f = (np.arange(points // 2) + 0.5) / points / DT
        plant, k, _, shift = self.pieces(f)
        return math.sqrt(float(np.mean(np.abs(k / (1 + shift * plant * k)) ** 2)))


def reference_margins(loop):
    """
    Return (gain margins, phase margins in deg) of a ReferenceLoop.

    L on a dense grid; scipy's brentq finds each crossing of the negative real
    axis and of |L| = 1. (python-control's ``stability_margins`` solves for them
    on polynomial roots, which the four poles of L near z = 1 split into a
    spurious pair: it reports low gain margins where L is not real.)
    """
    def response(f):
        return complex(loop.loop_gain(f)[0])

    grid = np.logspace(-3, math.log10(0.5 / DT), 4000)
    values = loop.loop_gain(grid)
    gains, phases = [], []
    for k in range(grid.size - 1):
        if values[k].imag * values[k + 1].imag < 0 and values[k].real < 0:
            f = optimize.brentq(lambda x: response(x).imag, grid[k], grid[k + 1], xtol=1e-13)
            gains.append(1.0 / abs(response(f)))
        magnitude = np.log(np.abs(values[k:k + 2]))
        if magnitude[0] * magnitude[1] < 0:
            f = optimize.brentq(lambda x: math.log(abs(response(x))), grid[k], grid[k + 1],
                                xtol=1e-13)
            phases.append(180.0 + math.degrees(np.angle(response(f))))
    return gains, phases


@pytest.mark.parametrize('tau, order, degree, delay', [(1e-3, 2, 2, 0), (1e-3, 2, 2, 1),
                                                       (5e-3, 3, 2, 2)])
def test_attenuation_noise_gain_and_margins_match_an_independent_loop(tau, order, degree,
                                                                      delay):
    """The design's numbers equal those of the loop built here from its equations."""
    config = candidate_config(tau, order, degree)
    result = design(PAPER, P, [Candidate(tau, order, degree, 'commanded')], delay, 1.25,
                    (1.0, 3.0), math.inf)
    found = result.candidates[0]
    loop = ReferenceLoop(config, P, delay)
    for f in (1.0, 3.0):
        expected = float(loop.attenuation(f)[0])
        assert found.attenuation[repr(f)][delay] == pytest.approx(expected, rel=1e-6), \
            f'attenuation at {f} Hz, delay {delay}: {found.attenuation}, reference {expected}'
    f = np.array([0.1, 1.0, 10.0, 100.0])
    tracking = LoopResponse.of(config, P, delay).response(f, 'y', 'r')
    np.testing.assert_allclose(tracking, loop.tracking(f), rtol=1e-6,
                               err_msg=f'set-point to position, delay {delay}')
    h2 = loop.noise_gain()
    got = found.noise_gain_by_delay[delay]
    assert got == pytest.approx(h2, rel=1e-6), f'noise gain {got} V/rad, reference {h2}'
    gm, pm = reference_margins(loop)
    upper = min(g for g in gm if g > 1.0)
    lower = max(g for g in gm if g < 1.0)
    assert found.margins['gain_margin'][delay] == pytest.approx(upper, rel=1e-5), \
        f"gain margin {found.margins['gain_margin']}, reference {gm}"
    assert found.margins['gain_margin_low'][delay] == pytest.approx(lower, rel=1e-5), \
        f"low gain margin {found.margins['gain_margin_low']}, reference {gm}"
    assert found.margins['phase_margin_deg'][delay] == pytest.approx(min(pm), abs=1e-3), \
        f"phase margin {found.margins['phase_margin_deg']}, reference {pm}"


@pytest.mark.parametrize('tau, order, degree', [(1e-3, 4, 2), (0.5e-3, 3, 2), (0.2e-3, 2, 2)])
def test_designs_stable_in_continuous_time_come_out_unstable_sampled(tau, order, degree):
    """The issue's three designs: stable in continuous time, not stable on the sampled loop."""
    config = candidate_config(tau, order, degree)
    continuous = closed_loop(P, pid_controller(PAPER.kp, PAPER.ki, PAPER.kd,
                                               PAPER.derivative_filter_time),
                             config.nominal(), config.q_filter())
    assert continuous.is_stable(), f'{order}/{degree} at {tau} s is unstable in continuous time'
    found = design(PAPER, P, [Candidate(tau, order, degree, 'commanded')], 0, 1.25).candidates[0]
    assert not found.stable, f'{order}/{degree} at {tau} s called stable: {found.spectral_radius}'
    assert found.plant_spectral_radius[0] > 1.0, \
        f'{order}/{degree} at {tau} s: plant radius {found.plant_spectral_radius}'


def run_design(directory, extra):
    """Run the CLI on the small grid into `directory`; return (JSON, params-out, stdout)."""
    out, params = directory / 'design.json', directory / 'design.yaml'
    printed, errors = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(errors):
        code = design_main(GRID + ['--freq', '1', '2.5', '--json', str(out), '--params-out',
                                   str(params), '--plots', str(directory / 'plots')] + extra)
    assert code == 0, f'design exited {code}:\n{printed.getvalue()}{errors.getvalue()}'
    return json.loads(out.read_text(encoding='utf-8')), params, printed.getvalue()


@pytest.fixture(scope='module')
def paper_design(tmp_path_factory):
    """Return the design of the paper's axis (config/paper.yaml alone)."""
    directory = tmp_path_factory.mktemp('paper')
    return run_design(directory, []) + ([],)


@pytest.fixture(scope='module')
def made_up_design(tmp_path_factory):
    """Return the design of the made-up axis of AXIS_YAML."""
    directory = tmp_path_factory.mktemp('made_up')
    (directory / 'axis.yaml').write_text(AXIS_YAML, encoding='utf-8')
    files = [str(directory / 'axis.yaml')]
    return run_design(directory, ['--params-file', files[0]]) + (files,)


def simulated(params_files, delay, directory):
    """Return the rows of ``dob-servo simulate sine_disturbance --controller both`` by variant."""
    out = directory / f'simulate_{delay}.json'
    args = ['simulate', 'sine_disturbance', '--controller', 'both', '--delay', str(delay),
            '--json', str(out)]
    for path in params_files:
        args += ['--params-file', str(path)]
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        code = cli.main(args)
    assert code == 0, f'simulate exited {code} at delay {delay}'
    return {row['controller']: row for row in json.loads(out.read_text(encoding='utf-8'))}


@pytest.mark.parametrize('axis', ['paper_design', 'made_up_design'])
def test_the_recommended_design_holds_in_the_simulator(axis, request, tmp_path):
    """At every delay 0..D simulate stays bounded and attenuates as predicted (5 %)."""
    result, params, _, extra = request.getfixturevalue(axis)
    best = result['recommended']
    for key in ('tau', 'order', 'relative_degree', 'input', 'spectral_radius',
                'plant_spectral_radius', 'stable', 'attenuation', 'noise_gain'):
        assert key in best, f'{key} missing from {sorted(best)}'
    assert best['stable'] and len(best['plant_spectral_radius']) == DELAY_MAX + 1, best
    # The controller loads the file as it is and accepts the design.
    files = experiment_files('sine_disturbance', 'pid_dob') + extra + [params]
    check_known_names(files)
    sections = load_params_file(params)
    config = controller_config_from_params(sections['controller'])
    check_design_stability(config, sections['controller']['dob.design_delay'],
                           sections['controller']['dob.check_gain_margin'])
    for delay in range(DELAY_MAX + 1):
        rows = simulated(extra + [params], delay, tmp_path)
        dob = rows['pid_dob']
        assert dob['supervisor_trip_t'] is None and abs(dob['peak_y']) < 0.1 \
            and dob['peak_abs_u'] < 10.0, f'{axis}, delay {delay}: not bounded: {dob}'
        predicted = best['attenuation']['1.0'][delay]
        measured = rows['pid']['amplitude_y_after_4s'] / dob['amplitude_y_after_4s']
        assert measured == pytest.approx(predicted, rel=0.05), \
            f'{axis}, delay {delay}: measured {measured:.4g}x, predicted {predicted:.4g}x'


def test_a_plant_radius_above_one_is_refused_or_diverges_in_simulate(
        paper_design, tmp_path, capsys):
    """Every candidate with plant_spectral_radius > 1 at a delay is refused by simulate there."""
    result = paper_design[0]
    unstable = [(c, d) for c in result['candidates']
                for d, radius in enumerate(c['plant_spectral_radius']) if radius > 1.0]
    assert unstable, 'the grid has no candidate unstable with the plant'
    for candidate, delay in unstable:
        path = tmp_path / 'candidate.yaml'
        path.write_text(
            '/controller:\n  ros__parameters:\n'
            f"    dob.tau: {candidate['tau']!r}\n    dob.order: {candidate['order']}\n"
            f"    dob.relative_degree: {candidate['relative_degree']}\n"
            f"    dob.input: {candidate['input']}\n", encoding='utf-8')
        code = cli.main(['simulate', 'sine_disturbance', '--controller', 'pid_dob',
                         '--params-file', str(path), '--delay', str(delay)])
        err = capsys.readouterr().err
        assert code == 2 and 'unstable sampled loop' in err, \
            f"{candidate['tau']} {candidate['order']}/{candidate['relative_degree']} " \
            f"{candidate['input']}, delay {delay}: exit {code}, {err}"
    # Run one anyway, without the supervisor that would switch its DOB off: it diverges.
    candidate, delay = max(unstable, key=lambda cd: cd[0]['plant_spectral_radius'][cd[1]])
    config = experiment_from_files(experiment_files('sine_disturbance', 'pid_dob'))
    config = dataclasses.replace(config, delay_steps=delay, controller=candidate_config(
        candidate['tau'], candidate['order'], candidate['relative_degree'],
        candidate['input']).with_changes(supervisor_enabled=False))
    y = simulate(config, steps=1000).y
    assert not np.all(np.abs(y) < 1e3), f'max |y| {np.max(np.abs(y))} rad in 1 s'


def test_radii_are_those_of_the_controllers_check(paper_design):
    """Each radius is max |eig(Phi)| of stability.sampled_loop_matrix for its plant and delay."""
    result = paper_design[0]
    for candidate in result['candidates'][::3]:
        config = candidate_config(candidate['tau'], candidate['order'],
                                  candidate['relative_degree'], candidate['input'])
        plants = dict(zip(('Pn', 'Pn*M', 'Pn/M'), model_error_set(config.nominal(), 1.25)))
        for delay in range(DELAY_MAX + 1):
            for name, plant in plants.items():
                expected = sampled_loop_spectral_radius(config, delay, plant)
                got = candidate['spectral_radius'][name][delay]
                assert got == pytest.approx(expected, rel=1e-9, abs=1e-12), \
                    f'{config.dob_tau} {config.dob_order}/{config.dob_relative_degree} ' \
                    f'{config.dob_input}, {name}, delay {delay}: {got} vs {expected}'
            expected = sampled_loop_spectral_radius(config, delay, P)
            got = candidate['plant_spectral_radius'][delay]
            assert got == pytest.approx(expected, rel=1e-9, abs=1e-12), \
                f'plant radius at delay {delay}: {got} vs the check\'s {expected}'


def test_json_plots_and_no_overwrite(paper_design, capsys):
    """The JSON holds a list per delay, the figures are PNGs, and no file is replaced unasked."""
    result, params, printed, _ = paper_design
    assert len(result['candidates']) == 3 * 2 * 2, len(result['candidates'])
    for candidate in result['candidates']:
        assert sorted(candidate['attenuation']) == ['1.0', '2.5'], candidate['attenuation']
        assert all(len(v) == DELAY_MAX + 1 for v in candidate['attenuation'].values()), candidate
        assert sorted(candidate['spectral_radius']) == ['Pn', 'Pn*M', 'Pn/M'], candidate
        assert candidate['stable'] == all(r < 1.0 for values in
                                          candidate['spectral_radius'].values()
                                          for r in values), candidate
    assert result['recommended'] in result['candidates'], 'recommended is not a candidate'
    assert 'recommended:' in printed and 'why:' in printed, printed
    plots = params.parent / 'plots'
    for name in ('design_bode.png', 'design_tradeoff.png'):
        assert (plots / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', f'{name} is no PNG'
    before = params.read_bytes()
    assert design_main(GRID + ['--params-out', str(params)]) == 2, \
        'an existing --params-out file was overwritten'
    assert 'will not overwrite' in capsys.readouterr().err
    assert params.read_bytes() == before, 'the refused run changed the file'
    fresh = params.parent / 'fresh.json'
    assert design_main(GRID + ['--json', str(fresh), '--plots', str(plots)]) == 2, \
        'existing figures were overwritten'
    assert 'design_tradeoff.png: exists' in capsys.readouterr().err
    assert not fresh.exists(), 'a run refused for its figures wrote its JSON first'


@pytest.mark.parametrize('args, message', [
    (['--tau', '0.001:0.002'], '--tau must be MIN:MAX:N'),
    (['--tau', 'a:b:3'], '--tau must be MIN:MAX:N'),
    (['--tau', '0.002:0.001:3'], 'MIN <= MAX'),
    (['--orders', '2/3'], "unknown order '2/3'"),
    (['--orders', '11/2'], "unknown order '11/2'"),
    (['--orders', '3'], "'3' is not N/r"),
    (['--orders', '3/1', '--tau', '0.001:0.001:1'], 'would be improper'),
    (['--inputs', 'measured'], 'unknown DOB structure'),
    (['--freq', '600'], 'below Nyquist'),
    (['--margin', '0.5'], 'check_gain_margin must be a finite number >= 1'),
    (['--delay-max', 'two'], "invalid int value: 'two'"),
    (['--params-file', 'no_such.yaml'], 'cannot read params file'),
])
def test_bad_input_is_one_line_and_exit_2(args, message, capsys):
    """Each bad argument is named in one line on stderr, no traceback, exit code 2."""
    code = design_main(args)
    err = capsys.readouterr().err
    assert code == 2, f'exit {code} for {args}: {err}'
    assert message in err, f'{args}: expected {message!r} in:\n{err}'
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1, err


def test_margin_grid_holds_every_delay_crossing():
    """At a delay of 10 steps the margins of the PID alone come out as python-control's."""
    config = PAPER.with_changes(kp=3.0, ki=2.0, kd=0.05, dob_enabled=False)
    loop = LoopResponse.of(config, P, 10)
    found = margins(loop, margin_grid(DT, 10))
    gm, pm = reference_margins(ReferenceLoop(config, P, 10, dob=False))
    assert found['gain_margin'] == pytest.approx(min(g for g in gm if g > 1.0), rel=1e-5), \
        (found, gm)
    assert found['phase_margin_deg'] == pytest.approx(min(pm), abs=1e-3), (found, pm)


def test_a_design_without_a_plant_model_of_its_own_says_so(tmp_path, capsys):
    """Without /plant model.* in a params file the note names the paper's P; with it, none."""
    one = ['--tau', '0.005:0.005:1', '--orders', '2/2', '--delay-max', '0']
    nominal = tmp_path / 'pn.yaml'
    nominal.write_text('/controller:\n  ros__parameters:\n    nominal.num: [1.6]\n'
                       '    nominal.den: [0.028, 1.0, 0.0]\n', encoding='utf-8')
    axis = tmp_path / 'axis.yaml'
    axis.write_text(AXIS_YAML, encoding='utf-8')
    assert design_main(one + ['--params-file', str(nominal)]) == 0
    err = capsys.readouterr().err
    assert "config/paper.yaml's plant model" in err, f'no note about the plant model: {err}'
    assert design_main(one + ['--params-file', str(axis)]) == 0
    err = capsys.readouterr().err
    assert 'plant model' not in err, f'a note although the file sets the plant model: {err}'
