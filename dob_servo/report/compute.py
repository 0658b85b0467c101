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
Numbers of the report: runs from bags, metrics, predictions, comparisons.

A run is the controller state (``/servo/controller_state``) and the plant
state (``/servo/plant_state``) of a bag, joined on the step index
``k = round(t / dt)``, so ``delta`` (controller) and ``d`` (plant) belong to
the same step. :func:`read_states` reads only those two topics, with the
checks of :mod:`dob_servo.bag.series` (``load_run`` decodes every servo topic,
about three times slower on a recorded run).

The reference and the disturbance are recognised from the recorded samples
(none, step or sine, with amplitude, onset and frequency), because the bag
metadata carries no parameters. The models used for the predictions and the
robust-stability check come from params files (``config/paper.yaml`` by
default), see :class:`Models`.

Every value is in SI units: time s, position rad, voltage V, frequency Hz.
"""

from dataclasses import asdict, dataclass, field
import math
from pathlib import Path

from dob_servo.bag import series
from dob_servo.bag.errors import BagError
from dob_servo.core import analysis, metrics
from dob_servo.core.config import (config_dir, controller_config_from_params,
                                   merge_params_files, PlantConfig)
from dob_servo.core.errors import ConfigError
from dob_servo.wire import topics as interface
import numpy as np
from scipy import linalg, optimize, signal

#: Settling band (fraction of the step) used throughout the report.
BAND = 0.02


# -- signals ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SignalInfo:
    """
    A reference or disturbance signal recognised from its samples.

    Attributes
    ----------
    kind : {'none', 'step', 'sine', 'other'}
        Shape; ``step`` also covers a constant nonzero signal (a step at t[0]).
    amplitude : float
        Step size or sine amplitude (signal units).
    offset : float
        Level before the step, or the mean of the sine.
    start_time : float
        Step instant or sine onset (s).
    frequency_hz : float
        Sine frequency (Hz), NaN otherwise.

    """

    kind: str
    amplitude: float = 0.0
    offset: float = 0.0
    start_time: float = 0.0
    frequency_hz: float = math.nan

    def describe(self, unit=''):
        """Return a short text such as ``sine 3 V at 1 Hz``."""
        unit = f' {unit}' if unit else ''
        if self.kind == 'none':
            return 'none'
        if self.kind == 'step':
            return f'step of {self.amplitude:.4g}{unit} at {self.start_time:.4g} s'
        if self.kind == 'sine':
            return (f'sine of amplitude {self.amplitude:.4g}{unit} at '
                    f'{self.frequency_hz:.6g} Hz from {self.start_time:.4g} s')
        return 'other (neither step nor sine)'

    def as_dict(self):
        """Return the fields as a dict."""
        return asdict(self)


def _sine_basis(t, frequencies):
    columns = [np.ones_like(t)]
    for f in frequencies:
        arg = 2.0 * np.pi * f * t
        columns += [np.sin(arg), np.cos(arg)]
    return np.column_stack(columns)


def fit_sines(t, y, frequencies):
    """
    Least-squares fit ``y ~ c + sum_i A_i sin(2 pi f_i t + phi_i)`` for known frequencies.

    Parameters
    ----------
    t, y : ndarray, shape (n,)
        Times (s) and samples.
    frequencies : sequence of float
        Frequencies (Hz); they need not be commensurate.

    Returns
    -------
    offset : float
        The constant c.
    amplitudes : ndarray, shape (m,)
        A_i (units of y).
    components : ndarray, shape (m, n)
        Each fitted sinusoid sampled on `t`.
    residual : ndarray, shape (n,)
        y minus the whole fit.

    """
    basis = _sine_basis(t, frequencies)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    components = np.array([basis[:, 1 + 2 * i:3 + 2 * i] @ coef[1 + 2 * i:3 + 2 * i]
                           for i in range(len(frequencies))])
    amplitudes = np.hypot(coef[1::2], coef[2::2])
    return float(coef[0]), amplitudes, components.reshape(len(frequencies), t.size), \
        y - basis @ coef


def _fit_residual(t, x, f):
    return float(np.sum(fit_sines(t, x, [f])[3] ** 2))


def estimate_frequency(t, x):
    """
    Estimate the frequency (Hz) of a sampled sinusoid: FFT peak, refined by least squares.

    Parameters
    ----------
    t, x : ndarray, shape (n,)
        Uniformly sampled times (s) and signal.

    Returns
    -------
    float

    """
    n = x.size
    dt = (t[-1] - t[0]) / (n - 1)
    pad = 1 << int(math.ceil(math.log2(8 * n)))
    spectrum = np.abs(np.fft.rfft((x - np.mean(x)) * np.hanning(n), pad))
    spectrum[0] = 0.0
    k = int(np.argmax(spectrum))
    df = 1.0 / (pad * dt)
    lo, hi = max((k - 2) * df, 0.25 * df), (k + 2) * df
    res = optimize.minimize_scalar(lambda f: _fit_residual(t, x, f), bounds=(lo, hi),
                                   method='bounded', options={'xatol': 1e-9})
    return float(res.x)


def recognise(t, x):
    """
    Recognise a reference or disturbance signal from its samples.

    Parameters
    ----------
    t, x : ndarray, shape (n,)
        Times (s) and samples.

    Returns
    -------
    SignalInfo

    """
    scale = float(np.max(np.abs(x)))
    if scale == 0.0:
        return SignalInfo('none')
    jumps = np.flatnonzero(np.abs(np.diff(x)) > 1e-9 * scale)
    if jumps.size == 0:
        # constant nonzero: a step applied at the first sample (the loop starts at rest)
        return SignalInfo('step', amplitude=float(x[0]), offset=0.0, start_time=float(t[0]))
    if jumps.size == 1:
        k = int(jumps[0]) + 1
        return SignalInfo('step', amplitude=float(x[k] - x[0]), offset=float(x[0]),
                          start_time=float(t[k]))
    lead = int(jumps[0])   # samples [0, lead] are equal: the sine starts at t[lead]
    tw, xw = t[lead:], x[lead:]
    if tw.size >= 16:
        f = estimate_frequency(tw, xw)
        offset, amplitudes, _, residual = fit_sines(tw, xw, [f])
        if math.sqrt(np.mean(residual ** 2)) <= 1e-3 * amplitudes[0]:
            return SignalInfo('sine', amplitude=float(amplitudes[0]), offset=offset,
                              start_time=float(t[lead]), frequency_hz=f)
    return SignalInfo('other', amplitude=scale)


# -- runs -------------------------------------------------------------------------------------

@dataclass
class Run:
    """
    One recorded run, controller and plant state joined on the step index.

    Attributes
    ----------
    label : str
        Name in the report (``experiment/variant`` or the bag directory name).
    bag_dir : str
        Where it was read.
    experiment : str or None
        Paper experiment name when known (``--paper``), else None.
    dt : float
        Step (s), median spacing of the controller states.
    t, r, y, u, u_r, delta, d, saturated : ndarray, shape (n,)
        Step time (s), reference (rad), measured output (rad), command (V),
        PID output (V), DOB estimate (V, controller), disturbance (V, plant,
        same step), saturation flag.
    d_previous : ndarray, shape (n,)
        d of step k - 1 (NaN where that step is missing).
    dob : bool
        Whether the DOB compensated (dob_enabled on more than half the steps).
    dob_mixed : bool
        dob_enabled changed during the run.
    missing_steps : int
        Steps absent from one of the two state topics within the run.
    topics : dict
        Message count per topic.
    reference, disturbance : SignalInfo

    """

    label: str
    bag_dir: str
    experiment: object
    dt: float
    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_r: np.ndarray
    delta: np.ndarray
    d: np.ndarray
    d_previous: np.ndarray
    saturated: np.ndarray
    dob: bool
    dob_mixed: bool
    missing_steps: int
    topics: dict = field(default_factory=dict)
    reference: SignalInfo = None
    disturbance: SignalInfo = None

    @property
    def variant(self):
        """Return ``pid_dob`` or ``pid``."""
        return 'pid_dob' if self.dob else 'pid'


def _state_steps(bag_dir, topic, states, dt=None):
    n = states['t'].size
    if n < 2:
        raise BagError(f'{bag_dir}: {topic} has {n} message(s); a run needs at least 2')
    if dt is None:
        steps = np.diff(states['t'])
        dt = round(float(np.median(steps)) * 1e9) / 1e9
        if not (dt > 0.0 and math.isfinite(dt)):
            raise BagError(f'{bag_dir}: {topic} times do not increase (median step {dt!r} s)')
    return np.rint(states['t'] / dt).astype(np.int64), dt


def read_states(bag_dir, require=()):
    """
    Read the controller and plant states of a bag, as :func:`series.load_run` does.

    Parameters
    ----------
    bag_dir : str
        Bag directory (or its ``.mcap`` file).
    require : iterable of str
        Topics that must be in the bag besides the two states.

    Returns
    -------
    series.RunData
        ``controller``, ``plant``, ``metadata``, ``topics`` and ``bag_dir`` filled.

    Raises
    ------
    BagError
        Unreadable bag, missing topic, undecodable message or wrong labels.

    """
    return series.load_states(bag_dir, require)


def load(bag_dir, label=None, experiment=None, require=()):
    """
    Read a bag into a :class:`Run`.

    Parameters
    ----------
    bag_dir : str
        Bag directory (or its ``.mcap`` file).
    label : str, optional
        Name in the report; the directory name by default.
    experiment : str, optional
        Paper experiment name.
    require : iterable of str
        Topics required in addition to the controller and plant states.

    Raises
    ------
    BagError
        Missing, truncated or foreign file, missing topic, or no usable steps.

    """
    data = read_states(bag_dir, require)
    c, p = data.controller, data.plant
    kc, dt = _state_steps(bag_dir, interface.CONTROLLER_STATE, c)
    kp, _ = _state_steps(bag_dir, interface.PLANT_STATE, p, dt)
    common, ic, ip = np.intersect1d(kc, kp, return_indices=True)
    if common.size < 2:
        raise BagError(f'{bag_dir}: {interface.CONTROLLER_STATE} and {interface.PLANT_STATE} '
                       'share fewer than 2 steps')
    missing = int(common[-1] - common[0] + 1 - common.size)
    d = p['d'][ip]
    d_previous = np.full(common.size, np.nan)
    consecutive = np.flatnonzero(np.diff(common) == 1) + 1
    d_previous[consecutive] = d[consecutive - 1]
    enabled = c['dob_enabled'][ic] > 0.5
    values = {name: c[name][ic] for name in ('t', 'r', 'y', 'u', 'u_r', 'delta')}
    for name, array in values.items():
        if not np.all(np.isfinite(array)):
            raise BagError(f'{bag_dir}: {interface.CONTROLLER_STATE} field {name!r} has '
                           'non-finite values')
    if not np.all(np.isfinite(d)):
        raise BagError(f'{bag_dir}: {interface.PLANT_STATE} field \'d\' has non-finite values')
    run = Run(label=label or Path(data.bag_dir).name, bag_dir=str(data.bag_dir),
              experiment=experiment, dt=dt, d=d, d_previous=d_previous,
              saturated=c['saturated'][ic] > 0.5, dob=bool(np.mean(enabled) > 0.5),
              dob_mixed=bool(enabled.any() and not enabled.all()), missing_steps=missing,
              topics=dict(data.topics), **values)
    run.reference = recognise(run.t, run.r)
    run.disturbance = recognise(run.t, run.d)
    return run


# -- models -----------------------------------------------------------------------------------

@dataclass
class Models:
    """
    The configured models: P, C (PID with its derivative filter), Pn and Q.

    Attributes
    ----------
    source : list of str
        The params files read.
    default : bool
        True when they are the package default (config/paper.yaml).
    plant, nominal, q : TransferFunction
        P(s), Pn(s), Q(s).
    controller : analysis.Rational
        C(s).
    config : ControllerConfig
        The controller settings.

    """

    source: list
    default: bool
    plant: object
    nominal: object
    q: object
    controller: object
    config: object

    @classmethod
    def from_files(cls, params_files=None):
        """
        Build from params files (config/paper.yaml when none is given).

        Raises
        ------
        ConfigError
            Missing or malformed file, invalid model.

        """
        default = not params_files
        files = [config_dir() / 'paper.yaml'] if default else [Path(f) for f in params_files]
        params = merge_params_files(files)
        plant = PlantConfig.from_params(params['plant'])
        config = controller_config_from_params(params['controller'])
        controller = analysis.pid_controller(config.kp, config.ki, config.kd,
                                             config.derivative_filter_time)
        return cls(source=[str(f) for f in files], default=default, plant=plant.model(),
                   nominal=config.nominal(), q=config.q_filter(), controller=controller,
                   config=config)

    def loop(self, dob):
        """Return the continuous :class:`analysis.ClosedLoop` with or without the DOB."""
        if dob:
            return analysis.closed_loop(self.plant, self.controller, self.nominal, self.q)
        return analysis.closed_loop(self.plant, self.controller)

    def describe(self):
        """Return the models as a dict of coefficient lists and settings."""
        c = self.config
        return {
            'source': self.source, 'default': self.default,
            'plant': {'num': list(self.plant.num), 'den': list(self.plant.den)},
            'nominal': {'num': list(c.nominal_num), 'den': list(c.nominal_den)},
            'q': {'num': self.q.num.tolist(), 'den': self.q.den.tolist(), 'tau': c.dob_tau,
                  'order': c.dob_order, 'relative_degree': c.dob_relative_degree},
            'pid': {'kp': c.kp, 'ki': c.ki, 'kd': c.kd,
                    'derivative_filter_time': c.derivative_filter_time},
            'sample_time': c.sample_time,
        }


# -- metrics ----------------------------------------------------------------------------------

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
        if freq is not None:
            fit = metrics.fit_sine(t, y - r, freq, t_min=dist.start_time + 0.5 * window)
            section['periodic'] = fit.as_dict()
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
        Identification, recognised signals, ``measured`` and ``predicted``
        response metrics, effort, saturation and the estimate error.

    """
    peak_u, rms_u = metrics.control_effort(run.t, run.u)
    sat_s, sat_frac = metrics.time_in_saturation(run.t, run.saturated)
    predicted_y = predict_output(run, models)
    return {
        'label': run.label, 'bag': run.bag_dir, 'experiment': run.experiment,
        'variant': run.variant, 'dob_enabled': run.dob, 'dob_changed_during_run': run.dob_mixed,
        'dt': run.dt, 'steps': int(run.t.size), 'missing_steps': run.missing_steps,
        'duration': float(run.t[-1] - run.t[0]), 'topics': run.topics,
        'reference': run.reference.as_dict(), 'disturbance': run.disturbance.as_dict(),
        'measured': response_metrics(run, run.y),
        'predicted': response_metrics(run, predicted_y),
        'effort': {'peak': peak_u, 'rms': rms_u},
        'saturation': {'seconds': sat_s, 'fraction': sat_frac},
        'estimate_error': estimate_error(run),
    }


