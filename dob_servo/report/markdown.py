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
Render the report data as ``report.md`` and as a short terminal summary.

Values come from :mod:`dob_servo.report.sections` (and the claims from
:mod:`dob_servo.report.claims`); nothing is computed here.
"""

import math

from .models import loop_key
from .recorded_signals import MISMATCH_LIMIT
from .sections import BAND
from .timing import RULE, timing_text

__all__ = ['bode_caption', 'EFFORT_ROWS', 'fmt', 'METRIC_ROWS', 'models_text', 'render',
           'terminal_summary']

#: Rows of the per-group metric table: (label, unit, path into a metrics section).
METRIC_ROWS = (
    ('rise time 10-90 %', 's', ('step', 'rise_time')),
    ('peak', 'rad', ('step', 'peak')),
    ('peak time', 's', ('step', 'peak_time')),
    ('overshoot', '%', ('step', 'overshoot')),
    (f'settling time ({100 * BAND:g} %)', 's', ('step', 'settling_time')),
    ('steady-state error', 'rad', ('step', 'steady_state_error')),
    ('IAE of r - y (run)', 'rad s', ('errors', 'iae')),
    ('ISE of r - y (run)', 'rad^2 s', ('errors', 'ise')),
    ('ITAE of r - y (run)', 'rad s^2', ('errors', 'itae')),
    ('peak |y - r| after disturbance', 'rad', ('disturbance', 'peak_deviation')),
    ('RMS y - r after disturbance', 'rad', ('disturbance', 'rms_deviation')),
    ('recovery (2 % of peak deviation)', 's', ('disturbance', 'recovery_time')),
    (f'settling after disturbance ({100 * BAND:g} %)', 's',
     ('disturbance', 'settling_time')),
    ('periodic amplitude of y', 'rad', ('disturbance', 'periodic', 'amplitude')),
    ('RMS tracking error (steady)', 'rad', ('tracking', 'steady_rms_error')),
    ('max tracking error (steady)', 'rad', ('tracking', 'steady_max_error')),
    ('fundamental gain |y|/|r|', '', ('tracking', 'fundamental_gain')),
    ('distortion (non-fundamental / fundamental RMS)', '', ('tracking', 'distortion')),
    ('disturbance component of y', 'rad', ('tracking', 'disturbance_component_amplitude')),
)

#: Rows that exist only for the measured run (no continuous prediction).
EFFORT_ROWS = (
    ('effort peak |u|', 'V', ('effort', 'peak')),
    ('effort RMS u', 'V', ('effort', 'rms')),
    ('time in saturation', 's', ('saturation', 'seconds')),
    ('delta - d(k-1) RMS (steady)', 'V', ('estimate_error', 'delayed', 'steady_rms')),
    ('delta - d(k) RMS (steady)', 'V', ('estimate_error', 'raw', 'steady_rms')),
)


def fmt(value, unit='', digits=4):
    """Format a number with its unit; ``inf`` durations read 'not reached'."""
    if value is None:
        return 'n/a'
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    value = float(value)
    if math.isnan(value):
        return 'n/a'
    if math.isinf(value):
        return 'not reached' if unit == 's' else ('inf' if value > 0 else '-inf')
    text = f'{value:.{digits}g}'
    return f'{text} {unit}'.rstrip() if unit else text


def _get(section, keys):
    for key in keys:
        if not isinstance(section, dict) or key not in section:
            return None
        section = section[key]
    return section


def _table(header, rows):
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(str(c).replace('|', '\\|') for c in row) + ' |' for row in rows]
    return lines


def _poly_text(coefficients):
    terms = []
    degree = len(coefficients) - 1
    for k, c in enumerate(coefficients):
        power = degree - k
        if c == 0.0:
            continue
        s = '' if power == 0 else ('s' if power == 1 else f's^{power}')
        terms.append(f'{c:.6g}' + (f' {s}' if s else ''))
    return ' + '.join(terms) or '0'


def _models_lines(models):
    poly = {name: [_poly_text(models[name][part]) for part in ('num', 'den')]
            for name in ('plant', 'nominal', 'q')}
    return [
        '- P(s) = ({0[0]}) / ({0[1]}) rad/V'.format(poly['plant']),
        '- Pn(s) = ({0[0]}) / ({0[1]}) rad/V'.format(poly['nominal']),
        '- Q(s) = ({0[0]}) / ({0[1]}), tau = {q[tau]:g} s, N = {q[order]}, '
        'r = {q[relative_degree]}, DOB discretisation {dob_method}, sample time '
        '{sample_time:g} s'.format(poly['q'], **{'dob_method': 'tustin', **models}),
        '- C(s) = {pid[kp]:g} + {pid[ki]:g}/s + {pid[kd]:g} s/'
        '({pid[derivative_filter_time]:g} s + 1)'.format(**models),
    ]


def _source_text(models, params_files):
    origin = models.get('origin', 'default' if models['default'] else 'files')
    if origin == 'recorded':
        return ('Each run is predicted from the parameters its nodes ran with, recorded in '
                "its bag (the `dob_servo.parameters` metadata record). The first run's "
                f"({models['note']}):")
    if origin == 'files':
        return ('The predictions and the robust-stability check use the params file(s) ' +
                ', '.join(f'`{p}`' for p in params_files) + ' given with `--params-file`, '
                'which override the parameters recorded in the bags:')
    lead = models.get('note', '')
    lead = f'Note: {lead}. ' if lead.startswith('predictions from') else ''
    return (f'{lead}The predictions and the robust-stability check use the package default '
            "`config/paper.yaml` (the paper's section 3 models; pass `--params-file` to use "
            'others):')


def models_text(models, params_files, runs=()):
    """
    Return the paragraph that states where the models come from, and the models.

    Parameters
    ----------
    models : dict
        ``report['models']`` (:meth:`Models.describe` of the first run).
    params_files : sequence of str
        The ``--params-file`` arguments.
    runs : list of dict
        The run sections; those recorded with other models, or whose models
        come from elsewhere, are listed after the models.

    """
    lines = ['**Models.** ' + _source_text(models, params_files), '']
    lines += _models_lines(models)
    others = [s for s in runs if 'models' in s and (
        s['models'].get('note') != models.get('note') or loop_key(s['models']) !=
        loop_key(models))]
    for section in others:
        other = section['models']
        lines += ['', f"Run {section['label']}: {other.get('note', '')}"
                  + (':' if loop_key(other) != loop_key(models) else ' (the same models).')]
        if loop_key(other) != loop_key(models):
            lines += _models_lines(other)
    if others:
        lines += ['', "Each run's predictions use its own models; the robust-stability check "
                  'and the Bode figure are given per design.']
    return lines + ['']


def _claim_rows(claims):
    rows = []
    for i, c in enumerate(claims, 1):
        rows.append([i, c['figure'], c['claim'], '{quantity}; {criterion}'.format(**c),
                     c['predicted']['text'], c['measured']['text'], f"**{c['verdict']}**"])
    return rows


def _metric_table(members):
    header = ['metric'] + ['{0} {1}'.format(m['label'], kind) for m in members
                           for kind in ('measured', 'predicted')]
    rows = []
    for label, unit, keys in METRIC_ROWS:
        values = []
        for m in members:
            values += [_get(m['measured'], keys), _get(m['predicted'], keys)]
        if all(v is None for v in values):
            continue
        rows.append([label] + [fmt(v, unit) for v in values])
    for label, unit, keys in EFFORT_ROWS:
        values = []
        for m in members:
            values += [_get(m, keys), '']
        rows.append([label] + [fmt(v, unit) if v != '' else '' for v in values])
    return _table(header, rows)


def _comparison_lines(comparisons, group):
    lines = []
    for c in comparisons:
        if c['group'] != group:
            continue
        if 'note' in c:
            lines += ['Between runs: {note}.'.format(**c), '']
            continue
        lines += ['Attenuation, `{without}` (without DOB) over `{with}` (with DOB):'.format(**c),
                  '']
        predicted = {e['quantity']: e for e in c['predicted']}
        rows = []
        for e in c['measured']:
            p = predicted.get(e['quantity'], {})
            rows.append([e['quantity'], fmt(e['without_dob'], e['unit']),
                         fmt(e['with_dob'], e['unit']), fmt(e['ratio']),
                         fmt(e['ratio_db'], 'dB'), fmt(p.get('ratio')),
                         fmt(p.get('ratio_db'), 'dB')])
        lines += _table(['quantity', 'without DOB', 'with DOB', 'ratio', 'ratio (dB)',
                         'predicted ratio', 'predicted (dB)'], rows)
        fd = c.get('frequency_domain')
        if fd:
            lines += ['', 'Exact continuous \\|T_yd(j 2 pi f)\\| at f = {frequency_hz:.6g} Hz: '
                      '{gain_without:.5g} rad/V without DOB, {gain_with:.5g} rad/V with DOB, '
                      'ratio {ratio:.4g} ({ratio_db:.2f} dB)'.format(**fd) +
                      (f" ({fd['note']})." if fd.get('note') else '.')]
        for label, reasons in c.get('untrustworthy', {}).items():
            lines += ['', f'**Untrustworthy timing:** `{label}`: ' + '; '.join(reasons) +
                      "; the ratios above are not the design's."]
        for label, flags in c.get('mismatch', {}).items():
            lines += ['', f'**Mismatch with the recorded parameters:** `{label}`: ' +
                      '; '.join(flags) + '; the measured ratios above are not of the run its '
                      'parameters describe.']
        lines.append('')
    return lines


def _timing_lines(runs):
    """Return the realtime timing section (empty when no run has statistics)."""
    timed = [s for s in runs if s.get('timing', {}).get('recorded')]
    if not timed:
        return []
    lines = ['## Realtime timing', '',
             "The realtime plant's statistics, recorded in each bag (self-check at the "
             'start, statistics at the end); ' + RULE + '.', '']
    for s in timed:
        lines.append(f"- `{s['label']}`: " + timing_text(s['timing']))
        for problem in s['timing'].get('self_check', {}).get('problems', []):
            lines.append(f'  - self-check: {problem}')
    return lines + ['']


def _estimate_lines(runs):
    rows = []
    for s in runs:
        e = s['estimate_error']
        rows.append([s['label'], fmt(e['d_rms'], 'V'), fmt(e['delayed']['rms'], 'V'),
                     fmt(e['delayed']['max_abs'], 'V'), fmt(e['delayed']['steady_rms'], 'V'),
                     fmt(e['raw']['rms'], 'V'), fmt(e['raw']['max_abs'], 'V'),
                     fmt(e['raw']['steady_rms'], 'V')])
    lines = [
        '## DOB estimate error delta - d', '',
        "delta is the controller's estimate (`/servo/controller_state` field `delta`), d the "
        'disturbance the plant applied (`/servo/plant_state` field `disturbance`), joined on '
        'the step index. delta_k is computed at step k from the outputs up to y_k, which carry '
        'the disturbance only up to d_(k-1); the error **used** is therefore delta_k - d_(k-1) '
        '("delayed"), the raw delta_k - d_k is shown next to it. delta also contains the '
        'model mismatch P != Pn seen as an equivalent input disturbance (and the response to u '
        'where P and Pn differ), so delta - d is not zero even with a perfect observer. '
        '"steady" is the second half of the run.', '']
    lines += _table(['run', 'RMS d', 'delayed RMS', 'delayed max', 'delayed RMS steady',
                     'raw RMS', 'raw max', 'raw RMS steady'], rows)
    return lines + ['']


def _poles_text(entry):
    parts = []
    for re_, im in entry:
        text = f'{re_:.4g}'
        if im:
            sign = '+' if im >= 0 else '-'
            text += f' {sign} {abs(im):.4g}j'
        parts.append(text)
    return ', '.join(parts)


def _band_text(band, grid):
    low, high = band
    if low <= grid[0] and high >= grid[-1]:
        return 'at every frequency of the grid'
    if low <= grid[0]:
        return f'below {high:.3g} Hz'
    if high >= grid[-1]:
        return f'above {low:.3g} Hz'
    return f'from {low:.3g} to {high:.3g} Hz'


def bode_caption(rs):
    """
    Return the caption of a Bode figure, from its eq. (12) verdict.

    Parameters
    ----------
    rs : dict
        :func:`dob_servo.report.robustness.robust_stability` of the design.

    """
    lead = ('Upper panel: |Q|, |1 - Q|, |S_DOB| (eq. 2) and |T_DOB| (eq. 3). Lower panel: '
            'eq. (12) asks |Delta Q| <= 1, |Q| below 1/|Delta|, at every frequency; ')
    peak = ('||Delta Q||_inf = {delta_q_hinf:.4g} at {delta_q_peak_hz:.3g} Hz'.format(**rs))
    if rs['small_gain_satisfied']:
        return lead + f'it holds: {peak} <= 1.'
    bands = rs.get('violation_hz') or []
    where = ', '.join(_band_text(b, rs.get('grid_hz', [0.0, 0.0])) for b in bands)
    return lead + (f'it does not: |Delta Q| exceeds 1 {where} ({peak}).' if where else
                   f'it does not: {peak} > 1.')


def _design_lines(design, figure, level):
    rs = design['robust_stability']

    def word(flag, yes, no):
        return yes if flag else no
    lines = []
    if level:
        lines += [f"### {design['name']}", '', 'Runs: ' +
                  ', '.join(f'`{label}`' for label in design['runs']) + '. Q(s) = ' +
                  '({0}) / ({1}), tau = {2:g} s.'.format(
                      _poly_text(design['models']['q']['num']),
                      _poly_text(design['models']['q']['den']), design['models']['q']['tau']),
                  '']
    lines += [
        'Small-gain test of eq. (12) with Delta = P/Pn - 1 (eq. 11): '
        '||Delta Q||_inf = **{delta_q_hinf:.4g}** at {delta_q_peak_rad_s:.4g} rad/s '
        '({delta_q_peak_hz:.3g} Hz), |Delta(0)| = {delta_dc:.4g}, '
        '||Delta||_inf = {delta_peak:.4g}. The condition <= 1 is '.format(**rs) +
        '**' + word(rs['small_gain_satisfied'], 'satisfied', 'not satisfied') + '**. ' +
        rs['smallest_tau']['reason'], '',
        'Closed-loop poles (continuous, configured models): with DOB ' +
        word(rs['with_dob']['stable'], 'stable', 'UNSTABLE') +
        ' (' + _poles_text(rs['with_dob']['poles']) + '); without DOB ' +
        word(rs['without_dob']['stable'], 'stable', 'UNSTABLE') +
        ' (' + _poles_text(rs['without_dob']['poles']) + ') rad/s. Inner DOB loop poles: ' +
        _poles_text(rs['dob_inner_poles']) + ' rad/s (the pole at 0 is the integrator of Pn, '
        'cancelled by the PID loop).', '']
    if figure:
        lines += [f'![Bode magnitudes]({figure})', '', bode_caption(rs), '']
    return lines


def _stability_lines(designs, figures):
    """Return the robust-stability section: one subsection per design when there are several."""
    lines = ['## Robust stability', '']
    if len(designs) > 1:
        lines += [f'{len(designs)} designs; each is analysed on its own.', '']
    for i, design in enumerate(designs):
        figure = figures[i] if i < len(figures) else ''
        lines += _design_lines(design, figure, len(designs) > 1)
    return lines


def render(report, claims=None, figures=None, command='', params_files=(), elapsed=None):
    """
    Return the text of ``report.md``.

    Parameters
    ----------
    report : dict
        From :func:`dob_servo.report.sections.build`.
    claims : list of dict, optional
        From :func:`dob_servo.report.claims.evaluate` (paper mode).
    figures : dict, optional
        ``{'bode': file, group: {'response': file, 'estimate': file}}`` relative to the report.
    command : str
        The command line, quoted in the header.
    params_files : sequence of str
        The ``--params-file`` arguments (empty for the default).
    elapsed : float, optional
        Seconds spent computing (s).

    """
    figures = figures or {}
    runs = report['runs']
    lines = ['# dob_servo report', '']
    if command:
        lines += [f'Generated by `{command}`' + (f' in {elapsed:.2f} s' if elapsed else '') +
                  f'; {len(runs)} runs.', '']
    lines += models_text(report['models'], params_files, runs)
    lines += [
        '**Predictions.** ' + _predictions_text(runs), '',
        '**Signals.** ' + _signals_source_text(runs) + ' Metrics follow from them '
        f'(step metrics before a later disturbance; settling band {100 * BAND:g} %).', '']
    if claims is not None:
        supported = sum(c['verdict'] == 'supported' for c in claims)
        lines += ["## The paper's claims", '',
                  f'{supported} of {len(claims)} claim lines supported by the measured values. '
                  'The verdict follows the measurement (the bags); "predicted" is the '
                  'continuous-time analysis. A claim that is not supported is reported as such, '
                  'with its figure; no experiment was tuned to make a claim pass.', '']
        lines += _table(['#', 'paper', 'claim', 'quantity; criterion',
                         'predicted (continuous)', 'measured (bags)', 'verdict'],
                        _claim_rows(claims))
        lines.append('')
    groups = []
    for s in runs:
        if s['group'] not in groups:
            groups.append(s['group'])
    for group in groups:
        members = [s for s in runs if s['group'] == group]
        first = members[0]
        lines += [f'## {group}', '',
                  'Reference: ' + _signal_text(first['reference'], 'rad') + '; disturbance: ' +
                  _signal_text(first['disturbance'], 'V') + '.', '']
        lines += _check_lines(members)
        for s in members:
            if 'supervisor' in s:
                lines += [f"**`{s['label']}`: {s['supervisor']['verdict']}.** Its predicted "
                          'values are left out: they are of the loop the run was configured '
                          'with, which it left.', '']
        if claims is not None:
            for c in claims:
                if c['experiment'] == group:
                    mark = {'supported': 'PASS', 'not supported': 'FAIL'}.get(c['verdict'],
                                                                              'N/A')
                    lines.append(f'- **{mark}** ' + '({figure}) {claim} -- {quantity}, criterion '
                                 '{criterion}: measured {measured[text]}; predicted '
                                 '{predicted[text]}.'.format(**c))
            lines.append('')
        figs = figures.get(group, {})
        if 'response' in figs:
            lines += ['![{0} responses]({1})'.format(group, figs['response']), '']
        if 'estimate' in figs:
            lines += ['![{0} u and δ against d]({1})'.format(group, figs['estimate']), '']
        lines += _metric_table(members) + ['']
        lines += _comparison_lines(report['comparisons'], group)
    lines += _estimate_lines(runs)
    designs = report.get('designs') or [{'name': '', 'runs': [s['label'] for s in runs],
                                         'models': report['models'],
                                         'robust_stability': report['robust_stability']}]
    lines += _stability_lines(designs, figures.get('bode', []))
    lines += _timing_lines(runs)
    lines += ['## Runs', '']
    rows = []
    for s in runs:
        flag = 'on' if s['dob_enabled'] else 'off'
        if 'supervisor' in s:
            flag += ' ({fault} at {t:.3f} s)'.format(**s['supervisor'])
        elif s['dob_changed_during_run']:
            flag += ' (changed during the run)'
        rows.append([s['label'], '`{bag}`'.format(**s), s['steps'], s['missing_steps'],
                     fmt(s['dt'], 's'), flag, s.get('timing', {}).get('note', ''),
                     ', '.join(f'{k} {v}' for k, v in sorted(s['topics'].items()))])
    lines += _table(['run', 'bag', 'steps', 'missing steps', 'dt', 'DOB', 'timing', 'messages'],
                    rows)
    lines += ['', '`report.json` holds every number above; non-finite values are the strings '
              "'inf' (not reached within the record, e.g. never settles) and 'nan'.", '']
    return '\n'.join(lines)


def _predictions_text(runs):
    """Return how the runs are predicted: the continuous loop, the sampled one, or both."""
    continuous = ('"predicted" values are the same metrics computed on the continuous-time '
                  'closed loop of `dob_servo.core.loops` (eq. 1 with the PID, the configured '
                  "models), driven on the run's time grid by its reference and disturbance "
                  'joined by straight lines (the response `scipy.signal.lsim` gives, computed '
                  'by an exact first-order-hold discretisation), with the DOB when the run had '
                  'it enabled.')
    sampled = [s['label'] for s in runs if s.get('prediction', {}).get('method') == 'sampled']
    text = continuous if len(sampled) < len(runs) else ''
    if sampled:
        text += (' ' if text else '') + (
            'A realtime run, or a lockstep run with a command delay (' +
            ', '.join(f'`{label}`' for label in sampled) + '), is predicted by the sampled '
            'loop instead: the offline simulator of its recorded settings with every command '
            "late by the run's median measured command age (realtime) or its recorded "
            '`command_delay` (lockstep); its section says by how much.')
    return text + (' Where a closed form exists (sine amplitude |T_yd(j 2 pi f)|), it is '
                   'given too.')


def _signals_source_text(runs):
    """Return where the runs' reference and disturbance come from, in one or two sentences."""
    sources = {s.get('signals', {}).get('source', {}).get(name, 'samples')
               for s in runs for name in ('reference', 'disturbance')}
    recorded = ('The reference and the disturbance are the profiles the `/reference` and '
                '`/disturbance` nodes ran with, recorded in each bag; the samples (r the '
                'controller used, d the plant applied) only check that the run did what they '
                f'say: a size (sine amplitude, step size) more than {100 * MISMATCH_LIMIT:g} % '
                'off the recorded one, or a sample further than that share of the size from '
                'the recorded profile (a period late allowed), flags the run.')
    recognised = ('The reference and the disturbance are recognised from the recorded samples '
                  '(step or sine, amplitude, onset, frequency)')
    if sources == {'parameters'}:
        return recorded
    if sources == {'samples'}:
        return recognised + ': the bags hold no recorded parameters.'
    return (recorded + ' ' + recognised + ' where a bag holds no recorded parameters; the run '
            'says so below.')


