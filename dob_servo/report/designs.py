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
What tells the runs and the designs of a report apart: labels, colours, designs.

Each run gets a label that names what differs between the runs (``PID + DOB,
τ = 0.5 ms`` when several τ are compared, ``PID, realtime`` against a lockstep
run) and a colour of its own (:func:`run_styles`). A design is one set of
models and settings (:meth:`Models.key`); the analysis (Bode figure, robust
stability, eq. 12) is given once per design, each named by what differs between
the designs (:func:`designs`).
"""

from .models import loop_key

__all__ = ['DOB_COLOURS', 'designs', 'features', 'PID_COLOURS', 'run_styles']

#: Colours of the runs without the DOB, in order (warm).
PID_COLOURS = ('tab:red', 'tab:orange', 'tab:brown', 'tab:pink', 'tab:olive')
#: Colours of the runs with the DOB, in order (cool).
DOB_COLOURS = ('tab:blue', 'tab:green', 'tab:purple', 'tab:cyan', 'tab:gray')
#: More colours when a report has more runs than the lists above.
_MORE_COLOURS = ('#1b9e77', '#d95f02', '#7570b3', '#e7298a', '#66a61e', '#e6ab02', '#a6761d',
                 '#666666', '#386cb0', '#f0027f', '#bf5b17', '#7fc97f')


def _g(value):
    return f'{value:.4g}'


def _poly(coefficients):
    return '[' + ', '.join(_g(c) for c in coefficients) + ']'


def features(models, mode=''):
    """
    Return what describes a run's design, as ``(name, text, DOB only)`` tuples.

    Parameters
    ----------
    models : dict
        :meth:`Models.describe` output.
    mode : str
        ``lockstep``, ``realtime`` or '' (unknown).

    """
    q, pid = models['q'], models['pid']
    out = [('mode', mode, False),
           ('tau', f"τ = {_g(1e3 * q['tau'])} ms", True),
           ('order', f"Q order N = {q['order']}", True),
           ('relative_degree', f"Q relative degree {q['relative_degree']}", True),
           ('dob_input', f"dob.input {models.get('dob_input', 'commanded')}", True),
           ('prediction', f"dob.prediction_steps {_g(models.get('dob_prediction_steps', 0))}",
            True),
           ('method', f"DOB {models['dob_method']}", True),
           ('nominal', 'Pn = ' + _poly(models['nominal']['num']) + '/' +
            _poly(models['nominal']['den']), True),
           ('kp', f"kp = {_g(pid['kp'])}", False), ('ki', f"ki = {_g(pid['ki'])}", False),
           ('kd', f"kd = {_g(pid['kd'])}", False),
           ('filter', f"Tf = {_g(pid['derivative_filter_time'])} s", False),
           ('plant', 'P = ' + _poly(models['plant']['num']) + '/' +
            _poly(models['plant']['den']), False),
           ('sample_time', f"T = {_g(1e3 * models['sample_time'])} ms", False),
           ('command_delay', f"command delay {models.get('command_delay', 0)} steps", False)]
    return [(name, text, dob_only) for name, text, dob_only in out if text]


def _differing(entries):
    """Return the names whose text differs between the `entries` it applies to."""
    values = {}
    for applies, described in entries:
        for name, text, dob_only in described:
            if applies or not dob_only:
                values.setdefault(name, set()).add(text)
    return {name for name, texts in values.items() if len(texts) > 1}


def run_styles(sections):
    """
    Return each run's label and colour.

    Parameters
    ----------
    sections : list of dict
        Run sections with ``label``, ``dob_enabled``, ``models`` and ``timing``.

    Returns
    -------
    list of dict
        ``{'label': text, 'colour': matplotlib colour}`` per section, in order:
        ``PID`` or ``PID + DOB``, then what differs between the runs (the DOB's
        settings only among the runs with the DOB), then the run's own name if
        two labels would still be the same. Every colour differs.

    """
    described = [features(s['models'], s.get('timing', {}).get('mode', '')) for s in sections]
    differ = _differing([(s['dob_enabled'], d) for s, d in zip(sections, described)])
    labels = []
    for section, entries in zip(sections, described):
        parts = [text for name, text, dob_only in entries
                 if name in differ and (section['dob_enabled'] or not dob_only)]
        labels.append(', '.join(['PID + DOB' if section['dob_enabled'] else 'PID'] + parts))
    labels = [f"{label} ({s['label']})" if labels.count(label) > 1 else label
              for label, s in zip(labels, sections)]
    used = {True: iter(DOB_COLOURS), False: iter(PID_COLOURS)}
    spare = iter(_MORE_COLOURS)
    styles = []
    for label, section in zip(labels, sections):
        colour = next(used[bool(section['dob_enabled'])], None) or next(spare)
        styles.append({'label': label, 'colour': colour})
    return styles


def designs(sections, models):
    """
    Group the runs by design and name what differs between the designs.

    Parameters
    ----------
    sections : list of dict
        Run sections (``label``, ``timing``).
    models : list of Models
        The models of each section.

    Returns
    -------
    list of tuple
        ``(name, Models, run labels)`` per distinct :meth:`Models.key`, in the
        order of their first run; ``name`` is what differs between the designs
        (``τ = 0.5 ms``), '' for a single design.

    """
    order, members = [], {}
    for section, run_models in zip(sections, models):
        # the analysis is of the continuous loop: a command delay makes no other design
        key = loop_key(dict(run_models.describe(), command_delay=0))
        if key not in members:
            order.append((key, run_models))
            members[key] = []
        members[key].append(section['label'])
    described = [[f for f in features(m.describe()) if f[0] != 'command_delay']
                 for _, m in order]
    differ = _differing([(True, d) for d in described])
    out = []
    for (key, run_models), entries in zip(order, described):
        name = ', '.join(text for n, text, _ in entries if n in differ)
        out.append((name if len(order) > 1 else '', run_models, members[key]))
    if len(out) > 1 and len({name for name, _, _ in out}) < len(out):
        out = [(f'design {i}' + (f': {name}' if name else ''), m, labels)
               for i, (name, m, labels) in enumerate(out, 1)]
    return out