def predict_output(run, models):
    """
    Continuous-time prediction of y on the run's time grid (recorded r and d as inputs).

    The loop (with the DOB iff the run had it enabled) is
    :func:`analysis.closed_loop` of the configured models, driven by r and d
    interpolated linearly between samples, as :func:`analysis.simulate_closed_loop`
    (scipy ``lsim``) does; on a uniform grid :func:`foh_response` gives the
    same samples (to round-off) several times faster.
    """
    loop = models.loop(run.dob)
    steps = np.diff(run.t)
    if not np.allclose(steps, run.dt, rtol=1e-6, atol=0.0):
        return analysis.simulate_closed_loop(loop, run.t, r=run.r, d=run.d)
    y = np.zeros_like(run.t)
    for model, u in ((loop.t_ry, run.r), (loop.t_yd, run.d)):
        if np.any(u):
            y += foh_response(model, run.dt, u)
    return y


def foh_response(model, dt, u):
    """
    Response of a proper continuous model to samples joined by straight lines, from rest.

    This is what ``scipy.signal.lsim`` computes (triangle hold), written as the
    exact first-order-hold discretisation in modal form: each eigenvalue of
    the discrete state matrix becomes a first-order recursion run by
    ``scipy.signal.lfilter``.

    Parameters
    ----------
    model : TransferFunction
        Proper SISO model with distinct poles.
    dt : float
        Sample spacing (s).
    u : ndarray, shape (n,)
        Input samples.

    Returns
    -------
    ndarray, shape (n,)
        Output samples.

    """
    a, b, c, d = signal.tf2ss(model.num, model.den)
    n = a.shape[0]
    if n == 0:
        return d[0, 0] * u
    _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
    a = (a / scale[:, None]) * scale[None, :]
    b = b[:, 0] / scale
    c = c[0] * scale
    block = np.zeros((n + 2, n + 2))
    block[:n, :n] = a * dt
    block[:n, n] = b * dt
    block[n, n + 1] = 1.0
    e = linalg.expm(block)
    phi, gamma1, gamma2 = e[:n, :n], e[:n, n], e[:n, n + 1]
    # state xi_k = x_k - gamma2 u_k: xi_{k+1} = phi xi_k + bd u_k, y_k = c xi_k + dd u_k
    bd = gamma1 - gamma2 + phi @ gamma2
    dd = d[0, 0] + c @ gamma2
    lam, vectors = linalg.eig(phi)
    inverse = linalg.inv(vectors)
    g = inverse @ bd
    q0 = inverse @ (-gamma2 * u[0])   # x_0 = 0
    cv = c @ vectors
    k = np.arange(u.size)
    y = dd * u
    for i in range(n):
        q = signal.lfilter([0.0, 1.0], [1.0, -lam[i]], g[i] * u) + q0[i] * lam[i] ** k
        y = y + np.real(cv[i] * q)
    return y


