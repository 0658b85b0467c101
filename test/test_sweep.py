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
``dob-servo sweep`` and its engine, the loop model, against the step objects.

The reference of every figure is :func:`dob_servo.core.simulate.simulate`,
the step-by-step loop of :class:`~dob_servo.core.controller.ServoController`
and :class:`~dob_servo.core.plant_side.PlantSide` that the nodes run in
lockstep; its figures are computed here from its arrays with plain numpy.
The loop model is read off the same objects, so what these tests hold it to
is the claim that one step is linear in (state, r, d, zeta) and that the
many-case time loop adds nothing: 1e-9, relative. The supervisor is
nonlinear; :func:`~dob_servo.core.supervisor.may_trip` is checked against
:class:`~dob_servo.core.supervisor.Supervisor` itself.
"""

import dataclasses
import io
import json
import math

from dob_servo.cli import main as cli_main
from dob_servo.core.config import experiment_files, experiment_from_files, paper_experiment
from dob_servo.core.errors import ConfigError
from dob_servo.core.loop_model import identify_loop, run_inputs, run_loop_models
from dob_servo.core.param_tables import CONTROLLER_PARAMETERS, PLANT_PARAMETERS, table_names
from dob_servo.core.simulate import simulate
from dob_servo.core.stability import sampled_loop_spectral_radius
from dob_servo.core.supervisor import may_trip, Supervisor, SupervisorLimits
from dob_servo.core.sweep import parse_setting, plan_run, sweep
from dob_servo.tools.sweep import main as sweep_main, ProgressBar
import numpy as np
import pytest
import yaml

RTOL = 1e-9
PLANT_ONLY = set(table_names(PLANT_PARAMETERS)) - set(table_names(CONTROLLER_PARAMETERS))
FIGURES = ('peak_y', 'amplitude_y_after_4s', 'rms_error_after_4s', 'peak_abs_u', 'rms_u')


def step_figures(experiment):
    """Return the figures of `experiment` from simulate()'s arrays (the reference)."""
    result = simulate(experiment)
    after = result.t >= 4.0
    tripped = np.flatnonzero(result.supervisor_fault)
    return {'peak_y': float(np.max(result.y)),
            'amplitude_y_after_4s': float(np.ptp(result.y[after]) / 2.0),
            'rms_error_after_4s': float(np.sqrt(np.mean(result.error[after] ** 2))),
            'peak_abs_u': float(np.max(np.abs(result.u))),
            'rms_u': float(np.sqrt(np.mean(result.u ** 2))),
            'supervisor_fault': int(np.max(result.supervisor_fault)),
            'supervisor_trip_t': float(result.t[tripped[0]]) if tripped.size else None}


def params_file(tmp_path, name, controller=None, plant=None):
    """Write a params file with the given /controller and /plant values; return its path."""
    sections = {}
    for node, values in (('controller', controller), ('plant', plant)):
        if values:
            sections[f'/{node}'] = {'ros__parameters': values}
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(sections), encoding='utf-8')
    return path


def case_experiment(experiment_name, variant, case, tmp_path, index):
    """Return the experiment of one sweep case, built from params files as simulate does."""
    controller = {k: v for k, v in case.items() if k not in PLANT_ONLY}
    plant = {k: v for k, v in case.items() if k in PLANT_ONLY}
    extra = params_file(tmp_path, f'case{index}_{variant}', controller, plant)
    experiment = experiment_from_files(experiment_files(experiment_name, variant) + [extra])
    return dataclasses.replace(experiment, controller=experiment.controller.with_changes(
        dob_enabled=variant == 'pid_dob'))


def assert_figures_equal(got, want, what):
    """Every figure within RTOL (relative) of the reference."""
    for name in FIGURES:
        assert got[name] == pytest.approx(want[name], rel=RTOL, abs=1e-15), \
            f'{what}: {name} {got[name]!r} != step objects {want[name]!r}'
    for name in ('supervisor_fault', 'supervisor_trip_t'):
        assert got[name] == want[name], f'{what}: {name} {got[name]} != {want[name]}'


GRID = ['dob.tau=0.0005,0.002', 'dob.order=2,3', 'kp=8.0,12.0', 'command_delay=0,1,2']


@pytest.fixture(scope='module')
def grid_sweep():
    """Run the sweep of GRID over sine_disturbance (24 cases: tau x order x kp x delay)."""
    settings = [parse_setting(text) for text in GRID]
    return sweep(experiment_files('sine_disturbance', 'pid_dob'), settings,
                 name='sine_disturbance')


