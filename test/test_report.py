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
The ``report`` executable on bags written from the offline simulator (no DDS).

The six paper runs are simulated once and written as bags in the layout of
``scripts/paper.sh``; the CLI runs on them and its JSON is checked against
numbers computed here, directly from the simulator arrays (numpy only, not
the report code). Bad input must give one line on stderr, exit code 2 and no
traceback. The paper report and one bad input run the installed executable
as a subprocess (exit code, no traceback); the other cases call its
``main(argv)`` in this process, where an escaping exception fails the test.
"""

import json
import math
import os
from pathlib import Path
import shutil
import subprocess
import sys

from dob_servo.bag.writer import BagWriter
from dob_servo.core import loops, paper, timeresp
from dob_servo.core.xferfcn import TransferFunction
from dob_servo.report import cli as report_cli
from dob_servo.report import synthetic
from dob_servo.wire import cdr, topics
import numpy as np
import pytest

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


def report_command():
    """Return the argv prefix of the installed ``report`` console script (or an equivalent)."""
    script = Path(sys.executable).with_name('report')
    if script.is_file():
        return [str(script)]
    return [sys.executable, '-m', 'dob_servo.report']


def run_report(*args):
    """Run ``report`` as a subprocess and return the CompletedProcess."""
    env = dict(os.environ, MPLBACKEND='Agg')
    return subprocess.run(report_command() + [str(a) for a in args], capture_output=True,
                          text=True, env=env, timeout=300)


@pytest.fixture
def report_main(capsys):
    """Return ``run(*args)``: the report CLI's ``main(argv)`` run here, as a CompletedProcess."""
    def run(*args):
        capsys.readouterr()
        argv = [str(a) for a in args]
        returncode = report_cli.main(argv)
        captured = capsys.readouterr()
        return subprocess.CompletedProcess(argv, returncode, captured.out, captured.err)
    return run


def strict_json(path):
    """Load JSON refusing NaN/Infinity literals (the report writes them as strings)."""
    def refuse(name):
        raise ValueError(f'{path}: non-standard JSON constant {name}')
    return json.loads(Path(path).read_text(encoding='utf-8'), parse_constant=refuse)


@pytest.fixture(scope='module')
def paper_dir(tmp_path_factory):
    """Simulate the six paper runs and write them as OUT/<experiment>/<variant> bags."""
    out = tmp_path_factory.mktemp('paper')
    results = synthetic.write_paper_bags(str(out))
    return out, results


@pytest.fixture(scope='module')
def paper_report(paper_dir):
    """Run ``report --paper OUT --out OUT`` once; return (process, json, out, results)."""
    out, results = paper_dir
    proc = run_report('--paper', out, '--out', out)
    data = strict_json(out / 'report.json') if proc.returncode == 0 else None
    return proc, data, out, results


def run_by_label(data, label):
    matches = [s for s in data['runs'] if s['label'] == label]
    assert len(matches) == 1, f'expected one run {label}, got {[s['label'] for s in data['runs']]}'
    return matches[0]


def claim(data, key):
    matches = [c for c in data['claims'] if c['id'] == key]
    assert len(matches) == 1, f'claim {key} not found in {[c['id'] for c in data['claims']]}'
    return matches[0]


def steady_amplitude(t, y, frequency_hz, t_min):
    """Return the fitted amplitude of a known-frequency sine over whole periods after t_min."""
    periods = math.floor((t[-1] - t_min) * frequency_hz + 1e-9)
    mask = t >= t[-1] - periods / frequency_hz - 1e-9
    arg = 2.0 * np.pi * frequency_hz * t[mask]
    basis = np.column_stack((np.ones(arg.size), np.sin(arg), np.cos(arg)))
    coef, *_ = np.linalg.lstsq(basis, y[mask], rcond=None)
    return math.hypot(coef[1], coef[2])


def sine_ratio(results):
    """Return the Figs. 5-6 amplitude ratio without / with the DOB, fitted on the raw arrays."""
    amplitude = {v: steady_amplitude(results[('sine_disturbance', v)].t,
                                     results[('sine_disturbance', v)].y, 1.0, 4.0)
                 for v in ('pid', 'pid_dob')}
    return amplitude['pid'] / amplitude['pid_dob']


# -- the paper report ------------------------------------------------------------------------