# -- comparisons ------------------------------------------------------------------------------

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
    ratio, ratio_db = analysis.attenuation_ratio(without, with_, frequency_hz)
    return {'frequency_hz': float(frequency_hz),
            'gain_without': analysis.sine_amplitude(without, 1.0, frequency_hz),
            'gain_with': analysis.sine_amplitude(with_, 1.0, frequency_hz),
            'ratio': ratio, 'ratio_db': ratio_db}


def compare(sections, models):
    """
    Pair runs of the same experiment: every run with the DOB against one without.

    Parameters
    ----------
    sections : list of dict
        :func:`run_section` results, each with a ``group`` key.
    models : Models
        The configured models (exact frequency-domain ratios).

    Returns
    -------
    list of dict
        One entry per pair with measured and predicted attenuation entries and,
        for a sine disturbance, the exact frequency-domain ratio.

    """
    groups = {}
    for section in sections:
        groups.setdefault(section['group'], []).append(section)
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
                     'predicted': attenuation_entries(base, other, 'predicted')}
            dist = other['disturbance']
            if dist['kind'] == 'sine':
                entry['frequency_domain'] = frequency_domain_attenuation(
                    models, dist['frequency_hz'])
            out.append(entry)
    return out


# -- robust stability -------------------------------------------------------------------------

