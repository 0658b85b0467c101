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
The report reads what the bag says (issue 21 req 3), no ROS.

Bags are written from the offline simulator with the parameters the recorder
would store (:mod:`dob_servo.report.synthetic`). The reference values are
computed here, from the simulator's arrays with a least-squares fit of the
tests or from the transfer-function coefficients with numpy, not with the
report's code:

- a realtime sine-disturbance pair gets amplitude and attenuation rows, its
  prediction the sampled loop at the command age the bag records (the plant's
  statistics, or its states' ``command_t``), not at the age its samples were
  made with; a lockstep run with a recorded ``command_delay`` at that delay;
- a disturbance whose samples differ from its recorded amplitude by more than
  5 % is flagged with both numbers, and one within 5 % is not;
- a recorded sine whose samples are held (a 30-ms stall, 0.544 V off) is read
  from the parameters, predicted from them, and flagged; samples held a single
  period (a realtime plant's normal lag) are counted, not flagged;
- three DOB runs with different tau get three labels naming tau, distinct
  colours and three robust-stability sections, each with its own ||Delta Q||;
- the eq. (12) caption follows the verdict;
- a bag without recorded parameters is recognised from its samples and says so.
"""

import dataclasses
import json
from pathlib import Path

from dob_servo.core.config import (controller_config_from_params, experiment_files,
                                   merge_params_files, profile_spec)
from dob_servo.core.settings import ExperimentConfig, PlantConfig
from dob_servo.core.simulate import simulate
from dob_servo.report import cli as report_cli
from dob_servo.report import synthetic
from dob_servo.report.markdown import bode_caption
from dob_servo.report.recorded_signals import NO_RECORD
import numpy as np
import pytest
from test_report import steady_amplitude

#: Applied-input DOB against PID alone at a constant 3-step command delay, 8-s sine
#: disturbance run, fit after 4 s (bench/results/delay.json, docs/DELAY.md: 30.7x).
DELAY3_ATTENUATION = 30.7
#: Relative agreement of the report's predicted ratio with the one fitted here.
RATIO_RTOL = 1e-6


def params_of(variant, experiment='sine_disturbance', **changes):
    """Return the merged params of a paper run with ``{node: {name: value}}`` changes."""
    params = merge_params_files(experiment_files(experiment, variant))
    for node, values in changes.items():
        params.setdefault(node, {}).update(values)
    return params


def simulate_params(params, delay_steps=0):
    """Simulate the run that `params` describe, every command `delay_steps` late."""
    return simulate(ExperimentConfig(
        plant=PlantConfig.from_params(params['plant']),
        controller=controller_config_from_params(params['controller']),
        reference=profile_spec(params['reference']),
        disturbance=profile_spec(params['disturbance']), delay_steps=delay_steps))


def amplitude(t, y, frequency_hz=1.0, t_min=4.0):
    """Return the amplitude of y at a known frequency, fitted over whole periods after t_min."""
    return steady_amplitude(t, y, frequency_hz, t_min)


def realtime_stats(age_p50):
    """Return a realtime plant's statistics record with a median command age of `age_p50`."""
    run = {'mode': 'realtime', 'steps': 8000, 'missed_periods': 0, 'missed_percent': 0.0,
           'command_age_p50_periods': float(age_p50), 'command_age_p99_periods': 3.0,
           'command_age_max_periods': 3, 'period_error_p99_ms': 0.05,
           'steps_without_command': 0}
    return {'run': run}


def run_report(*args, figures=False):
    """Run the report CLI here; return its JSON and report.md."""
    out = Path(args[-1])
    argv = [str(a) for a in args[:-1]] + ['--out', str(out)]
    code = report_cli.main(argv + ([] if figures else ['--no-figures']))
    assert code == 0, f'report {argv} exited with {code}'
    data = json.loads((out / 'report.json').read_text(encoding='utf-8'))
    return data, (out / 'report.md').read_text(encoding='utf-8')


def entry(data, quantity, where='measured'):
    """Return the comparison entry of `quantity` of the first comparison."""
    comparison = data['comparisons'][0]
    assert 'note' not in comparison, f"runs not paired: {comparison}"
    found = [e for e in comparison[where] if e['quantity'] == quantity]
    assert found, f"no {quantity!r} row in {[e['quantity'] for e in comparison[where]]}"
    return found[0]


# -- realtime runs ---------------------------------------------------------------------------

REALTIME = {'plant': {'mode': 'realtime'}, 'controller': {'dob.input': 'applied'}}


@pytest.fixture(scope='module')
def realtime_pair(tmp_path_factory):
    """
    Write a realtime sine-disturbance pair: samples made with every command 1 step late.

    The plant's statistics of the bags say a median command age of 3 periods, so the
    report must predict at 3 steps, not at the 1 the samples were made with.
    """
    work = tmp_path_factory.mktemp('realtime')
    results = {}
    for variant in ('pid', 'pid_dob'):
        params = params_of(variant, **REALTIME)
        results[variant] = simulate_params(params, delay_steps=1)
        synthetic.write_result_bag(results[variant], str(work / variant), parameters=params,
                                   plant_stats=realtime_stats(3))
    return work, results


def test_realtime_pair_gets_amplitude_and_attenuation_rows(realtime_pair, tmp_path):
    work, results = realtime_pair
    data, text = run_report(work / 'pid', work / 'pid_dob', tmp_path / 'r')
    measured = {v: amplitude(results[v].t, results[v].y) for v in results}
    row = entry(data, 'periodic output amplitude')
    assert row['without_dob'] == pytest.approx(measured['pid'], rel=RATIO_RTOL), \
        f"PID amplitude {row['without_dob']} rad, fitted here {measured['pid']} rad"
    assert row['ratio'] == pytest.approx(measured['pid'] / measured['pid_dob'], rel=RATIO_RTOL), \
        f"measured ratio {row['ratio']}, fitted here {measured['pid'] / measured['pid_dob']}"
    for section in data['runs']:
        assert section['disturbance']['kind'] == 'sine' and \
            section['signals']['source']['disturbance'] == 'parameters', \
            f"{section['label']}: disturbance {section['disturbance']}, {section['signals']}"
    assert 'not recognised' not in text, 'report.md still says the disturbance is not recognised'


def test_realtime_prediction_is_the_sampled_loop_at_the_recorded_command_age(
        realtime_pair, tmp_path):
    work, _ = realtime_pair
    data, text = run_report(work / 'pid', work / 'pid_dob', tmp_path / 'r')
    at_three = {v: simulate_params(params_of(v, **REALTIME), delay_steps=3)
                for v in ('pid', 'pid_dob')}
    expected = {v: amplitude(result.t, result.y) for v, result in at_three.items()}
    ratio = expected['pid'] / expected['pid_dob']
    assert ratio == pytest.approx(DELAY3_ATTENUATION, abs=0.05), \
        f'independent ratio at 3 steps {ratio}, docs/DELAY.md {DELAY3_ATTENUATION}x'
    row = entry(data, 'periodic output amplitude', 'predicted')
    assert row['ratio'] == pytest.approx(ratio, rel=RATIO_RTOL), \
        f"predicted ratio {row['ratio']}, the sampled loop at 3 steps gives {ratio}"
    measured = entry(data, 'periodic output amplitude')['ratio']
    assert abs(measured / row['ratio'] - 1.0) > 0.2, \
        f"measured {measured} and predicted {row['ratio']} agree: the test cannot tell ages"
    for section in data['runs']:
        prediction = section['prediction']
        assert (prediction['method'], prediction['delay_steps']) == ('sampled', 3), \
            f"{section['label']}: prediction {prediction}"
    assert 'every command 3 step(s) late' in text, 'report.md does not say how it predicted'


def test_realtime_command_age_from_the_plant_states(tmp_path):
    """Without statistics, the command age is read from the plant states' command_t."""
    params = params_of('pid', **REALTIME)
    params['plant']['duration'] = 3.0
    result = simulate_params(params, delay_steps=2)
    synthetic.write_result_bag(result, str(tmp_path / 'pid'), parameters=params,
                               command_age_steps=2)
    data, _ = run_report(tmp_path / 'pid', tmp_path / 'r')
    prediction = data['runs'][0]['prediction']
    assert (prediction['method'], prediction['delay_steps']) == ('sampled', 2), \
        f'prediction {prediction}'
    # the sampled loop at the samples' own delay is the run itself
    predicted = data['runs'][0]['predicted']['errors']['iae']
    measured = data['runs'][0]['measured']['errors']['iae']
    assert predicted == pytest.approx(measured, rel=1e-9), \
        f'IAE predicted {predicted}, measured {measured} (same loop, same delay)'


def test_lockstep_command_delay_is_predicted_at_the_recorded_delay(tmp_path):
    """A lockstep plant with command_delay 3 is the simulator at 3 steps (docs/USAGE.md)."""
    params = params_of('pid_dob', plant={'command_delay': 3}, controller={'dob.input': 'applied'})
    params['plant']['duration'] = 3.0
    result = simulate_params(params, delay_steps=3)
    synthetic.write_result_bag(result, str(tmp_path / 'pid_dob'), parameters=params,
                               command_age_steps=3)
    data, text = run_report(tmp_path / 'pid_dob', tmp_path / 'r')
    section = data['runs'][0]
    assert (section['prediction']['method'], section['prediction']['delay_steps']) == \
        ('sampled', 3), f"prediction {section['prediction']}"
    predicted = section['predicted']['errors']['iae']
    measured = section['measured']['errors']['iae']
    assert predicted == pytest.approx(measured, rel=1e-9), \
        f'IAE predicted {predicted}, measured {measured}: the same loop at the same delay'
    assert "3 step(s) late: the command delay 3 periods, from the plant's recorded " \
        'command_delay' in text, 'report.md does not say how the run was predicted'


# -- samples against the recorded parameters -------------------------------------------------

@pytest.fixture(scope='module')
def sine_results():
    """Simulate the 3 V sine-disturbance pair (3 s)."""
    out = {}
    for variant in ('pid', 'pid_dob'):
        params = params_of(variant)
        params['plant']['duration'] = 3.0
        out[variant] = (simulate_params(params), params)
    return out


@pytest.mark.parametrize('recorded, flagged', [(3.3, True), (3.1, False)])
def test_disturbance_amplitude_mismatch_is_flagged(sine_results, tmp_path, recorded, flagged):
    for variant, (result, params) in sine_results.items():
        params = json.loads(json.dumps(params))
        params['disturbance']['amplitude'] = recorded   # the samples are 3 V
        synthetic.write_result_bag(result, str(tmp_path / variant), parameters=params)
    data, text = run_report(tmp_path / 'pid', tmp_path / 'pid_dob', tmp_path / 'r')
    for section in data['runs']:
        check = [c for c in section['signals']['checks'] if c['signal'] == 'disturbance'][0]
        result = sine_results[section['label']][0]
        fitted = amplitude(result.t, result.d, t_min=0.0)
        assert check['measured'] == pytest.approx(fitted, rel=1e-6) and \
            check['recorded'] == recorded, f'check {check}, fitted here {fitted} V'
        assert check['flagged'] is flagged, \
            f'{recorded} V recorded, {fitted:.4g} V applied ' \
            f"({100 * (fitted / recorded - 1):.1f} %): flagged {check['flagged']}"
        reference = [c for c in section['signals']['checks'] if c['signal'] == 'reference'][0]
        assert not reference['flagged'], f'the matching reference is flagged: {reference}'
        if flagged:
            flag = section['signals']['flags'][0]
            for number in (f'{fitted:.4g} V', f'{recorded:.4g} V'):
                assert number in flag, f'flag {flag!r} does not name {number}'
            assert flag in text, f'report.md does not show the flag {flag!r}'
    mismatch = data['comparisons'][0].get('mismatch', {})
    if flagged:
        assert sorted(mismatch) == ['pid', 'pid_dob'], f'comparison mismatch {mismatch}'
        assert '**MISMATCH**' in text, 'report.md does not mark the mismatch'
    else:
        assert not mismatch and '**MISMATCH**' not in text, f'flagged within 5 %: {mismatch}'


#: A 30-ms stall of the disturbance source from the zero crossing at 1 s, and single held
#: samples (a sample a period late) every 50 steps: the realtime bag of issue 21 has 106
#: held samples, up to 0.57 V off its recorded 3 V sine.
STALL_START, STALL_STEPS, JITTER_EVERY = 1000, 30, 50


def held_disturbance(d, stall):
    """Return `d` with a sample held every JITTER_EVERY steps and, if `stall`, the stall."""
    held = d.copy()
    k = np.arange(d.size)
    single = (k % JITTER_EVERY == 25) & ((k < STALL_START - 1) | (k > STALL_START + STALL_STEPS))
    held[single] = d[np.flatnonzero(single) - 1]
    if stall:
        held[STALL_START:STALL_START + STALL_STEPS] = d[STALL_START - 1]
    return held, int(np.count_nonzero(single)) + (STALL_STEPS if stall else 0)


@pytest.mark.parametrize('stall', [True, False])
def test_held_disturbance_samples_are_checked_against_the_recorded_sine(
        sine_results, tmp_path, stall):
    """The signal and the prediction come from the parameters; the samples only check them."""
    (pid, pid_params), (dob, dob_params) = sine_results['pid'], sine_results['pid_dob']
    d, held = held_disturbance(dob.d, stall)
    synthetic.write_result_bag(pid, str(tmp_path / 'pid'), parameters=pid_params)
    synthetic.write_result_bag(dataclasses.replace(dob, d=d), str(tmp_path / 'pid_dob'),
                               parameters=dob_params)
    synthetic.write_result_bag(dob, str(tmp_path / 'clean'), parameters=dob_params)
    data, text = run_report(tmp_path / 'pid', tmp_path / 'pid_dob', tmp_path / 'r')
    clean, _ = run_report(tmp_path / 'clean', tmp_path / 'c')
    section = [s for s in data['runs'] if s['label'] == 'pid_dob'][0]
    assert section['disturbance'] == dict(clean['runs'][0]['disturbance']) and \
        (section['disturbance']['kind'], section['disturbance']['amplitude'],
         section['disturbance']['frequency_hz'], section['signals']['source']['disturbance']) \
        == ('sine', 3.0, 1.0, 'parameters'), f"disturbance {section['disturbance']}"
    assert section['predicted'] == clean['runs'][0]['predicted'], \
        'the prediction changed with the samples: it must come from the recorded sine'
    check = [c for c in section['signals']['checks'] if c['signal'] == 'disturbance'][0]
    ideal = 3.0 * np.sin(2.0 * np.pi * dob.t)          # the recorded profile, closed form
    late = 3.0 * abs(np.sin(2.0 * np.pi * dob.t[STALL_START - 1]) -
                     np.sin(2.0 * np.pi * dob.t[STALL_START + STALL_STEPS - 2])) if stall else 0.0
    assert check['held_samples'] == held, f"held samples {check['held_samples']}, made {held}"
    assert check['late_deviation'] == pytest.approx(late, rel=1e-9, abs=1e-12), \
        f"deviation beyond a period {check['late_deviation']} V, the stall's {late} V"
    assert check['max_deviation'] == pytest.approx(float(np.max(np.abs(d - ideal))), rel=1e-9), \
        f"largest deviation {check['max_deviation']} V"
    assert abs(check['relative_difference']) < 0.05, f'fitted amplitude off by > 5 %: {check}'
    if stall:
        assert late == pytest.approx(0.5439, abs=1e-4), f'the stall is {late} V off'
        assert late / 3.0 > 0.05 and check['flagged'] and \
            check['reasons'] == ['deviation from the recorded profile'], \
            f'a {late:.3g} V stall ({100 * late / 3:.1f} % of 3 V) not flagged: {check}'
        assert f'{held} held sample(s)' in check['text'] and f'{late:.4g} V' in check['text']
        assert data['comparisons'][0]['mismatch'] == {'pid_dob': [check['text']]}, \
            f"comparison mismatch {data['comparisons'][0].get('mismatch')}"
        assert f"**MISMATCH** (deviation from the recorded profile): {check['text']}" in text
    else:
        assert not check['flagged'] and not data['comparisons'][0]['mismatch'], \
            f'samples a period late flagged: {check}'
        assert f'{held} held sample(s)' in text, 'report.md does not count the held samples'


def test_bag_without_parameters_is_recognised_and_says_so(sine_results, tmp_path):
    result, _ = sine_results['pid']
    synthetic.write_result_bag(result, str(tmp_path / 'bare'))
    data, text = run_report(tmp_path / 'bare', tmp_path / 'r')
    signals = data['runs'][0]['signals']
    assert signals['source'] == {'reference': 'samples', 'disturbance': 'samples'}, signals
    assert f'disturbance {NO_RECORD}' in signals['notes'], signals['notes']
    assert data['runs'][0]['disturbance']['amplitude'] == pytest.approx(3.0, rel=1e-6), \
        f"recognised {data['runs'][0]['disturbance']}"
    assert 'recognised from the recorded samples' in text and NO_RECORD in text, \
        'report.md does not say the signals were recognised from the samples'


# -- several designs -------------------------------------------------------------------------

TAUS = (0.0005, 0.001, 0.005)


def delta_q_norm(params):
    """Return max |Delta(jw) Q(jw)| over a dense grid, Delta = P/Pn - 1, from the coefficients."""
    c = params['controller']
    tau = c['dob.tau']
    w = np.logspace(-6, 6, 200001)
    s = 1j * w
    p = np.polyval(params['plant']['model.num'], s) / np.polyval(params['plant']['model.den'], s)
    pn = np.polyval(c['nominal.num'], s) / np.polyval(c['nominal.den'], s)
    q = 1.0 / (tau * tau * s * s + 2.0 * tau * s + 1.0)
    return float(np.max(np.abs((p / pn - 1.0) * q)))


def write_tau_bags(work):
    """Write PID and three DOB runs with tau = 0.5, 1 and 5 ms (3 s) in `work`."""
    bags, params = [], {}
    runs = [('pid', 'pid', 0.001)] + [(f'dob_tau{t:g}', 'pid_dob', t) for t in TAUS]
    for name, variant, tau in runs:
        params[name] = params_of(variant, controller={'dob.tau': tau})
        params[name]['plant']['duration'] = 3.0
        result = simulate_params(params[name])
        synthetic.write_result_bag(result, str(work / name), parameters=params[name])
        bags.append(work / name)
    return bags, params


@pytest.fixture(scope='module')
def tau_report(tmp_path_factory):
    """Report on PID and three DOB runs with tau = 0.5, 1 and 5 ms (3-s runs), with figures."""
    work = tmp_path_factory.mktemp('taus')
    bags, params = write_tau_bags(work)
    data, text = run_report(*bags, work / 'r', figures=True)
    return data, text, params, work / 'r'


def test_runs_get_labels_naming_tau_and_distinct_colours(tau_report):
    data, _, _, _ = tau_report
    labels = [s['style']['label'] for s in data['runs']]
    assert labels == ['PID', 'PID + DOB, τ = 0.5 ms', 'PID + DOB, τ = 1 ms',
                      'PID + DOB, τ = 5 ms'], f'labels {labels}'
    colours = [s['style']['colour'] for s in data['runs']]
    assert len(set(colours)) == len(colours), f'colours {colours}'


def test_each_design_gets_its_robust_stability_section(tau_report):
    data, text, params, out = tau_report
    designs = data['designs']
    assert [d['name'] for d in designs] == ['τ = 1 ms', 'τ = 0.5 ms', 'τ = 5 ms'], \
        f"designs {[(d['name'], d['runs']) for d in designs]}"
    assert designs[0]['runs'] == ['pid', 'dob_tau0.001'], f"runs of the first {designs[0]}"
    for design in designs:
        name = design['runs'][-1]
        expected = delta_q_norm(params[name])
        got = design['robust_stability']['delta_q_hinf']
        assert got == pytest.approx(expected, rel=1e-3), \
            f"{design['name']}: ||Delta Q||_inf {got}, from the coefficients {expected}"
    section = text[text.index('## Robust stability'):]
    assert section.count('Small-gain test of eq. (12)') == 3, 'not three robust-stability parts'
    for i, design in enumerate(designs, 1):
        assert f"### {design['name']}" in section, f"no section for {design['name']}"
        assert (out / f'fig_bode_{i}.png').is_file(), f'no Bode figure {i}'
        assert f'(fig_bode_{i}.png)' in section, f'Bode figure {i} not linked'
    assert '{:.4g}'.format(designs[2]['robust_stability']['delta_q_hinf']) in section


# -- captions --------------------------------------------------------------------------------

def write_verdict_bags(work):
    """Write 1-s runs of the paper's models and of a nominal 5 % above the plant in `work`."""
    paper = params_of('pid_dob')
    close = params_of('pid_dob', controller={
        'nominal.num': [1.05 * c for c in paper['plant']['model.num']],
        'nominal.den': list(paper['plant']['model.den'])})
    for name, params in (('paper', paper), ('close', close)):
        params['plant']['duration'] = 1.0
        synthetic.write_result_bag(simulate_params(params), str(work / name),
                                   parameters=params)
    return paper, close


def test_bode_caption_follows_the_verdict(tmp_path):
    """The paper's models fail eq. (12) below 0.178 Hz; a nominal 5 % off the plant passes."""
    paper, close = write_verdict_bags(tmp_path)
    data, text = run_report(tmp_path / 'paper', tmp_path / 'close', tmp_path / 'r')
    failing, holding = (d['robust_stability'] for d in data['designs'])
    assert holding['delta_q_hinf'] == pytest.approx(delta_q_norm(close), rel=1e-3) and \
        holding['small_gain_satisfied'], f'the close nominal: {holding}'
    assert not failing['small_gain_satisfied'], failing
    # where |Delta Q| > 1 for the paper's models, from the coefficients
    w = 2 * np.pi * np.logspace(-4, 4, 200001)
    s = 1j * w
    p = np.polyval(paper['plant']['model.num'], s) / np.polyval(paper['plant']['model.den'], s)
    pn = np.polyval([1.53], s) / np.polyval([0.0254, 1.0, 0.0], s)
    above = np.abs((p / pn - 1.0) / (1e-6 * s * s + 2e-3 * s + 1.0)) > 1.0
    edge = w[np.flatnonzero(above)[-1]] / (2 * np.pi)
    assert above[0] and not above[np.flatnonzero(above)[-1] + 1:].any(), 'not one low band'
    caption = bode_caption(failing)
    assert 'it does not' in caption and f'below {edge:.3g} Hz' in caption, \
        f'caption {caption!r}, |Delta Q| > 1 below {edge:.4g} Hz'
    assert 'it holds' in bode_caption(holding) and 'not' not in bode_caption(holding), \
        f'caption of a passing design: {bode_caption(holding)!r}'
    section = text[text.index('## Robust stability'):]
    for rs in (failing, holding):
        assert bode_caption(rs) in section or '(fig_bode' not in section, 'caption missing'
    holds_at = section.index('**satisfied**')
    assert 'exceeds 1' not in section[holds_at:], \
        'the satisfied design is followed by a caption that says eq. (12) fails'


def test_small_gain_caption_text_for_both_verdicts():
    base = {'delta_q_hinf': 18.34, 'delta_q_peak_hz': 0.00412, 'grid_hz': [1e-4, 1e4]}
    failing = dict(base, small_gain_satisfied=False, violation_hz=[[1e-4, 0.178]])
    middle = dict(base, small_gain_satisfied=False, violation_hz=[[2.0, 30.0]])
    holding = dict(base, delta_q_hinf=0.0741, small_gain_satisfied=True, violation_hz=[])
    assert 'exceeds 1 below 0.178 Hz (||Delta Q||_inf = 18.34' in bode_caption(failing)
    assert 'exceeds 1 from 2 to 30 Hz' in bode_caption(middle), bode_caption(middle)
    assert 'it holds: ||Delta Q||_inf = 0.0741' in bode_caption(holding), bode_caption(holding)


def test_recorded_zero_initial_state_means_zeros():
    """The sampled prediction simulates the recorded plant settings as the plant reads them."""
    from dob_servo.report.models import Models
    models = Models.from_params(params_of('pid', plant={'initial_state': [0.0]}), ['bag'],
                                'recorded')
    assert models.plant_config.initial_state == (), \
        f'[0.0] must mean zeros, as in the plant node: {models.plant_config.initial_state}'
