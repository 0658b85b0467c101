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
Robust stability of the configured models and the data of the Bode figure.

Eq. (12) small-gain test ``||Delta Q||_inf <= 1``, the smallest-tau search and
the closed-loop poles; frequencies rad/s and Hz.
"""

import math

from dob_servo.core import freqresp, loops, robust
from dob_servo.core.xferfcn import TransferFunction
import numpy as np

__all__ = ['bode_data', 'bode_grid', 'robust_stability', 'violation_bands']


def bode_grid(f_min_hz=1e-4, f_max_hz=1e4, points_per_decade=60):
    """Return the angular frequency grid (rad/s) of the Bode figure."""
    return freqresp.log_frequency_grid(f_min_hz, f_max_hz, points_per_decade)


def robust_stability(models):
    """
    Eq. (12) small-gain test and the closed-loop poles of the configured models.

    Returns
    -------
    dict
        ``delta_q_hinf`` (||Delta Q||_inf, its frequency in rad/s and Hz),
        ``delta_dc``, ``delta_peak``, ``small_gain_satisfied``, the smallest-tau
        search (``smallest_tau``), the poles with and without the DOB and of the
        inner DOB loop, whether each loop is stable, and ``violation_hz``: the
        frequency bands ``[low, high]`` (Hz) of the Bode grid where
        |Delta Q| > 1 (empty when eq. 12 holds), with ``grid_hz``, the grid's ends.

    """
    delta = robust.multiplicative_uncertainty(models.plant, models.nominal)
    dq = robust.hinf_norm_delta_q(models.plant, models.nominal, models.q)
    peak = robust.hinf_norm(delta)
    c = models.config
    search = robust.smallest_tau(models.plant, models.nominal, c.dob_order,
                                 c.dob_relative_degree)
    inner = loops.dob_loop(models.plant, models.nominal, models.q)
    out = {
        'delta_q_hinf': dq.norm, 'delta_q_peak_rad_s': dq.omega,
        'delta_q_peak_hz': dq.omega / (2.0 * math.pi),
        'delta_dc': float(abs(delta.evaluate(0.0))) if delta.den[-1] else math.inf,
        'delta_peak': peak.norm, 'delta_peak_rad_s': peak.omega,
        'small_gain_satisfied': bool(dq.norm <= 1.0),
        'smallest_tau': {'tau': search.tau, 'norm': search.norm,
                         'tau_at_norm': search.tau_at_norm, 'reason': search.reason},
        'dob_inner_poles': _poles(inner.poles()),
        'violation_hz': violation_bands(models),
        'grid_hz': [float(f) for f in freqresp.rad_s_to_hz(bode_grid()[[0, -1]])],
    }
    for name, dob in (('without_dob', False), ('with_dob', True)):
        loop = models.loop(dob)
        poles = loop.poles()
        out[name] = {'poles': _poles(poles), 'stable': loop.is_stable(),
                     'slowest_real_part': float(np.max(poles.real))}
    return out


def violation_bands(models, omega=None):
    """
    Return the frequency bands (Hz) where |Delta(j w) Q(j w)| > 1.

    Parameters
    ----------
    models : Models
        The design: P, Pn and Q.
    omega : ndarray, optional
        Angular frequencies (rad/s); the Bode grid by default.

    Returns
    -------
    list of [float, float]
        ``[low, high]`` of each band: where log |Delta Q| crosses 0, interpolated
        linearly in log frequency between grid points, or the grid's end.

    """
    omega = bode_grid() if omega is None else omega
    delta = robust.multiplicative_uncertainty(models.plant, models.nominal)
    level = np.log(np.maximum(np.abs((delta * TransferFunction.of(models.q)).frequency_response(
        omega)), 1e-300))
    hz = freqresp.rad_s_to_hz(omega)
    log_f = np.log(hz)
    above = level > 0.0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], above.astype(np.int8), [0]))))

    def crossing(i, j):
        """Return the frequency where the level crosses 0 between grid points i and j."""
        x = log_f[i] + (log_f[j] - log_f[i]) * level[i] / (level[i] - level[j])
        return float(np.exp(x))
    bands = []
    for first, end in zip(edges[::2], edges[1::2]):
        low = crossing(first - 1, first) if first > 0 else float(hz[0])
        high = crossing(end - 1, end) if end < omega.size else float(hz[-1])
        bands.append([low, high])
    return bands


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
    inner = loops.dob_loop(models.plant, models.nominal, models.q)
    delta = robust.multiplicative_uncertainty(models.plant, models.nominal)
    q = TransferFunction.of(models.q)
    mag = {
        'Q': np.abs(q.frequency_response(omega)),
        '1 - Q': np.abs(1.0 - q.frequency_response(omega)),
        'S_DOB': np.abs(TransferFunction.of(inner.s_dob).frequency_response(omega)),
        'T_DOB': np.abs(TransferFunction.of(inner.t_dob).frequency_response(omega)),
        'Delta Q': np.abs((delta * q).frequency_response(omega)),
    }
    mag['1/|Delta|'] = 1.0 / np.abs(delta.frequency_response(omega))
    return {'frequency_hz': freqresp.rad_s_to_hz(omega), 'magnitude': mag}