def bode_grid(f_min_hz=1e-4, f_max_hz=1e4, points_per_decade=60):
    """Return the angular frequency grid (rad/s) of the Bode figure."""
    return analysis.log_frequency_grid(f_min_hz, f_max_hz, points_per_decade)


def robust_stability(models):
    """
    Eq. (12) small-gain test and the closed-loop poles of the configured models.

    Returns
    -------
    dict
        ``delta_q_hinf`` (||Delta Q||_inf, its frequency in rad/s and Hz),
        ``delta_dc``, ``delta_peak``, ``small_gain_satisfied``, the smallest-tau
        search (``smallest_tau``), the poles with and without the DOB and of the
        inner DOB loop, and whether each loop is stable.

    """
    delta = analysis.multiplicative_uncertainty(models.plant, models.nominal)
    dq = analysis.hinf_norm_delta_q(models.plant, models.nominal, models.q)
    peak = analysis.hinf_norm(delta)
    c = models.config
    search = analysis.smallest_tau(models.plant, models.nominal, c.dob_order,
                                   c.dob_relative_degree)
    inner = analysis.dob_loop(models.plant, models.nominal, models.q)
    out = {
        'delta_q_hinf': dq.norm, 'delta_q_peak_rad_s': dq.omega,
        'delta_q_peak_hz': dq.omega / (2.0 * math.pi),
        'delta_dc': float(abs(delta.evaluate(0.0))) if delta.den[-1] else math.inf,
        'delta_peak': peak.norm, 'delta_peak_rad_s': peak.omega,
        'small_gain_satisfied': bool(dq.norm <= 1.0),
        'smallest_tau': {'tau': search.tau, 'norm': search.norm,
                         'tau_at_norm': search.tau_at_norm, 'reason': search.reason},
        'dob_inner_poles': _poles(inner.poles()),
    }
    for name, dob in (('without_dob', False), ('with_dob', True)):
        loop = models.loop(dob)
        poles = loop.poles()
        out[name] = {'poles': _poles(poles), 'stable': loop.is_stable(),
                     'slowest_real_part': float(np.max(poles.real))}
    return out


