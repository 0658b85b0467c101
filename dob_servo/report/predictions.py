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
Predictions of a run's output, from its recorded parameters (or the configured models).

A lockstep run is predicted by the continuous loop (with the DOB iff the run
had it enabled), driven by its reference and disturbance
(:func:`predict_output`). A realtime run's plant applies commands late, so it is
predicted by the sampled loop, the offline simulator of the same settings, at a
constant command delay of the run's median measured command age
(:func:`predict_sampled`, the model of :mod:`dob_servo.core.delay`). Times s,
position rad, voltage V.
"""

from dob_servo.core.errors import DobServoError
from dob_servo.core.settings import ExperimentConfig
from dob_servo.core.simulate import simulate
import numpy as np
from scipy import linalg, signal

from .recorded_signals import spec_of

__all__ = ['command_age', 'foh_response', 'predict_output', 'predict_sampled']


def _inputs(run):
    """Return r and d on the run's grid: the recorded profiles where known, else the samples."""
    out = []
    for name, samples in (('reference', run.r), ('disturbance', run.d)):
        spec = run.signals.profiles.get(name) if run.signals is not None else None
        out.append(samples if spec is None else run.signals.sampled[name])
    return out


def predict_output(run, models):
    """
    Continuous-time prediction of y on the run's time grid.

    The loop (with the DOB iff the run had it enabled) is
    :func:`loops.closed_loop` of the configured models, driven by r and d (the
    recorded profiles sampled on the grid, or the recorded samples in a bag
    without parameters) interpolated linearly between samples, as
    :func:`dob_servo.core.timeresp.simulate_closed_loop` (scipy ``lsim``) does;
    :func:`foh_response` gives the same samples (to round-off) several times
    faster. A grid with gaps is simulated on the uniform grid of ``dt`` and read
    back at the recorded times.
    """
    loop = models.loop(run.dob)
    r, d = _inputs(run)
    steps = np.diff(run.t)
    if np.allclose(steps, run.dt, rtol=1e-6, atol=0.0):
        return _uniform_response(loop, run.dt, r, d)
    # A grid with gaps (a realtime controller skips samples it could not answer in time):
    # the same straight lines between the recorded samples, on the uniform grid of dt,
    # read back at the recorded times.
    n = int(round((run.t[-1] - run.t[0]) / run.dt)) + 1
    grid = run.t[0] + run.dt * np.arange(n)
    y = _uniform_response(loop, run.dt, np.interp(grid, run.t, r), np.interp(grid, run.t, d))
    return np.interp(run.t, grid, y)


def command_age(run):
    """
    Return the run's median command age (periods) and where it was measured.

    Returns
    -------
    age : float or None
        The realtime plant's recorded ``command_age_p50_periods``, else the median
        over the plant states (k minus the step of ``command_t``); None if neither.
    source : str

    """
    stats = (run.plant_stats or {}).get('run') or {}
    if stats.get('command_age_p50_periods') is not None:
        return float(stats['command_age_p50_periods']), "the plant's statistics (p50)"
    ages = run.command_age[np.isfinite(run.command_age)] if run.command_age is not None \
        else np.zeros(0)
    if ages.size:
        return float(np.median(ages)), 'the plant states (median of k - command_t / dt)'
    return None, 'not recorded'


def predict_sampled(run, models, delay_steps):
    """
    Prediction of y by the sampled loop at a constant command delay.

    The offline simulator (:func:`dob_servo.core.simulate.simulate`) runs the
    run's plant and controller settings (the DOB iff the run had it enabled),
    its recorded reference and disturbance profiles, and every command
    `delay_steps` steps late, from t = 0 to the run's last step; y is read at
    the run's steps.

    Parameters
    ----------
    run : Run
        The run: its steps, its signals and whether it had the DOB.
    models : Models
        Their ``config`` and ``plant_config`` are simulated.
    delay_steps : int
        Constant command delay (steps), the run's median command age.

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    DobServoError
        A signal is neither recorded nor recognised as none, step or sine, the
        settings are not valid for the simulator, or the simulated loop diverged.

    """
    specs = [run.signals.profiles.get(name) or spec_of(info)
             for name, info in (('reference', run.reference), ('disturbance', run.disturbance))]
    if None in specs:
        raise DobServoError('a signal is neither recorded nor a step or a sine')
    config = models.config
    if config.dob_enabled != run.dob:
        config = config.with_changes(dob_enabled=run.dob)
    experiment = ExperimentConfig(name=run.label, plant=models.plant_config, controller=config,
                                  reference=specs[0], disturbance=specs[1],
                                  delay_steps=int(delay_steps))
    k = np.rint(run.t / run.dt).astype(np.int64)
    result = simulate(experiment, steps=int(k[-1]) + 1)
    return result.y[np.clip(k, 0, result.y.size - 1)]


def _uniform_response(loop, dt, r, d):
    """Return y of `loop` driven by r and d sampled every `dt` (s) and joined by lines."""
    y = np.zeros_like(r)
    for model, u in ((loop.t_ry, r), (loop.t_yd, d)):
        if np.any(u):
            y += foh_response(model, dt, u)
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
