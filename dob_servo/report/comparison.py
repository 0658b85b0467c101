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
Comparisons of the report: runs with the DOB against runs without, per experiment.

Attenuation ratios (without / with DOB) of the measured and predicted metrics,
and for a sine disturbance the exact frequency-domain ratio of |T_yd|.
"""

import math

from dob_servo.core import metrics, timeresp

__all__ = ['attenuation_entries', 'compare', 'frequency_domain_attenuation', 'group_key']


def group_key(run):
    """Return the key that groups runs of the same experiment (name, else signals)."""
    if run.experiment:
        return run.experiment

    def part(info):
        if info.kind == 'sine':
            return f'sine{info.amplitude:.3g}@{info.frequency_hz:.4g}Hz'
        if info.kind == 'step':
            return f'step{info.amplitude:.3g}@{info.start_time:.3g}s'
        return info.kind
    return f'r-{part(run.reference)}_d-{part(run.disturbance)}'


def _ratio(name, without, with_, unit, note=''):
    entry = {'quantity': name, 'unit': unit, 'without_dob': without, 'with_dob': with_,
             'ratio': math.nan, 'ratio_db': math.nan}
    if note:
        entry['note'] = note
    if without > 0.0 and with_ > 0.0 and math.isfinite(without) and math.isfinite(with_):
        entry['ratio'], entry['ratio_db'] = metrics.attenuation(without, with_)
    return entry


def _get(section, *keys):
    for key in keys:
        if not isinstance(section, dict) or key not in section:
            return None
        section = section[key]
    return section


def attenuation_entries(base, other, where='measured'):
    """
    Attenuation ratios (without / with DOB) between two run sections.

    Parameters
    ----------
    base, other : dict
        :func:`run_section` results, without and with the DOB.
    where : {'measured', 'predicted'}
        Which metrics to compare.

    Returns
    -------
    list of dict
        ``quantity``, ``without_dob``, ``with_dob``, ``ratio``, ``ratio_db``.

    """
    a, b = base[where], other[where]
    entries = []
    for keys, name, unit in (
            (('disturbance', 'periodic', 'amplitude'), 'periodic output amplitude', 'rad'),
            (('disturbance', 'peak_deviation'), 'peak deviation after the disturbance', 'rad'),
            (('disturbance', 'rms_deviation'), 'RMS deviation after the disturbance', 'rad'),
            (('tracking', 'disturbance_component_amplitude'),
             'disturbance component of y', 'rad'),
            (('tracking', 'steady_rms_error'), 'steady tracking error RMS', 'rad'),
            (('errors', 'iae'), 'IAE of r - y', 'rad s')):
        va, vb = _get(a, *keys), _get(b, *keys)
        if va is not None and vb is not None:
            entries.append(_ratio(name, float(va), float(vb), unit))
    return entries


def frequency_domain_attenuation(models, frequency_hz):
    """
    Exact continuous |T_yd| without / with the DOB at one frequency.

    Returns
    -------
    dict
        ``frequency_hz``, ``gain_without``, ``gain_with`` (rad/V), ``ratio``, ``ratio_db``.

    """
    without, with_ = models.loop(False).t_yd, models.loop(True).t_yd
    ratio, ratio_db = timeresp.attenuation_ratio(without, with_, frequency_hz)
    return {'frequency_hz': float(frequency_hz),
            'gain_without': timeresp.sine_amplitude(without, 1.0, frequency_hz),
            'gain_with': timeresp.sine_amplitude(with_, 1.0, frequency_hz),
            'ratio': ratio, 'ratio_db': ratio_db}


def compare(sections, models):
    """
    Pair runs of the same experiment: every run with the DOB against one without.

    Parameters
    ----------
    sections : list of dict
        :func:`run_section` results, each with a ``group`` key.
    models : list of Models
        The models of each section (exact frequency-domain ratios: those of
        the run with the DOB).

    Returns
    -------
    list of dict
        One entry per pair with measured and predicted attenuation entries,
        ``untrustworthy`` (``{run: reasons}`` of a run of the pair whose timing
        makes its numbers untrustworthy), ``mismatch`` (``{run: flags}`` of a run
        whose samples differ from its recorded parameters), ``prediction``
        (``{run: text}`` when a run of the pair is predicted by the sampled loop)
        and, for a sine disturbance, the exact frequency-domain ratio.

    """
    groups = {}
    models_of = {}
    for section, section_models in zip(sections, models):
        groups.setdefault(section['group'], []).append(section)
        models_of[id(section)] = section_models
    out = []
    for key, members in groups.items():
        bases = [s for s in members if not s['dob_enabled']]
        others = [s for s in members if s['dob_enabled']]
        if not bases or not others:
            out.append({'group': key, 'runs': [s['label'] for s in members],
                        'note': 'no pair with and without the DOB in this group'})
            continue
        base = bases[0]
        for other in others:
            entry = {'group': key, 'without': base['label'], 'with': other['label'],
                     'measured': attenuation_entries(base, other, 'measured'),
                     'predicted': attenuation_entries(base, other, 'predicted'),
                     'untrustworthy': {s['label']: s['timing']['untrustworthy']
                                       for s in (base, other)
                                       if s.get('timing', {}).get('untrustworthy')},
                     'mismatch': {s['label']: s['signals']['flags'] for s in (base, other)
                                  if s.get('signals', {}).get('flags')}}
            sampled = [s for s in (base, other)
                       if s.get('prediction', {}).get('method') == 'sampled']
            if sampled:
                entry['prediction'] = {s['label']: s['prediction']['text'] for s in (base, other)
                                       if 'prediction' in s}
            dist = other['disturbance']
            if dist['kind'] == 'sine':
                entry['frequency_domain'] = frequency_domain_attenuation(
                    models_of[id(other)], dist['frequency_hz'])
                if sampled:
                    entry['frequency_domain']['note'] = (
                        'the continuous design at zero command age, not the sampled loop the '
                        'predicted ratio above is of')
            out.append(entry)
    return out