def _check_lines(members):
    """Return each run's check of its samples against its recorded signals, notes, prediction."""
    lines = []
    for s in members:
        signals = s.get('signals') or {}
        for check in signals.get('checks', []):
            mark = ('**MISMATCH** (' + ', '.join(check['reasons']) + '): '
                    if check['flagged'] else '')
            lines.append(f"- `{s['label']}`: {mark}{check['text']}.")
        for note in signals.get('notes', []):
            lines.append(f"- `{s['label']}`: {note}.")
        if s.get('prediction', {}).get('method') == 'sampled':
            lines.append(f"- `{s['label']}`: predicted by the {s['prediction']['text']}.")
    return lines + [''] if lines else []


def _signal_text(info, unit):
    kind = info['kind']
    if kind == 'none':
        return 'none'
    if kind == 'step':
        return 'step of {0} at {1}'.format(fmt(info['amplitude'], unit),
                                           fmt(info['start_time'], 's'))
    if kind == 'sine':
        return 'sine of amplitude {0} at {1}'.format(fmt(info['amplitude'], unit),
                                                     fmt(info['frequency_hz'], 'Hz', 6))
    if info.get('profile'):
        return f"{info['profile']} (neither step nor sine)"
    return 'not recognised (neither step nor sine)'


def terminal_summary(report, claims=None):
    """Return the short table printed at the end of a report run."""
    lines = []
    if claims is not None:
        width = max(len(c['id']) for c in claims)
        lines.append('claim'.ljust(width) + '  ' + 'verdict'.ljust(13) + '  measured')
        for c in claims:
            line = c['id'].ljust(width) + '  ' + c['verdict'].ljust(13) + '  '
            lines.append((line + c['measured']['text'])[:160])
        supported = sum(c['verdict'] == 'supported' for c in claims)
        lines.append(f'{supported}/{len(claims)} claim lines supported')
        return '\n'.join(lines)
    for c in report['comparisons']:
        if 'note' in c:
            lines.append('{group}: {note}'.format(**c))
            continue
        for e in c['measured']:
            lines.append('{0}: {1}: {2} -> {3}, ratio {4} ({5})'.format(
                c['group'], e['quantity'], fmt(e['without_dob'], e['unit']),
                fmt(e['with_dob'], e['unit']), fmt(e['ratio']), fmt(e['ratio_db'], 'dB')))
        for label, reasons in c.get('untrustworthy', {}).items():
            lines.append('{0}: UNTRUSTWORTHY timing of {1}: {2}'.format(
                c['group'], label, '; '.join(reasons)))
        for label, flags in c.get('mismatch', {}).items():
            lines.append('{0}: MISMATCH of {1} with its recorded parameters: {2}'.format(
                c['group'], label, '; '.join(flags)))
    if not lines:
        lines.append('{0} run(s), no comparison'.format(len(report['runs'])))
    return '\n'.join(lines)
