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
The paper's claims, checked against the continuous prediction and the bags.

Every claim has an explicit criterion, evaluated twice: on the continuous-time
prediction of :mod:`dob_servo.core.loops` (the same metrics computed on the
simulated continuous loop) and on the recorded runs. The verdict follows the
measured value only: ``supported`` or ``not supported``. Nothing is tuned to
make a claim pass; a claim the numbers do not support is reported so.

Layout of ``--paper OUT``: ``OUT/<experiment>/<pid|pid_dob>/`` bag directories
for the experiments of :data:`dob_servo.core.config.EXPERIMENTS`.
"""

import math
from pathlib import Path

from dob_servo.bag.errors import BagError
from dob_servo.core.config import CONTROLLER_VARIANTS, EXPERIMENTS

from .sections import BAND

__all__ = ['ABOUT_TWO_ORDERS', 'evaluate', 'FIGURES', 'NOT_APPLICABLE', 'paper_bags',
           'stability_claims', 'TWO_ORDERS']

#: The verdict of a claim whose run's supervisor tripped (the DOB did not run throughout).
NOT_APPLICABLE = 'not applicable'

#: Paper figure(s) of each experiment.
FIGURES = {'step_disturbance': 'Fig. 4', 'sine_disturbance': 'Figs. 5-6',
           'sine_tracking': 'Fig. 7'}

#: Ratio accepted as "about two orders of magnitude" (within a factor 2 of 100).
ABOUT_TWO_ORDERS = 50.0
#: Ratio of "two full orders of magnitude".
TWO_ORDERS = 100.0


def paper_bags(out):
    """
    List the bag directories of a paper run.

    Parameters
    ----------
    out : str
        The ``OUT`` directory of ``scripts/paper.sh``.

    Returns
    -------
    list of tuple
        ``(experiment, variant, path)`` for the 3 x 2 runs.

    Raises
    ------
    BagError
        If `out` or one of the six bag directories is missing.

    """
    root = Path(out)
    if not root.is_dir():
        raise BagError(f'{out}: no such directory (expected OUT/<experiment>/<pid|pid_dob>/)')
    found = []
    for experiment in EXPERIMENTS:
        for variant in CONTROLLER_VARIANTS:
            path = root / experiment / variant
            if not path.exists():
                raise BagError(f'{path}: no such bag (paper run {experiment}/{variant} missing)')
            found.append((experiment, variant, str(path)))
    return found


def _get(section, *keys):
    for key in keys:
        if not isinstance(section, dict) or key not in section:
            return math.nan
        section = section[key]
    return float(section) if section is not None else math.nan


def _fmt(value, unit=''):
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return 'n/a'
    if math.isinf(value):
        return 'never' if unit == 's' else ('inf' if value > 0 else '-inf')
    text = f'{value:.4g}'
    return f'{text} {unit}'.rstrip()


def _pair_text(without, with_, unit):
    return f'{_fmt(without, unit)} -> {_fmt(with_, unit)}'


class _Claim:
    """One claim: evaluated on a dict of sections keyed by 'pid'/'pid_dob'."""

    def __init__(self, key, experiment, text, quantity, criterion, test, values, unit):
        self.key = key
        self.experiment = experiment
        self.text = text
        self.quantity = quantity
        self.criterion = criterion
        self.test = test
        self.values = values
        self.unit = unit

    def evaluate(self, runs):
        entry = {'id': self.key, 'experiment': self.experiment,
                 'figure': FIGURES.get(self.experiment, ''), 'claim': self.text,
                 'quantity': self.quantity, 'criterion': self.criterion, 'unit': self.unit}
        for where in ('predicted', 'measured'):
            without, with_ = self.values(runs['pid'][where]), self.values(runs['pid_dob'][where])
            passed = bool(self.test(without, with_))
            entry[where] = {'without_dob': without, 'with_dob': with_, 'pass': passed,
                            'text': _pair_text(without, with_, self.unit)}
            if without > 0.0 and with_ > 0.0 and math.isfinite(without) and \
                    math.isfinite(with_):
                entry[where]['ratio'] = without / with_
                entry[where]['text'] += f' (ratio {without / with_:.4g})'
        entry['verdict'] = 'supported' if entry['measured']['pass'] else 'not supported'
        entry['prediction_agrees'] = entry['predicted']['pass'] == entry['measured']['pass']
        faulty = [f"{s['label']}: {s['supervisor']['verdict']}" for s in runs.values()
                  if 'supervisor' in s]
        if faulty:
            entry['verdict'] = NOT_APPLICABLE
            entry['prediction_agrees'] = None
            entry['measured']['text'] += ' -- ' + '; '.join(faulty)
        return entry


def _less(without, with_):
    return with_ < without


def _claims():
    step = 'step_disturbance'
    return [
        _Claim('fig4-overshoot', step,
               'the overshoot of the step response is reduced with the DOB',
               'overshoot of the unit step (before 4 s)', 'with DOB < without DOB',
               _less, lambda s: _get(s, 'step', 'overshoot'), '%'),
        _Claim('fig4-rise-time', step,
               'the response time of the step response is reduced with the DOB',
               '10-90 % rise time', 'with DOB < without DOB',
               _less, lambda s: _get(s, 'step', 'rise_time'), 's'),
        _Claim('fig4-settling-time', step,
               'the response time of the step response is reduced with the DOB',
               f'settling time to {100 * BAND:g} % of the step (before 4 s)',
               'with DOB < without DOB',
               _less, lambda s: _get(s, 'step', 'settling_time'), 's'),
        _Claim('fig4-disturbance-change', step,
               'after a 0.5 disturbance at 4 s the response without DOB changes significantly',
               'peak |y - r| after 4 s',
               f'without DOB > {BAND:g} rad (outside the {100 * BAND:g} % band) and '
               '>= 2x with DOB',
               lambda a, b: a > BAND and a >= 2.0 * b,
               lambda s: _get(s, 'disturbance', 'peak_deviation'), 'rad'),
        _Claim('fig4-disturbance-settling', step,
               'after the disturbance the settling time without DOB is longer than with DOB',
               f'time after 4 s until y stays within {100 * BAND:g} % of the set-point',
               'without DOB > with DOB',
               lambda a, b: a > b,
               lambda s: _get(s, 'disturbance', 'settling_time'), 's'),
        _Claim('fig5-6-about-two-orders', 'sine_disturbance',
               'the output amplitude is reduced by 2 orders after introducing the DOB',
               'steady 1 Hz output amplitude (least-squares fit, last 4 s)',
               f'about two orders: ratio >= {ABOUT_TWO_ORDERS:g}x '
               f'({20 * math.log10(ABOUT_TWO_ORDERS):.1f} dB, within a factor 2 of 100x)',
               lambda a, b: b > 0.0 and a / b >= ABOUT_TWO_ORDERS,
               lambda s: _get(s, 'disturbance', 'periodic', 'amplitude'), 'rad'),
        _Claim('fig5-6-two-full-orders', 'sine_disturbance',
               'the output amplitude is reduced by 2 orders after introducing the DOB',
               'steady 1 Hz output amplitude (least-squares fit, last 4 s)',
               f'two full orders: ratio >= {TWO_ORDERS:g}x (40 dB)',
               lambda a, b: b > 0.0 and a / b >= TWO_ORDERS,
               lambda s: _get(s, 'disturbance', 'periodic', 'amplitude'), 'rad'),
        _Claim('fig7-tracking', 'sine_tracking',
               'with the DOB the system tracks the sinusoidal signal better',
               'RMS tracking error r - y (steady, last 4 s)', 'with DOB < without DOB',
               _less, lambda s: _get(s, 'tracking', 'steady_rms_error'), 'rad'),
        _Claim('fig7-tracking-significant', 'sine_tracking',
               'the tracking effect has been significantly improved',
               'RMS tracking error r - y (steady, last 4 s)',
               'without / with DOB >= 2 (error at least halved)',
               lambda a, b: b > 0.0 and a / b >= 2.0,
               lambda s: _get(s, 'tracking', 'steady_rms_error'), 'rad'),
        _Claim('fig7-distortion', 'sine_tracking',
               'the distortion of the output waveform is smaller with the DOB',
               'distortion: RMS of y minus its 1 Hz fundamental / RMS of the fundamental',
               'with DOB < without DOB',
               _less, lambda s: _get(s, 'tracking', 'distortion'), ''),
        _Claim('fig7-disturbance-component', 'sine_tracking',
               'the suppression of the 2 pi Hz disturbance is poor without the DOB',
               'amplitude of the 2 pi Hz component of y (joint least-squares fit)',
               'with DOB < without DOB',
               _less, lambda s: _get(s, 'tracking', 'disturbance_component_amplitude'),
               'rad'),
    ]


def evaluate(report):
    """
    Evaluate the paper's claims on computed report data.

    Parameters
    ----------
    report : dict
        From :func:`dob_servo.report.sections.build` with runs labelled
        ``<experiment>/<variant>``.

    Returns
    -------
    list of dict
        One entry per claim: text, criterion, predicted and measured values
        with pass flags, ``verdict``, plus the robust-stability entries.

    """
    by_label = {s['label']: s for s in report['runs']}
    out = []
    for claim in _claims():
        runs = {v: by_label.get(f'{claim.experiment}/{v}') for v in CONTROLLER_VARIANTS}
        if None in runs.values():
            continue
        out.append(claim.evaluate(runs))
    out.extend(stability_claims(report))
    return out


def stability_claims(report):
    """
    Return the eq. (12) small-gain line and the closed-loop stability line.

    The small-gain test is a property of the models (no measured value); the
    stability line is predicted from the closed-loop poles and checked on the
    recordings (every run bounded, the step runs settled at the end).
    """
    rs = report['robust_stability']
    norm = rs['delta_q_hinf']
    small_gain = {
        'id': 'eq12-small-gain', 'experiment': 'robust stability', 'figure': 'eq. (12)',
        'claim': 'the Q bandwidth is chosen so that the small-gain condition '
                 '||Delta Q||_inf <= 1 of eq. (12) holds',
        'quantity': '||Delta Q||_inf, Delta = P/Pn - 1', 'criterion': '<= 1', 'unit': '',
        'predicted': {'value': norm, 'pass': bool(norm <= 1.0),
                      'text': '{delta_q_hinf:.4g} at {delta_q_peak_rad_s:.3g} rad/s'.format(**rs)},
        'measured': {'pass': bool(norm <= 1.0),
                     'text': 'model property, no measured value (see Robust stability)'},
    }
    designs = report.get('designs') or []
    if len(designs) > 1:
        small_gain['predicted']['text'] += (f" (the first of {len(designs)} designs, "
                                            f"{designs[0]['name']}; Robust stability gives each)")
    small_gain['verdict'] = 'supported' if norm <= 1.0 else 'not supported'
    small_gain['prediction_agrees'] = True
    # A run whose supervisor tripped did not run the loop the poles describe.
    runs = [s for s in report['runs'] if 'supervisor' not in s] or report['runs']
    worst = max(float(abs(s['measured']['errors']['max_abs_error'])) for s in runs)
    settled = [s for s in runs if 'step' in s['measured']]
    end_errors = [abs(s['measured']['step']['steady_state_error']) for s in settled]
    bounded = all(math.isfinite(abs(s['measured']['errors']['max_abs_error'])) for s in runs)
    measured_ok = bounded and all(e < BAND for e in end_errors)
    poles_ok = rs['with_dob']['stable'] and rs['without_dob']['stable']
    measured_text = (f'max |r - y| over all runs {worst:.4g} rad; step steady-state errors ' +
                     ', '.join(f'{e:.2g}' for e in end_errors) + ' rad')
    left_out = [s['label'] for s in report['runs'] if 'supervisor' in s]
    if left_out and len(left_out) < len(report['runs']):
        measured_text += ' (left out, their supervisor tripped: ' + ', '.join(left_out) + ')'
    stable = {
        'id': 'closed-loop-stable', 'experiment': 'robust stability', 'figure': 'eq. (1)',
        'claim': ('the PID + DOB loop is stable, as eq. (12) guarantees' if norm <= 1.0 else
                  'the PID + DOB loop is stable although eq. (12) fails (the test is only '
                  'sufficient)'),
        'quantity': 'closed-loop poles; recorded runs bounded and settled',
        'criterion': 'all poles Re < 0; every run bounded, step runs within '
                     f'{100 * BAND:g} % before the disturbance',
        'unit': '',
        'predicted': {'pass': bool(poles_ok),
                      'text': 'slowest pole Re = {with_dob[slowest_real_part]:.4g} rad/s with '
                              'DOB, {without_dob[slowest_real_part]:.4g} rad/s '
                              'without'.format(**rs)},
        'measured': {'pass': bool(measured_ok), 'text': measured_text},
    }
    stable['verdict'] = 'supported' if measured_ok else 'not supported'
    stable['prediction_agrees'] = poles_ok == measured_ok
    return [small_gain, stable]
