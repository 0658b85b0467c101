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
Continuous-time predictions of a run's output, from the configured models.

The recorded r and d drive the continuous loop (with the DOB iff the run had
it enabled); times s, position rad, voltage V.
"""

import numpy as np
from scipy import linalg, signal

__all__ = ['foh_response', 'predict_output']


def predict_output(run, models):
    """
    Continuous-time prediction of y on the run's time grid (recorded r and d as inputs).

    The loop (with the DOB iff the run had it enabled) is
    :func:`loops.closed_loop` of the configured models, driven by r and d
    interpolated linearly between samples, as :func:`dob_servo.core.timeresp.simulate_closed_loop`
    (scipy ``lsim``) does; :func:`foh_response` gives the same samples (to
    round-off) several times faster. A grid with gaps is simulated on the
    uniform grid of ``dt`` and read back at the recorded times.
    """
    loop = models.loop(run.dob)
    steps = np.diff(run.t)
    if np.allclose(steps, run.dt, rtol=1e-6, atol=0.0):
        return _uniform_response(loop, run.dt, run.r, run.d)
    # A grid with gaps (a realtime controller skips samples it could not answer in time):
    # the same straight lines between the recorded samples, on the uniform grid of dt,
    # read back at the recorded times.
    n = int(round((run.t[-1] - run.t[0]) / run.dt)) + 1
    grid = run.t[0] + run.dt * np.arange(n)
    y = _uniform_response(loop, run.dt, np.interp(grid, run.t, run.r),
                          np.interp(grid, run.t, run.d))
    return np.interp(run.t, grid, y)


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