@pytest.mark.slow
def test_paper_report_exit_code_and_files(paper_report):
    proc, data, out, _ = paper_report
    assert proc.returncode == 0, f'report failed ({proc.returncode}): {proc.stderr}'
    assert 'Traceback' not in proc.stderr, proc.stderr
    for name in ('report.md', 'report.json'):
        assert (out / name).is_file(), f'{name} missing in {sorted(os.listdir(out))}'
    figures = sorted(out.glob('fig_*.png'))
    assert len(figures) == 7, f'expected 3 x 2 experiment figures + Bode, got {figures}'
    for path in figures:
        assert path.read_bytes()[:8] == PNG_MAGIC, f'{path} is not a PNG'
    text = (out / 'report.md').read_text(encoding='utf-8')
    for path in figures:
        assert f']({path.name})' in text, f'{path.name} is not linked from report.md'
    assert 'config/paper.yaml' in text, 'report.md does not say where the models come from'
    assert 'delta_k - d_(k-1)' in text, 'report.md does not say which estimate error is used'
    assert 'claim lines supported' in proc.stdout, f'no summary table on stdout:\n{proc.stdout}'


def test_sine_attenuation_matches_simulator_arrays(paper_report):
    """Attenuation ratio (Figs. 5-6) within 1 % of the ratio fitted here on the raw arrays."""
    _, data, _, results = paper_report
    expected = sine_ratio(results)
    comparison = [c for c in data['comparisons'] if c['group'] == 'sine_disturbance'][0]
    entry = [e for e in comparison['measured'] if e['quantity'] == 'periodic output amplitude'][0]
    assert entry['ratio'] == pytest.approx(expected, rel=0.01), \
        f'report ratio {entry['ratio']}, from the arrays {expected}'
    assert entry['ratio_db'] == pytest.approx(20 * math.log10(expected), abs=0.1), \
        f'report {entry['ratio_db']} dB, from the arrays {20 * math.log10(expected)} dB'
    exact = comparison['frequency_domain']['ratio']
    assert exact == pytest.approx(84.5, abs=0.1), f'continuous |T_yd| ratio {exact}, paper 84.5'


def test_claims_follow_the_numbers(paper_report):
    """Verdicts of the two "2 orders" lines follow the ratio computed from the arrays."""
    _, data, _, results = paper_report
    ratio = sine_ratio(results)
    about = claim(data, 'fig5-6-about-two-orders')
    full = claim(data, 'fig5-6-two-full-orders')
    assert about['verdict'] == ('supported' if ratio >= 50 else 'not supported'), \
        f'ratio {ratio}: about-two-orders verdict {about['verdict']}'
    assert full['verdict'] == ('supported' if ratio >= 100 else 'not supported'), \
        f'ratio {ratio}: two-full-orders verdict {full['verdict']}'
    small_gain = claim(data, 'eq12-small-gain')
    assert small_gain['verdict'] == 'not supported', \
        f'||Delta Q|| is about 18.3 > 1, verdict {small_gain['verdict']}'
    norm = data['robust_stability']['delta_q_hinf']
    assert norm == pytest.approx(18.3, abs=0.05), f'||Delta Q||_inf = {norm}, expected ~18.3'
    assert data['robust_stability']['with_dob']['stable'], 'PID + DOB loop reported unstable'
    for c in data['claims']:
        assert c['verdict'] in ('supported', 'not supported'), f'{c['id']}: {c['verdict']}'


def test_step_metrics_match_simulator_arrays(paper_report):
    """Overshoot, disturbance peak and settling after 4 s from the raw step-run arrays."""
    _, data, _, results = paper_report
    for variant in ('pid', 'pid_dob'):
        res = results[('step_disturbance', variant)]
        section = run_by_label(data, f'step_disturbance/{variant}')['measured']
        before = res.t < 4.0
        overshoot = 100.0 * (np.max(res.y[before]) - 1.0)
        assert section['step']['overshoot'] == pytest.approx(overshoot, rel=1e-9), \
            f'{variant}: overshoot {section['step']['overshoot']} %, arrays {overshoot} %'
        after = res.t >= 4.0
        peak_dev = np.max(np.abs(res.y[after] - res.r[after]))
        assert section['disturbance']['peak_deviation'] == pytest.approx(peak_dev, rel=1e-9), \
            f'{variant}: peak deviation {section['disturbance']['peak_deviation']}, {peak_dev}'
        outside = np.flatnonzero(after & (np.abs(res.y - 1.0) > 0.02))
        settling = 0.0 if outside.size == 0 else res.t[outside[-1]] - 4.0
        assert section['disturbance']['settling_time'] == pytest.approx(settling, abs=1.5e-3), \
            f'{variant}: settling after 4 s {section['disturbance']['settling_time']}, {settling}'
        iae = np.trapezoid(np.abs(res.r - res.y), res.t)
        assert section['errors']['iae'] == pytest.approx(iae, rel=1e-9), \
            f'{variant}: IAE {section['errors']['iae']}, arrays {iae}'