def test_grid_cases_equal_the_step_objects(grid_sweep, tmp_path):
    cases = grid_sweep['cases']
    assert len(cases) == 24, f'2 x 2 x 2 x 3 values make 24 cases, got {len(cases)}'
    ran = [case for case in cases if not case['refused']]
    refused = [case for case in cases if case['refused']]
    assert len(ran) >= 8 and refused, \
        f'the grid should hold stable and unstable cases: {len(ran)} ran, {len(refused)} refused'
    assert all(case['engine'] == 'vectorised' for case in ran), \
        f"linear cases ran per case: {[c['engine_reason'] for c in ran]}"
    baselines = {(case['params']['kp'], case['params']['command_delay']) for case in ran}
    assert grid_sweep['runs'] == len(ran) + len(baselines), \
        (f"{grid_sweep['runs']} runs: the DOB-off run depends on kp and the delay only, "
         f'{len(ran)} cases + {len(baselines)} DOB-off runs wanted')
    for index, case in enumerate(ran):
        on, off = (case_experiment('sine_disturbance', variant, case['params'], tmp_path, index)
                   for variant in ('pid_dob', 'pid'))
        want = step_figures(on)
        assert_figures_equal(case, want, f"case {case['params']}")
        attenuation = step_figures(off)['amplitude_y_after_4s'] / want['amplitude_y_after_4s']
        assert case['attenuation'] == pytest.approx(attenuation, rel=RTOL), \
            f"case {case['params']}: attenuation {case['attenuation']} != {attenuation}"


def test_refused_cases_are_those_simulate_refuses_with_the_same_radius(grid_sweep, tmp_path):
    for index, case in enumerate(grid_sweep['cases']):
        experiment = case_experiment('sine_disturbance', 'pid_dob', case['params'], tmp_path,
                                     index)
        radius = sampled_loop_spectral_radius(experiment.controller, experiment.delay_steps,
                                              experiment.plant.model())
        assert case['spectral_radius'] == radius, \
            f"case {case['params']}: radius {case['spectral_radius']} != the check's {radius}"
        assert (case['stable'] == (radius < 1.0 - 1e-9)
                and bool(case['refused']) != case['stable']), \
            f"case {case['params']}: radius {radius} but stable={case['stable']}"


def test_json_cases_equal_dob_servo_simulate_of_the_same_case(tmp_path, capsys):
    out = tmp_path / 'sweep.json'
    code = sweep_main(['sine_disturbance', '--set', 'dob.tau=0.001,0.002', '--set',
                       'ki=20.0,40.0', '--delay', '1', '--json', str(out)])
    assert code == 0, f'sweep exited {code}: {capsys.readouterr().err}'
    result = json.loads(out.read_text(encoding='utf-8'))
    assert {'cases', 'sim_seconds', 'wall_seconds'} <= set(result), f'JSON keys {set(result)}'
    assert result['sim_seconds'] == pytest.approx(8.0 * result['runs']), \
        f"{result['runs']} runs of 8 s, sim_seconds {result['sim_seconds']}"
    for index, case in enumerate(result['cases']):
        extra = params_file(tmp_path, f'sim{index}', case['params'])
        rows_file = tmp_path / f'sim{index}.json'
        code = cli_main(['simulate', 'sine_disturbance', '--params-file', str(extra), '--delay',
                         '1', '--exact', '--json', str(rows_file)])
        assert code == 0, f"simulate of {case['params']} exited {code}"
        pid, pid_dob = json.loads(rows_file.read_text(encoding='utf-8'))
        assert_figures_equal(case, pid_dob, f"case {case['params']} against simulate")
        assert case['spectral_radius'] == pid_dob['spectral_radius'], \
            f"case {case['params']}: radius differs from simulate's"
        want = pid['amplitude_y_after_4s'] / pid_dob['amplitude_y_after_4s']
        assert case['attenuation'] == pytest.approx(want, rel=RTOL), \
            f"case {case['params']}: attenuation {case['attenuation']} != simulate's {want}"