def _poles(poles):
    return [[float(p.real), float(p.imag)] for p in np.sort_complex(poles)]


def bode_data(models, omega=None):
    """
    Frequency responses of the Bode figure.

    Returns
    -------
    dict
        ``frequency_hz`` and magnitudes (absolute) of Q, 1 - Q, S_DOB, T_DOB,
        Delta Q and 1/|Delta|, each shape (k,).

    """
    omega = bode_grid() if omega is None else omega
    inner = analysis.dob_loop(models.plant, models.nominal, models.q)
    delta = analysis.multiplicative_uncertainty(models.plant, models.nominal)
    q = analysis.Rational.of(models.q)
    mag = {
        'Q': np.abs(q.frequency_response(omega)),
        '1 - Q': np.abs(1.0 - q.frequency_response(omega)),
        'S_DOB': np.abs(analysis.Rational.of(inner.s_dob).frequency_response(omega)),
        'T_DOB': np.abs(analysis.Rational.of(inner.t_dob).frequency_response(omega)),
        'Delta Q': np.abs((delta * q).frequency_response(omega)),
    }
    mag['1/|Delta|'] = 1.0 / np.abs(delta.frequency_response(omega))
    return {'frequency_hz': analysis.rad_s_to_hz(omega), 'magnitude': mag}


# -- the whole report -------------------------------------------------------------------------

def build(runs, models):
    """
    Compute the report data of several runs.

    Parameters
    ----------
    runs : list of Run
        The loaded runs.
    models : Models
        The configured models.

    Returns
    -------
    dict
        ``models``, ``runs`` (sections), ``comparisons``, ``robust_stability``.

    """
    if not runs:
        raise ConfigError('no runs to report')
    sections = []
    for run in runs:
        section = run_section(run, models)
        section['group'] = group_key(run)
        sections.append(section)
    return {'models': models.describe(), 'runs': sections,
            'comparisons': compare(sections, models),
            'robust_stability': robust_stability(models)}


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
