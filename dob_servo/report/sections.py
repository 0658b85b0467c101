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
Sections of the report: the metrics of each run and the whole report data.

:func:`run_section` computes everything the report says about one run
(measured and predicted response metrics, effort, saturation, the error of
the DOB estimate); :func:`build` adds the comparisons and the robust-stability
check; :func:`json_safe` makes the result JSON-compatible.

Every value is in SI units: time s, position rad, voltage V, frequency Hz.
"""

import math

from dob_servo.core import metrics
from dob_servo.core.errors import ConfigError, DobServoError
import numpy as np

from .comparison import compare, group_key
from .designs import designs, run_styles
from .predictions import command_age, predict_output, predict_sampled
from .recognition import fit_sines
from .robustness import robust_stability
from .timing import timing_section

__all__ = ['BAND', 'build', 'estimate_error', 'json_safe', 'predict', 'response_metrics',
           'run_section', 'signals_section', 'tracking_section']

#: Settling band (fraction of the step) used throughout the report.
BAND = 0.02


def _end_of_step_window(run):
    """Return the last time (s) before a later disturbance, or None for the whole run."""
    dist = run.disturbance
    if dist.kind != 'none' and dist.start_time > run.reference.start_time + run.dt:
        return dist.start_time - 0.5 * run.dt
    return None


def _has_initial_disturbance(run):
    dist = run.disturbance
    return dist.kind != 'none' and dist.start_time <= run.reference.start_time + run.dt


def response_metrics(run, y):
    """
    Compute the output metrics of a run for the output samples `y`.

    The same function serves the measured output and the continuous prediction.

    Parameters
    ----------
    run : Run
        Gives t, r and the recognised signals.
    y : ndarray, shape (n,)
        Output (rad) on ``run.t``.

    Returns
    -------
    dict
        ``errors`` (IAE/ISE/ITAE of r - y over the run), and where they apply
        ``step`` (StepMetrics), ``disturbance`` (deviation of y - r after the
        disturbance onset, recovery, settling, periodic amplitude; not for a
        sine reference, where it is the tracking error) and ``tracking`` (sine
        reference: error, fundamental, distortion, disturbance component).

    """
    t, r = run.t, run.r
    e = r - y
    out = {'errors': {'iae': metrics.iae(t, e), 'ise': metrics.ise(t, e),
                      'itae': metrics.itae(t, e, t0=t[0]),
                      'max_abs_error': float(np.max(np.abs(e)))}}
    ref, dist = run.reference, run.disturbance
    if ref.kind == 'step':
        t_end = _end_of_step_window(run)
        step = metrics.step_metrics(t, y, reference=ref.offset + ref.amplitude,
                                    t_step=ref.start_time, t_end=t_end, initial=ref.offset,
                                    band=BAND)
        out['step'] = dict(step.as_dict(), window_end=t[-1] if t_end is None else t_end,
                           disturbed=_has_initial_disturbance(run))
    if dist.kind in ('step', 'sine') and ref.kind != 'sine' and \
            t[-1] - dist.start_time > 10 * run.dt:
        window = float(t[-1] - dist.start_time)
        freq = dist.frequency_hz if dist.kind == 'sine' else None
        dm = metrics.disturbance_metrics(t, y - r, dist.start_time, window, baseline=0.0,
                                         frequency_hz=None, band=BAND)
        section = dm.as_dict()
        section.pop('sine')
        section['window'] = [float(dist.start_time), float(t[-1])]
        if ref.kind == 'step' and ref.amplitude != 0.0:
            # time after the onset until y stays within BAND of the step around the set-point
            section['settling_time'] = metrics.settling_time(
                t, y, t_step=dist.start_time, initial=ref.offset,
                final=ref.offset + ref.amplitude, band=BAND)
        t_fit = dist.start_time + 0.5 * window
        if freq is not None and (t[-1] - t_fit) * freq >= 1.0:
            fit = metrics.fit_sine(t, y - r, freq, t_min=t_fit)
            section['periodic'] = fit.as_dict()
        elif freq is not None:
            section['periodic'] = None  # less than one whole period in the second half
        out['disturbance'] = section
    if ref.kind == 'sine':
        out['tracking'] = tracking_section(run, y)
    return out


def tracking_section(run, y):
    """
    Sine tracking over the second half of the run (the steady state).

    Returns
    -------
    dict
        Whole-run and steady tracking error (max, RMS); the joint least-squares
        fit of y at the reference frequency (fundamental) and, for a sine
        disturbance, at its frequency; ``distortion`` = RMS of y minus its
        offset and fundamental over the fundamental's RMS (the disturbance
        component, harmonics and transients all count).

    """
    t, r = run.t, run.r
    ref, dist = run.reference, run.disturbance
    t_half = t[0] + 0.5 * (t[-1] - t[0])
    mask = t >= t_half
    tw, yw, rw = t[mask], y[mask], r[mask]
    whole = metrics.tracking_metrics(t, r, y)
    steady = metrics.tracking_metrics(tw, rw, yw)
    freqs = [ref.frequency_hz]
    if dist.kind == 'sine':
        freqs.append(dist.frequency_hz)
    offset, amplitudes, components, _ = fit_sines(tw, yw, freqs)
    fundamental = components[0]
    rest = yw - offset - fundamental
    section = {
        'window': [float(tw[0]), float(tw[-1])],
        'rms_error': whole.rms_error, 'max_error': whole.max_error,
        'steady_rms_error': steady.rms_error, 'steady_max_error': steady.max_error,
        'fundamental_amplitude': float(amplitudes[0]),
        'fundamental_gain': float(amplitudes[0] / ref.amplitude),
        'distortion': float(math.sqrt(np.mean(rest ** 2)) / (amplitudes[0] / math.sqrt(2.0))),
        'distortion_rms': float(math.sqrt(np.mean(rest ** 2))),
    }
    if dist.kind == 'sine':
        section['disturbance_component_amplitude'] = float(amplitudes[1])
        section['disturbance_frequency_hz'] = float(dist.frequency_hz)
    return section


def estimate_error(run):
    """
    Error of the DOB estimate, delta - d, raw and against d of the previous step.

    delta_k comes from the controller at step k, before the plant applies
    u_k + d_k; its discrete filter has only seen the outputs up to y_k, which
    carry the disturbance up to d_{k-1}. So delta_k - d_{k-1} is the error of
    the estimate; delta_k - d_k is also reported.

    Returns
    -------
    dict
        For ``raw`` and ``delayed``: RMS and max |error| over the run and over
        its second half (V), the RMS of d (V); ``used`` names the headline.

    """
    t = run.t
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    out = {'used': 'delayed', 'd_rms': float(math.sqrt(np.mean(run.d ** 2))),
           'note': 'delta_k estimates the disturbance acting up to step k-1; the headline '
                   'error is delta_k - d_{k-1}. delta also contains the model mismatch '
                   '(P != Pn) seen as an equivalent input disturbance.'}
    for name, ref in (('raw', run.d), ('delayed', run.d_previous)):
        err = run.delta - ref
        ok = np.isfinite(err)
        steady = ok & half
        out[name] = {
            'rms': float(math.sqrt(np.mean(err[ok] ** 2))),
            'max_abs': float(np.max(np.abs(err[ok]))),
            'steady_rms': float(math.sqrt(np.mean(err[steady] ** 2))),
            'steady_max_abs': float(np.max(np.abs(err[steady]))),
        }
    return out


def run_section(run, models):
    """
    Compute everything the report says about one run.

    Returns
    -------
    dict
        Identification, the signals (``reference``, ``disturbance``, and
        ``signals``: where they come from, the check of the samples against the
        recorded parameters, its ``flags``), ``measured`` and ``predicted``
        response metrics (``prediction``: how), effort, saturation, the
        estimate error and the timing
        (:func:`dob_servo.report.timing.timing_section`).

    """
    peak_u, rms_u = metrics.control_effort(run.t, run.u)
    sat_s, sat_frac = metrics.time_in_saturation(run.t, run.saturated)
    timing = timing_section(run)
    predicted_y, prediction = predict(run, models, timing['mode'])
    predicted = response_metrics(run, predicted_y)
    if run.supervisor_fault:
        # The prediction assumes the loop the run was configured with, which it left.
        predicted = _not_applicable(predicted)
    section = {
        'label': run.label, 'bag': run.bag_dir, 'experiment': run.experiment,
        'variant': run.variant, 'dob_enabled': run.dob, 'dob_changed_during_run': run.dob_mixed,
        'dt': run.dt, 'steps': int(run.t.size), 'missing_steps': run.missing_steps,
        'duration': float(run.t[-1] - run.t[0]), 'topics': run.topics,
        'reference': run.reference.as_dict(), 'disturbance': run.disturbance.as_dict(),
        'signals': signals_section(run),
        'measured': response_metrics(run, run.y),
        'predicted': predicted, 'prediction': prediction,
        'effort': {'peak': peak_u, 'rms': rms_u},
        'saturation': {'seconds': sat_s, 'fraction': sat_frac},
        'estimate_error': estimate_error(run),
        'timing': timing,
    }
    if run.supervisor_fault:
        section['supervisor'] = {'fault': run.supervisor_fault, 't': run.supervisor_trip_t,
                                 'verdict': run.fault_verdict}
    return section


def signals_section(run):
    """
    Return where a run's reference and disturbance come from, and the check of its samples.

    Returns
    -------
    dict
        ``source`` per signal (``parameters`` or ``samples``), ``checks``
        (:func:`dob_servo.report.recorded_signals.check_samples`), ``flags``
        (the texts of the flagged checks) and ``notes``.

    """
    signals = run.signals
    return {'source': {'reference': run.reference.source,
                       'disturbance': run.disturbance.source},
            'checks': list(signals.checks) if signals else [],
            'flags': signals.flags if signals else [],
            'notes': list(signals.notes) if signals else []}


def predict(run, models, mode):
    """
    Predict a run's output: the continuous loop, or the sampled one at a command delay.

    A realtime run is predicted by the sampled loop at its median measured
    command age, a lockstep run with a recorded ``command_delay`` at that delay,
    any other by the continuous loop.

    Returns
    -------
    y : ndarray, shape (n,)
    prediction : dict
        ``method`` (``continuous`` or ``sampled``), ``text``, and for a sampled
        prediction ``command_age_periods``, ``command_age_source`` and
        ``delay_steps`` (the constant delay simulated).

    """
    continuous = {'method': 'continuous',
                  'text': 'continuous loop of the models, driven by r and d'}
    if mode != 'realtime' and not models.command_delay:
        return predict_output(run, models), continuous
    if mode != 'realtime':
        age, source = float(models.command_delay), "the plant's recorded command_delay"
    else:
        age, source = command_age(run)
    delay = 0 if age is None else int(round(age))
    try:
        y = predict_sampled(run, models, delay)
    except DobServoError as error:
        continuous['text'] += f' (no sampled prediction of this realtime run: {error})'
        return predict_output(run, models), continuous
    return y, {'method': 'sampled', 'command_age_periods': age, 'command_age_source': source,
               'delay_steps': delay,
               'text': f'sampled loop (offline simulator) with every command {delay} step(s) '
                       f'late: {_age_text(age, mode)} periods, from {source}'}


def _age_text(age, mode):
    if mode != 'realtime':
        return f'the command delay {age:g}'
    return 'the median command age ' + ('unknown (0 assumed)' if age is None else f'{age:g}')


def _not_applicable(metrics_):
    """Return `metrics_` (nested dicts of numbers) with every number NaN (n/a)."""
    if isinstance(metrics_, dict):
        return {key: _not_applicable(value) for key, value in metrics_.items()}
    if isinstance(metrics_, (int, float)) and not isinstance(metrics_, bool):
        return math.nan
    return metrics_


def build(runs, models):
    """
    Compute the report data of several runs.

    Parameters
    ----------
    runs : list of Run
        The loaded runs.
    models : Models or list of Models
        The models of every run, or one per run
        (:func:`dob_servo.report.models.models_for_runs`).

    Returns
    -------
    dict
        ``models`` (those of the first run), ``models_differ`` (runs recorded
        with other models), ``runs`` (sections, each with its ``models`` and
        ``style``: label and colour), ``comparisons``, ``designs`` (one per
        distinct design: ``name``, ``runs``, ``models``, ``robust_stability``),
        ``robust_stability`` (the first design's).

    """
    if not runs:
        raise ConfigError('no runs to report')
    per_run = list(models) if isinstance(models, (list, tuple)) else [models] * len(runs)
    if len(per_run) != len(runs):
        raise ConfigError(f'{len(per_run)} models for {len(runs)} runs')
    sections = []
    for run, run_models in zip(runs, per_run):
        section = run_section(run, run_models)
        section['group'] = group_key(run)
        section['models'] = run_models.describe()
        sections.append(section)
    for section, style in zip(sections, run_styles(sections)):
        section['style'] = style
    first = per_run[0]
    analysed = [{'name': name, 'runs': labels, 'models': design_models.describe(),
                 'robust_stability': robust_stability(design_models)}
                for name, design_models, labels in designs(sections, per_run)]
    return {'models': first.describe(),
            'models_differ': [s['label'] for s, m in zip(sections, per_run)
                              if m.key() != first.key()],
            'runs': sections,
            'comparisons': compare(sections, per_run),
            'designs': analysed,
            'robust_stability': analysed[0]['robust_stability']}


def json_safe(value):
    """
    Convert report data to JSON-compatible values.

    Non-finite floats become the strings ``'inf'``, ``'-inf'`` and ``'nan'``
    (``inf``: not reached within the record, e.g. a response that never
    settles); numpy scalars and arrays become Python numbers and lists.
    """
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_safe(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isfinite(value):
            return value
        return 'nan' if math.isnan(value) else ('inf' if value > 0 else '-inf')
    return value