@pytest.mark.parametrize('args, plant, engine', [
    ([], None, 'vectorised'),
    (['--delay', '1'], None, 'vectorised'),
    (['--random-delay', '1', '--seed', '3'], None, 'per-case'),  # not linear: step objects
    ([], {'input_limit': 2.5}, 'per-case'),  # the clip
])
def test_simulate_runs_the_loop_model_equal_to_exact(args, plant, engine, tmp_path, capsys):
    if plant:
        args = [*args, '--params-file', str(params_file(tmp_path, 'plant', plant=plant))]
    rows = {}
    for mode in ('default', 'exact'):
        out = tmp_path / f'{mode}.json'
        code = cli_main(['simulate', 'sine_disturbance', *args, '--json', str(out),
                         *(['--exact'] if mode == 'exact' else [])])
        assert code == 0, f'simulate {args} ({mode}) exited {code}: {capsys.readouterr().err}'
        rows[mode] = json.loads(out.read_text(encoding='utf-8'))
    for default, exact in zip(rows['default'], rows['exact']):
        what = f"simulate {args}, {default['controller']}"
        assert default['engine'] == engine and exact['engine'] == 'per-case', \
            f"{what}: engines {default['engine']} ({default['engine_reason']}) and " \
            f"{exact['engine']}, expected {engine} and per-case"
        assert_figures_equal(exact, default, f'{what}: the loop model against --exact')
        assert default['spectral_radius'] == exact['spectral_radius'], \
            f"{what}: radius {default['spectral_radius']} != {exact['spectral_radius']}"


def test_an_unstable_case_is_refused_as_simulate_refuses_it(tmp_path, capsys):
    # At 2 steps of delay the paper's design (tau = 1 ms) diverges (docs/DELAY.md); 3 ms holds.
    out = tmp_path / 'sweep.json'
    code = sweep_main(['sine_disturbance', '--set', 'dob.tau=0.001,0.003', '--delay', '2',
                       '--json', str(out)])
    assert code == 0, f'sweep exited {code}: {capsys.readouterr().err}'
    unstable, stable = json.loads(out.read_text(encoding='utf-8'))['cases']
    assert not unstable['stable'] and unstable['spectral_radius'] > 1.0, \
        f"tau 1 ms at 2 steps: stable={unstable['stable']}, radius {unstable['spectral_radius']}"
    assert stable['stable'] and stable['engine'] == 'vectorised', f'tau 3 ms: {stable}'
    capsys.readouterr()
    for index, case in enumerate((unstable, stable)):
        extra = params_file(tmp_path, f'delay2_{index}', case['params'])
        rows_file = tmp_path / f'delay2_{index}.json'
        code = cli_main(['simulate', 'sine_disturbance', '--controller', 'pid_dob',
                         '--params-file', str(extra), '--delay', '2', '--json', str(rows_file)])
        err = capsys.readouterr().err
        if not case['stable']:
            assert code == 2, f'simulate ran the case sweep refused: exit {code}'
            assert err.strip() == f"dob-servo simulate: {case['refused']}", \
                f"sweep's refusal {case['refused']!r} is not simulate's {err!r}"
            continue
        assert code == 0, f"simulate of {case['params']} exited {code}: {err}"
        (row,) = json.loads(rows_file.read_text(encoding='utf-8'))
        assert_figures_equal(case, row, f"case {case['params']} at 2 steps against simulate")
        assert case['spectral_radius'] == row['spectral_radius'], 'radius differs from simulate'


def test_saturation_and_noise_cases(tmp_path):
    # The clip is nonlinear: per case; noise is an input of the loop model: vectorised.
    settings = [parse_setting('input_limit=2.5,inf'), parse_setting('noise.stddev=0.0,1e-5')]
    result = sweep(experiment_files('sine_disturbance', 'pid_dob'), settings,
                   name='sine_disturbance')
    for index, case in enumerate(result['cases']):
        clipped = math.isfinite(case['params']['input_limit'])
        assert case['engine'] == ('per-case' if clipped else 'vectorised'), \
            f"case {case['params']} ran {case['engine']}"
        if clipped:
            assert 'input_limit 2.5 V' in case['engine_reason'], \
                f"the reason names the clip: {case['engine_reason']!r}"
            assert case['peak_abs_u'] > 2.5, 'the command itself is not clipped (the plant clips)'
        want = step_figures(case_experiment('sine_disturbance', 'pid_dob', case['params'],
                                            tmp_path, index))
        assert_figures_equal(case, want, f"case {case['params']}")


def test_a_case_the_supervisor_trips_on_runs_per_case(tmp_path):
    # |delta| reaches 3 V against the 3 V sine: a 1 V delta_limit switches the DOB off.
    settings = [parse_setting('supervisor.delta_limit=1.0,500.0')]
    result = sweep(experiment_files('sine_disturbance', 'pid_dob'), settings,
                   name='sine_disturbance')
    tripped, quiet = result['cases']
    assert tripped['engine'] == 'per-case' and 'supervisor' in tripped['engine_reason'], \
        f"a tripping case ran {tripped['engine']} ({tripped['engine_reason']!r})"
    assert tripped['supervisor_fault'] == 1, f"fault {tripped['supervisor_fault']}, DOB off wanted"
    assert quiet['engine'] == 'vectorised', f"the default limits ran {quiet['engine']}"
    for index, case in enumerate(result['cases']):
        want = step_figures(case_experiment('sine_disturbance', 'pid_dob', case['params'],
                                            tmp_path, index))
        assert_figures_equal(case, want, f"case {case['params']}")


