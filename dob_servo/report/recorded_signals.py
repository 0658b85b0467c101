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
The reference and the disturbance of a run, from the parameters recorded in its bag.

The recorder stores the ``/reference`` and ``/disturbance`` nodes' parameters
(:mod:`dob_servo.bag.recorded_params`); they say what each signal was
(:func:`signal_from_spec`). The recorded samples (r of the controller state, d
the plant applied) only check that the run did what its parameters say
(:func:`check_samples`): a sine's fitted amplitude, a step's size, or the RMS of
any other profile, against the recorded value, and each sample against the
recorded profile (a period late allowed, as a realtime plant applies samples);
a difference above :data:`MISMATCH_LIMIT` of the signal's size flags the run,
naming both numbers. A bag without the record, or without one of the two nodes
in it, has that signal recognised from its samples
(:func:`dob_servo.report.recognition.recognise`), and says so.

Times s, frequencies Hz; r in rad, d in V.
"""

from dataclasses import dataclass, field
import math

from dob_servo.core.config import profile_spec
from dob_servo.core.errors import DobServoError
from dob_servo.core.signals import make_profile
import numpy as np

from .recognition import fit_sines, recognise, SignalInfo

__all__ = ['check_samples', 'late_deviation', 'MISMATCH_LIMIT', 'NO_RECORD', 'RunSignals',
           'run_signals', 'signal_from_spec', 'spec_of']

#: Relative difference between the samples and the recorded parameters that flags a run.
MISMATCH_LIMIT = 0.05
#: How a signal is described when the bag holds no recorded parameters.
NO_RECORD = 'recognised from the samples: the bag holds no recorded parameters'
#: The signals: (name, recording node, unit, what the samples are).
SIGNALS = (('reference', '/reference', 'rad', 'reference r the controller used'),
           ('disturbance', '/disturbance', 'V', 'disturbance d the plant applied'))
#: Profile fields whose change during a run changes the signal.
_PROFILE_FIELDS = ('profile', 'amplitude', 'frequency_hz', 'start_time', 'offset', 'phase',
                   'end_frequency_hz', 'duration', 'hold_time', 'seed', 'components')


@dataclass
class RunSignals:
    """
    The reference and disturbance of a run and the check of its samples against them.

    Attributes
    ----------
    reference, disturbance : SignalInfo
    profiles : dict
        ``{name: spec}``: the recorded profile settings (``make_profile`` input) of
        each signal read from the parameters.
    sampled : dict
        ``{name: ndarray}``: those profiles sampled at the run's steps.
    checks : list of dict
        One per signal read from the parameters (:func:`check_samples`).
    notes : list of str
        Where each signal comes from when not from the parameters, and changes
        of its parameters during the run.

    """

    reference: SignalInfo
    disturbance: SignalInfo
    profiles: dict = field(default_factory=dict)
    sampled: dict = field(default_factory=dict)
    checks: list = field(default_factory=list)
    notes: list = field(default_factory=list)

    @property
    def flags(self):
        """Return the texts of the flagged checks."""
        return [check['text'] for check in self.checks if check['flagged']]


def signal_from_spec(spec, t0):
    """
    Return the :class:`SignalInfo` that profile settings describe.

    Parameters
    ----------
    spec : dict
        ``profile`` and its settings (:func:`dob_servo.core.signals.make_profile`).
    t0 : float
        First step time of the run (s): a step at or before it is a constant.

    Returns
    -------
    SignalInfo
        ``source='parameters'``; ``kind='other'`` for profiles that are neither
        step nor sine (``profile`` names them).

    """
    kind = spec.get('profile', 'none')
    amplitude = float(spec.get('amplitude', 0.0))
    offset = float(spec.get('offset', 0.0))
    start = float(spec.get('start_time', 0.0))
    if kind == 'constant':
        kind, amplitude, offset, start = 'step', float(spec.get('offset', amplitude)), 0.0, t0
    if kind == 'sine' and (amplitude == 0.0 or float(spec.get('frequency_hz', 1.0)) == 0.0):
        kind, amplitude, start = 'step', offset, t0
        offset = 0.0
    if kind == 'step' and start <= t0:
        amplitude, offset, start = offset + amplitude, 0.0, t0
    if kind == 'step' and amplitude == 0.0 and offset == 0.0 or kind == 'none':
        return SignalInfo('none', source='parameters', profile=spec.get('profile', 'none'))
    if kind == 'step':
        return SignalInfo('step', amplitude=amplitude, offset=offset, start_time=start,
                          source='parameters', profile=spec['profile'])
    if kind == 'sine':
        return SignalInfo('sine', amplitude=abs(amplitude), offset=offset, start_time=start,
                          frequency_hz=float(spec.get('frequency_hz', 1.0)),
                          source='parameters', profile='sine')
    return SignalInfo('other', amplitude=abs(amplitude), offset=offset, start_time=start,
                      source='parameters', profile=kind)


def spec_of(info):
    """
    Return profile settings for a recognised signal, or None for one that is neither.

    Parameters
    ----------
    info : SignalInfo
        From :func:`dob_servo.report.recognition.recognise`.

    Returns
    -------
    dict or None

    """
    if info.kind == 'none':
        return {'profile': 'none'}
    if info.kind == 'step':
        return {'profile': 'step', 'amplitude': info.amplitude, 'offset': info.offset,
                'start_time': info.start_time}
    if info.kind == 'sine':
        return {'profile': 'sine', 'amplitude': info.amplitude, 'offset': info.offset,
                'start_time': info.start_time, 'frequency_hz': info.frequency_hz}
    return None


def _number(value, unit):
    return f'{value:.4g} {unit}'


def _scale(info, ideal):
    """Return the size of a signal the deviations are compared with (its unit)."""
    if info.kind in ('sine', 'step'):
        return abs(info.amplitude)
    return float(np.max(np.abs(ideal))) if ideal.size else 0.0


def late_deviation(ideal, x):
    """
    Return |x - ideal| where a sample one period late would not do better.

    A realtime plant applies the newest sample it holds; one a period late is its
    normal timing, so each sample is compared with the profile at its own step
    and at the step before, and the smaller difference counts.

    Parameters
    ----------
    ideal, x : ndarray, shape (n,)
        The recorded profile and the samples, on the same steps.

    Returns
    -------
    ndarray, shape (n,)

    """
    previous = np.concatenate((ideal[:1], ideal[:-1]))
    return np.minimum(np.abs(x - ideal), np.abs(x - previous))


def check_samples(name, unit, info, ideal, t, x):
    """
    Check recorded samples against the signal their parameters describe.

    Two checks, each flagging the run above :data:`MISMATCH_LIMIT`: the signal's
    size (a sine's fitted amplitude, a step's size, the RMS of another profile)
    against the recorded one, relative to it; and the largest deviation of a
    sample from the recorded profile beyond one period of lag
    (:func:`late_deviation`), relative to the signal's size (a sine's amplitude,
    a step's size, the largest |value| of another profile). Samples held (equal
    to the one before where the profile changed) are counted.

    Parameters
    ----------
    name : str
        What the samples are, for the text (e.g. ``disturbance d the plant applied``).
    unit : str
        Their unit.
    info : SignalInfo
        From the parameters.
    ideal : ndarray, shape (n,)
        The recorded profile sampled at `t`.
    t, x : ndarray, shape (n,)
        Step times (s) and the recorded samples.

    Returns
    -------
    dict
        ``quantity``, ``recorded`` and ``measured`` (the compared sizes),
        ``relative_difference``, ``max_deviation`` (largest |x - ideal|),
        ``late_deviation`` (largest beyond one period of lag) and
        ``relative_deviation`` (it over ``scale``, the signal's size),
        ``held_samples``, ``flagged`` (either check above the limit),
        ``reasons`` (the checks that flagged it) and ``text``.

    """
    if info.kind == 'sine':
        window = t >= info.start_time
        quantity = 'fitted amplitude'
        recorded = info.amplitude
        measured = float(fit_sines(t[window], x[window], [info.frequency_hz])[1][0]) \
            if np.count_nonzero(window) >= 4 else math.nan
    elif info.kind == 'step':
        before, after = t < info.start_time, t >= info.start_time
        quantity = 'step size'
        recorded = info.amplitude
        level = float(np.median(x[before])) if before.any() else 0.0
        measured = float(np.median(x[after]) - level) if after.any() else math.nan
    elif info.kind == 'none':
        quantity, recorded, measured = 'largest |value|', 0.0, float(np.max(np.abs(x)))
    else:
        quantity = 'RMS'
        recorded = float(math.sqrt(np.mean(ideal ** 2)))
        measured = float(math.sqrt(np.mean(x ** 2)))
    if recorded != 0.0:
        relative = (measured - recorded) / abs(recorded)
    else:
        relative = math.inf if measured else 0.0
    deviation = float(np.max(np.abs(x - ideal)))
    late = float(np.max(late_deviation(ideal, x)))
    scale = _scale(info, ideal)
    relative_deviation = late / scale if scale else (math.inf if late else 0.0)
    reasons = []
    if not abs(relative) <= MISMATCH_LIMIT:
        reasons.append(quantity)
    if not relative_deviation <= MISMATCH_LIMIT:
        reasons.append('deviation from the recorded profile')
    held = int(np.count_nonzero((np.diff(x) == 0.0) & (np.diff(ideal) != 0.0)))
    text = (f'{name}: {quantity} {_number(measured, unit)} in the samples, '
            f'{_number(recorded, unit)} in the recorded parameters')
    if math.isfinite(relative) and recorded != 0.0:
        text += f' ({100.0 * relative:+.1f} %)'
    text += f'; at most {_number(deviation, unit)} from the recorded profile'
    if scale:
        text += (f' ({_number(late, unit)} beyond one period of lag, '
                 f'{100.0 * relative_deviation:.1f} % of {_number(scale, unit)})')
    text += f', {held} held sample(s)'
    return {'quantity': quantity, 'unit': unit, 'recorded': recorded, 'measured': measured,
            'relative_difference': relative, 'flagged': bool(reasons), 'reasons': reasons,
            'limit': MISMATCH_LIMIT, 'max_deviation': deviation, 'late_deviation': late,
            'scale': scale, 'relative_deviation': relative_deviation,
            'held_samples': held, 'text': text}


def _changes(events, node):
    """Return a note on the profile changes of `node` during the run, '' if none."""
    count = sum(1 for event in events or () if event.get('node') == node and
                set(event.get('changed', {})) & set(_PROFILE_FIELDS))
    if not count:
        return ''
    return (f'{node} changed its profile {count} time(s) during the run; the check and the '
            'prediction use the parameters it started with')


def run_signals(t, samples, parameters, events=None):
    """
    Return the reference and the disturbance of a run and the check of its samples.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Step times (s).
    samples : dict
        ``{'reference': r, 'disturbance': d}``, each shape (n,).
    parameters : RecordedParameters or None
        The bag's recorded parameters.
    events : list of dict, optional
        The parameter changes recorded during the run.

    Returns
    -------
    RunSignals

    """
    found = {}
    out = RunSignals(reference=None, disturbance=None)
    for name, node, unit, what in SIGNALS:
        x = samples[name]
        params = None if parameters is None else parameters.nodes.get(node)
        info = None
        if params is not None:
            spec = profile_spec(params)
            try:
                ideal = make_profile(spec).sample(t)
                info = signal_from_spec(spec, float(t[0]))
            except DobServoError as error:
                out.notes.append(f'{name} recognised from the samples: the recorded {node} '
                                 f'parameters describe no valid profile ({error})')
        if info is None:
            found[name] = recognise(t, x)
            if parameters is None:
                out.notes.append(f'{name} {NO_RECORD}')
            elif params is None:
                why = parameters.missing.get(node, 'not recorded')
                out.notes.append(f'{name} recognised from the samples: the bag records no '
                                 f'{node} parameters ({why})')
            continue
        found[name] = info
        out.profiles[name] = spec
        out.sampled[name] = ideal
        check = check_samples(what, unit, info, ideal, t, x)
        check['signal'] = name
        out.checks.append(check)
        change = _changes(events, node)
        if change:
            out.notes.append(change)
    out.reference, out.disturbance = found['reference'], found['disturbance']
    return out