def test_estimate_error_matches_simulator_arrays(paper_report):
    """Check delta - d, raw and against d of the previous step, RMS over the run."""
    _, data, _, results = paper_report
    for (experiment, variant), res in results.items():
        entry = run_by_label(data, f'{experiment}/{variant}')['estimate_error']
        raw = math.sqrt(np.mean((res.delta - res.d) ** 2))
        delayed = math.sqrt(np.mean((res.delta[1:] - res.d[:-1]) ** 2))
        assert entry['used'] == 'delayed', f'headline estimate error is {entry['used']}'
        assert entry['raw']['rms'] == pytest.approx(raw, rel=1e-9), \
            f'{experiment}/{variant}: raw RMS {entry['raw']['rms']}, arrays {raw}'
        assert entry['delayed']['rms'] == pytest.approx(delayed, rel=1e-9), \
            f'{experiment}/{variant}: delayed RMS {entry['delayed']['rms']}, arrays {delayed}'


def test_tracking_and_distortion_match_simulator_arrays(paper_report):
    """Fig. 7 run: steady tracking RMS and the 2 pi Hz component of y, from the raw arrays."""
    _, data, _, results = paper_report
    for variant in ('pid', 'pid_dob'):
        res = results[('sine_tracking', variant)]
        section = run_by_label(data, f'sine_tracking/{variant}')['measured']['tracking']
        mask = res.t >= 0.5 * res.t[-1]
        e = (res.r - res.y)[mask]
        rms = math.sqrt(np.mean(e ** 2))
        assert section['steady_rms_error'] == pytest.approx(rms, rel=0.01), \
            f'{variant}: steady RMS {section['steady_rms_error']}, arrays {rms}'
        t = res.t[mask]
        columns = [np.ones(t.size)]
        for f in (1.0, 2.0 * math.pi):
            columns += [np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)]
        coef, *_ = np.linalg.lstsq(np.column_stack(columns), res.y[mask], rcond=None)
        component = math.hypot(coef[3], coef[4])
        assert section['disturbance_component_amplitude'] == pytest.approx(component, rel=1e-3), \
            f'{variant}: 2 pi Hz component {section['disturbance_component_amplitude']}, ' \
            f'arrays {component}'


def test_predictions_are_the_continuous_loop(paper_report):
    """Predicted step peak (before 4 s) within 0.5 % of timeresp.step_peak of the same loop."""
    _, data, _, _ = paper_report
    m = data['models']
    pid = m['pid']
    plant = TransferFunction(m['plant']['num'], m['plant']['den'])
    nominal = TransferFunction(m['nominal']['num'], m['nominal']['den'])
    q = TransferFunction(m['q']['num'], m['q']['den'])
    c = loops.pid_controller(pid['kp'], pid['ki'], pid['kd'], pid['derivative_filter_time'])
    for variant, loop in (('pid', loops.closed_loop(plant, c)),
                          ('pid_dob', loops.closed_loop(plant, c, nominal, q))):
        expected = timeresp.step_peak(loop.t_ry).peak
        got = run_by_label(data, f'step_disturbance/{variant}')['predicted']['step']['peak']
        assert got == pytest.approx(expected, rel=5e-3), \
            f'{variant}: predicted peak {got}, step_peak {expected}'


# -- BAG... mode -----------------------------------------------------------------------------

def test_two_bags_compared(paper_dir, tmp_path, report_main):
    out, results = paper_dir
    proc = report_main(out / 'sine_disturbance' / 'pid', out / 'sine_disturbance' / 'pid_dob',
                       '--out', tmp_path / 'r', '--no-figures')
    assert proc.returncode == 0, f'report failed: {proc.stderr}'
    data = strict_json(tmp_path / 'r' / 'report.json')
    assert [s['dob_enabled'] for s in data['runs']] == [False, True], \
        f'dob flags {[s['dob_enabled'] for s in data['runs']]}'
    comparison = data['comparisons'][0]
    entry = [e for e in comparison['measured'] if e['quantity'] == 'periodic output amplitude'][0]
    expected = sine_ratio(results)
    assert entry['ratio'] == pytest.approx(expected, rel=0.01), \
        f'ratio {entry['ratio']}, from the arrays {expected}'
    assert data['claims'] is None, 'claims are for --paper only'
    assert 'ratio' in proc.stdout, f'no comparison on stdout:\n{proc.stdout}'