@pytest.mark.parametrize('experiment', ['step_disturbance', 'sine_disturbance', 'sine_tracking'])
@pytest.mark.parametrize('changes', [
    {},
    {'delay_steps': 1, 'controller': {'dob_input': 'applied', 'dob_prediction_steps': 1.0}},
    {'plant': {'substeps': 3, 'initial_state': (0.0, 0.0, 0.1)},
     'controller': {'derivative_on': 'measurement', 'anti_windup': 'back_calculation'}},
])
def test_loop_model_outputs_equal_the_step_objects(experiment, changes):
    # The loop model leaves the supervisor out (may_trip screens for it): here it is off
    # in the reference too (the applied DOB with prediction trips it at the 4 s step).
    base = paper_experiment(experiment, 'pid_dob')
    e = dataclasses.replace(
        base, delay_steps=changes.get('delay_steps', 0),
        plant=dataclasses.replace(base.plant, noise_stddev=1e-5, **changes.get('plant', {})),
        controller=base.controller.with_changes(supervisor_enabled=False,
                                                **changes.get('controller', {})))
    reference = simulate(e)
    model = identify_loop(e)
    inputs = run_inputs(e)
    single = run_loop_models([model], inputs)
    batch = run_loop_models([identify_loop(dataclasses.replace(e, delay_steps=3)), model], inputs)
    for name in ('y', 'u', 'error', 'delta'):
        want = getattr(reference, name)
        scale = np.max(np.abs(want))
        for got, what in ((single[name][:, 0], 'one case'), (batch[name][:, 1], 'in a batch')):
            error = np.max(np.abs(got - want)) / scale
            assert error < RTOL, \
                f'{experiment} {changes}, {what}: {name} off by {error:.2e} of max'


def test_loop_model_radius_is_the_stability_check():
    e = dataclasses.replace(paper_experiment('sine_disturbance', 'pid_dob'), delay_steps=2)
    radius, refusal = plan_run(e).stability()
    assert radius == sampled_loop_spectral_radius(e.controller, 2, e.plant.model()), \
        'the loop model radius differs from the stability check'
    assert radius > 1.0 and 'spectral radius' in refusal, \
        f'the paper design diverges at 2 steps (docs/DELAY.md): {radius}, {refusal!r}'


def supervisor_trips(limits, delta):
    """Return whether the Supervisor itself trips on the sequence `delta` (DOB on)."""
    supervisor = Supervisor(limits)
    for k, value in enumerate(delta):
        fault, _ = supervisor.observe(k, k * 1e-3, value, 0.0, 0.0, True, position=0.0)
        if fault:
            return True
    return False


@pytest.mark.parametrize('kind', ['growing', 'flat', 'spike', 'slow_growth', 'short_burst'])
def test_may_trip_is_true_whenever_the_supervisor_trips(kind):
    k = np.arange(2000)
    delta = {
        'growing': 1e-3 * 1.02 ** k * np.sin(2.0 * np.pi * 0.07 * k),
        'flat': 0.5 * np.sin(2.0 * np.pi * 1e-3 * k),
        'spike': np.where(k == 700, 600.0, 0.0),
        'slow_growth': 1e-3 * 1.003 ** k * np.sin(2.0 * np.pi * 0.07 * k),
        'short_burst': np.where((k > 500) & (k < 560), 1.05 ** (k - 500), 0.0),
    }[kind]
    limits = SupervisorLimits()
    trips = supervisor_trips(limits, delta)
    screened = may_trip(limits, delta[:, None], np.zeros((k.size, 1)), np.array([True]))[0]
    expected = {'growing': True, 'flat': False, 'spike': True}
    if kind in expected:
        assert trips == expected[kind], f'{kind}: the Supervisor tripped={trips}'
    assert screened or not trips, f'{kind}: the Supervisor trips but may_trip says it cannot'
    assert screened == trips or kind not in expected, f'{kind}: may_trip {screened}, {trips}'
    off = may_trip(limits, delta[:, None], np.zeros((k.size, 1)), np.array([False]))[0]
    assert not off, f'{kind}: with the DOB off only non-finite values count'


@pytest.mark.parametrize('args, words', [
    (['--set', 'dob.taux=0.001'], ['dob.taux', 'not a scalar']),
    (['--set', 'dob.tau=0.0'], ['dob.tau', 'range']),
    (['--set', 'dob.order=2.5'], ['dob.order', 'integer']),
    (['--set', 'dob.input=commanded,sideways'], ['dob.input', 'sideways']),
    (['--set', 'sample_time=0.001'], ['sample_time', 'time grid']),
    (['--set', 'kp=1:2'], ['kp', 'MIN:MAX:N']),
    (['--set', 'kp=1.0', '--set', 'kp=2.0'], ['kp', 'twice']),
    (['--set', 'command_delay=0,1', '--delay', '1'], ['--delay', 'command_delay']),
    (['--params-file', 'no/such.yaml'], ['no/such.yaml']),
    (['--set', 'kp=10.0,nan'], ['kp', 'nan', 'not a number']),
    (['--set', 'kp=inf'], ['kp', 'not finite']),
    (['--set', 'kp=1:nan:3'], ['kp', 'finite']),
    (['--set', 'kp=2:1:3'], ['kp', 'MIN <= MAX']),
    (['--set', 'kp=1:2:0'], ['kp', 'N >= 1']),
    (['--set', 'kp=1:2:1'], ['kp', 'N = 1 only with MIN = MAX']),
    (['--set', 'kp'], ['kp', 'NAME=V1,V2']),
    (['--delay', '-1'], ['--delay', '>= 0']),
])
def test_bad_input_is_one_line_and_exit_2(args, words, capsys):
    code = sweep_main(['sine_disturbance'] + args)
    err = capsys.readouterr().err
    assert code == 2, f'{args}: exit {code}, 2 wanted'
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in err, f'{args}: not one line:\n{err}'
    assert all(word in lines[0] for word in words), f'{args}: {lines[0]!r} lacks {words}'


def test_min_max_n_gives_evenly_spaced_values():
    setting = parse_setting('dob.tau=0.0005:0.0015:3')
    assert setting.values == pytest.approx((0.0005, 0.001, 0.0015), rel=1e-15), setting.values
    assert parse_setting('dob.order=2:4:3').values == (2, 3, 4), 'integer parameter'
    with pytest.raises(ConfigError, match='dob.order'):
        parse_setting('dob.order=2:3:3')


def test_existing_json_is_kept_unless_overwrite(tmp_path, capsys):
    out = tmp_path / 'mine.json'
    out.write_text('keep', encoding='utf-8')
    code = sweep_main(['sine_disturbance', '--set', 'kp=10.0', '--json', str(out)])
    assert code == 2 and out.read_text(encoding='utf-8') == 'keep', \
        f'exit {code}; an existing --json was replaced'
    assert 'overwrite' in capsys.readouterr().err, 'the refusal names --overwrite'
    code = sweep_main(['sine_disturbance', '--set', 'kp=10.0', '--json', str(out),
                       '--overwrite'])
    assert code == 0 and json.loads(out.read_text(encoding='utf-8'))['cases'], \
        '--overwrite replaces it'


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_on_a_terminal_only(capsys, monkeypatch):
    assert sweep_main(['step_disturbance', '--set', 'kp=9.0,10.0']) == 0, 'sweep failed'
    assert '\r' not in capsys.readouterr().err, 'a bar was drawn on a stderr that is no terminal'
    terminal = _Terminal()
    monkeypatch.setattr('sys.stdout', _Terminal())
    bar = ProgressBar(terminal)
    for done in (0, 50, 100):
        bar(done, 100)
    bar.close()
    text = terminal.getvalue()
    assert '\r' in text and '100/100' in text and text.endswith('\n'), repr(text)
    for stderr, stdout in ((io.StringIO(), _Terminal()), (_Terminal(), io.StringIO())):
        monkeypatch.setattr('sys.stdout', stdout)
        bar = ProgressBar(stderr)
        bar(50, 100)
        bar.close()
        assert stderr.getvalue() == '' and stdout.getvalue() == '', \
            f'a bar was drawn with stderr a terminal: {stderr.isatty()}, stdout: {stdout.isatty()}'


def test_progress_reaches_every_simulated_step():
    calls = []
    result = sweep(experiment_files('sine_disturbance', 'pid_dob'),
                   [parse_setting('dob.tau=0.001,0.002,0.003')],  # all vectorised
                   name='sine_disturbance',
                   progress=lambda done, total: calls.append((done, total)))
    total = 8000 * result['runs']
    assert calls and calls[-1] == (total, total), \
        f'last progress {calls[-1] if calls else None}, ({total}, {total}) wanted'
    assert all(a[0] <= b[0] for a, b in zip(calls, calls[1:])), 'progress went back'