def test_params_file_changes_the_models(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    params = tmp_path / 'slow_q.yaml'
    params.write_text('/controller:\n  ros__parameters:\n    dob.tau: 0.01\n', encoding='utf-8')
    proc = report_main(out / 'sine_disturbance' / 'pid', out / 'sine_disturbance' / 'pid_dob',
                       '--out', tmp_path / 'r', '--no-figures', '--params-file',
                       str(Path(__file__).resolve().parents[1] / 'config' / 'paper.yaml'),
                       '--params-file', params)
    assert proc.returncode == 0, f'report failed: {proc.stderr}'
    data = strict_json(tmp_path / 'r' / 'report.json')
    assert data['models']['q']['tau'] == pytest.approx(0.01), f'tau {data['models']['q']}'
    assert data['models']['default'] is False, 'models reported as the default'
    text = (tmp_path / 'r' / 'report.md').read_text(encoding='utf-8')
    assert str(params) in text, 'report.md does not name the params file'


# -- existing output ---------------------------------------------------------------------------

def test_refuses_an_earlier_report_and_keeps_user_files(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    bags = (out / 'sine_disturbance' / 'pid', out / 'sine_disturbance' / 'pid_dob')
    target = tmp_path / 'thesis'
    (target / 'sub').mkdir(parents=True)
    user = {'thesis.txt': b'chapter 1\n', 'sub/data.csv': b't,y\n'}
    for name, data in user.items():
        (target / name).write_bytes(data)
    proc = report_main(*bags, '--out', f'{target}/', '--no-figures')  # other files: allowed
    assert proc.returncode == 0, f'report refused a directory of other files: {proc.stderr}'
    earlier = {p.name: p.read_bytes() for p in target.iterdir() if p.is_file()}
    assert set(earlier) == {'thesis.txt', 'report.md', 'report.json'}, f'files {set(earlier)}'
    proc = report_main(*bags, '--out', target, '--no-figures')
    assert_one_line_error(proc, target, 'report.json', '--overwrite')
    after = {p.name: p.read_bytes() for p in target.iterdir() if p.is_file()}
    assert after == earlier, 'a refused report changed files'
    (target / 'report.md').write_text('an edited report\n', encoding='utf-8')
    proc = report_main(*bags, '--out', target, '--no-figures', '--overwrite')
    assert proc.returncode == 0, f'report --overwrite failed: {proc.stderr}'
    text = (target / 'report.md').read_text(encoding='utf-8')
    assert text != 'an edited report\n', 'report --overwrite did not replace report.md'
    for name, data in user.items():
        assert (target / name).read_bytes() == data, f'report changed the user file {name}'


def test_refuses_earlier_figures(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    (tmp_path / 'r').mkdir()
    (tmp_path / 'r' / 'fig_bode.png').write_bytes(b'an earlier figure')
    proc = report_main(out / 'sine_disturbance' / 'pid', out / 'sine_disturbance' / 'pid_dob',
                       '--out', tmp_path / 'r')
    assert_one_line_error(proc, 'fig_bode.png', '--overwrite')
    assert (tmp_path / 'r' / 'fig_bode.png').read_bytes() == b'an earlier figure', \
        'a refused report replaced a figure'


# -- bad input -------------------------------------------------------------------------------

def assert_one_line_error(proc, *needles):
    assert proc.returncode == 2, f'exit code {proc.returncode}, stderr {proc.stderr!r}'
    assert 'Traceback' not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, f'expected one line on stderr, got {lines}'
    for needle in needles:
        assert str(needle) in lines[0], f'{needle!r} not in {lines[0]!r}'


def test_missing_bag(paper_dir, tmp_path):
    out, _ = paper_dir
    missing = tmp_path / 'nope'
    proc = run_report(out / 'sine_disturbance' / 'pid', missing, '--out', tmp_path / 'r')
    assert_one_line_error(proc, missing, 'no such bag')
    assert not (tmp_path / 'r' / 'report.json').exists(), 'a report was written for bad input'


def test_truncated_mcap(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    bag = tmp_path / 'cut'
    shutil.copytree(out / 'sine_disturbance' / 'pid', bag)
    mcap_file = next(bag.glob('*.mcap'))
    os.truncate(mcap_file, mcap_file.stat().st_size // 2)
    proc = report_main(out / 'sine_disturbance' / 'pid_dob', bag, '--out', tmp_path / 'r')
    assert_one_line_error(proc, mcap_file.name)


def test_not_a_bag(tmp_path, report_main):
    junk = tmp_path / 'junk.mcap'
    junk.write_text('this is not an mcap file\n', encoding='utf-8')
    proc = report_main(junk, junk, '--out', tmp_path / 'r')
    assert_one_line_error(proc, junk.name)


def test_bag_without_controller_state(tmp_path, report_main):
    bag = tmp_path / 'plant_only'
    label = ','.join(topics.PLANT_STATE_FIELDS)
    with BagWriter(str(bag)) as writer:
        cid = writer.add_topic(topics.PLANT_STATE, topics.MULTI_ARRAY_TYPE)
        for k in range(10):
            writer.write(cid, k * 1_000_000, cdr.encode_float64_multi_array(
                label, [k * 1e-3] + [0.0] * (len(topics.PLANT_STATE_FIELDS) - 1)))
    proc = report_main(bag, bag, '--out', tmp_path / 'r')
    assert_one_line_error(proc, bag, topics.CONTROLLER_STATE)


def test_unknown_required_topic(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    bag = out / 'step_disturbance' / 'pid'
    proc = report_main(bag, out / 'step_disturbance' / 'pid_dob', '--out', tmp_path / 'r',
                       '--require', '/no/such/topic')
    assert_one_line_error(proc, bag, '/no/such/topic')


def test_paper_layout_incomplete(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    partial = tmp_path / 'partial'
    shutil.copytree(out / 'step_disturbance', partial / 'step_disturbance')
    proc = report_main('--paper', partial, '--out', partial)
    assert_one_line_error(proc, 'sine_disturbance', 'missing')


def test_missing_params_file(paper_dir, tmp_path, report_main):
    out, _ = paper_dir
    proc = report_main(out / 'step_disturbance' / 'pid', out / 'step_disturbance' / 'pid_dob',
                       '--out', tmp_path / 'r', '--params-file', tmp_path / 'none.yaml')
    assert_one_line_error(proc, 'none.yaml')


# -- pieces ----------------------------------------------------------------------------------

def test_signal_recognition():
    from dob_servo.report.recognition import recognise
    t = np.arange(8000) * 1e-3
    none = recognise(t, np.zeros_like(t))
    assert none.kind == 'none', f'zeros recognised as {none}'
    step = recognise(t, np.where(t >= 4.0, 0.5, 0.0))
    assert (step.kind, step.amplitude, step.start_time) == ('step', 0.5, 4.0), f'{step}'
    constant = recognise(t, np.ones_like(t))
    assert (constant.kind, constant.amplitude, constant.start_time) == ('step', 1.0, 0.0), \
        f'constant recognised as {constant}'
    sine = recognise(t, 5.0 * np.sin(2 * np.pi * 2 * np.pi * t))
    assert sine.kind == 'sine', f'sine recognised as {sine}'
    assert sine.frequency_hz == pytest.approx(2 * np.pi, rel=1e-6), f'{sine.frequency_hz} Hz'
    assert sine.amplitude == pytest.approx(5.0, rel=1e-6), f'amplitude {sine.amplitude}'
    noise = recognise(t, np.random.default_rng(1).normal(size=t.size))
    assert noise.kind == 'other', f'noise recognised as {noise}'


def test_foh_response_equals_lsim():
    """The fast prediction path gives the samples of timeresp.lsim (scipy) to round-off."""
    from dob_servo.report.predictions import foh_response
    pid = loops.pid_controller(10.0, 40.0, 0.2, 1e-4)
    m = paper.paper_models()
    loop = loops.closed_loop(m.plant, pid, m.nominal, m.q)
    t = np.arange(3000) * 1e-3
    for name, model, u in (('step r', loop.t_ry, np.ones_like(t)),
                           ('sine d', loop.t_yd, 3.0 * np.sin(2 * np.pi * t)),
                           ('late step d', loop.t_yd, np.where(t >= 1.0, 0.5, 0.0))):
        expected = timeresp.lsim(model, t, u)
        got = foh_response(model, 1e-3, u)
        scale = np.max(np.abs(expected))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * scale,
                                   err_msg=f'{name}: FOH modal response differs from lsim')
