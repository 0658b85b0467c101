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
The figures of ``dob-servo design`` (matplotlib ``Figure`` objects, Agg, no pyplot state).

- ``design_bode.png``: |Q| and |1 - Q| of the recommended design, continuous and
  as the controller runs it (Tustin, up to the Nyquist frequency), and 1/|Delta|,
  Delta = P/Pn - 1 (eq. 12 holds where |Q| < 1/|Delta| everywhere);
- ``design_tradeoff.png``: worst-case attenuation over the delays at the first
  frequency against the noise gain, one point per candidate: filled where the
  sampled loop is stable for the whole model-error set and the plant model at
  every delay, hollow otherwise, crossed where a phase margin is below the
  rule's minimum; the stable region shaded (below the best attenuation a stable
  candidate reaches at that noise gain or less); the noise-gain bound and the
  recommended design marked. Candidates unstable with the plant model at some
  delay have no worst-case attenuation and are counted in the title.
"""

import math
import os

from dob_servo.core.design import frequency_key
from dob_servo.core.freqresp import hz_to_rad_s
from dob_servo.core.lti import DiscreteStateSpace
from dob_servo.core.robust import multiplicative_uncertainty
from dob_servo.core.xferfcn import TransferFunction
from dob_servo.tools.output import refuse_existing
from matplotlib.figure import Figure
import numpy as np

__all__ = ['bode_figure', 'tradeoff_figure', 'write_plots']

DPI = 90


def _discrete_response(model, dt, frequency_hz):
    sampled = DiscreteStateSpace.from_tf(model, dt, 'tustin')
    z = np.exp(2j * np.pi * frequency_hz * dt)
    n = sampled.A.shape[0]
    x = np.linalg.solve(z[:, None, None] * np.eye(n) - sampled.A,
                        np.broadcast_to(sampled.B, (z.size,) + sampled.B.shape))
    return (sampled.C @ x + sampled.D)[:, 0, 0]


def bode_figure(result, base, plant, path):
    """Write the Bode plot (magnitude, phase) of Q, 1 - Q and 1/|Delta| of the recommendation."""
    best = result.recommended
    config = best.candidate.config(base)
    q = config.q_filter()
    nyquist = 0.5 / config.sample_time
    f = np.logspace(-2, math.log10(nyquist * 10.0), 600)
    sampled_f = f[f <= nyquist]
    # 1 - Q as its own transfer function (den - num) / den: 1 - Q(jw) in floating point
    # loses every digit where |1 - Q| is below 1e-9.
    sensitivity = TransferFunction(np.polysub(q.den, q.num), q.den)
    q_c = q.frequency_response(hz_to_rad_s(f))
    s_c = sensitivity.frequency_response(hz_to_rad_s(f))
    q_d = _discrete_response(q, config.sample_time, sampled_f)
    s_d = _discrete_response(sensitivity, config.sample_time, sampled_f)
    delta = multiplicative_uncertainty(plant, config.nominal())
    fig = Figure(figsize=(8, 7))
    ax, phase = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    curves = (('|Q|', 'tab:blue', q_c, q_d), ('|1 - Q|', 'tab:orange', s_c, s_d))
    for name, colour, continuous, sampled in curves:
        ax.loglog(f, np.abs(continuous), color=colour, ls='--', label=f'{name} continuous')
        ax.loglog(sampled_f, np.abs(sampled), color=colour, label=f'{name} sampled (Tustin)')
        phase.semilogx(f, np.degrees(np.unwrap(np.angle(continuous))), color=colour, ls='--')
        phase.semilogx(sampled_f, np.degrees(np.unwrap(np.angle(sampled))), color=colour,
                       label=f'arg {name[1:-1]} sampled')
    with np.errstate(divide='ignore'):
        ax.loglog(f, 1.0 / np.abs(delta.frequency_response(hz_to_rad_s(f))),
                  color='tab:green', label='1/|Delta|, Delta = P/Pn - 1')
    for axis in (ax, phase):
        axis.axvline(nyquist, color='grey', lw=0.8, ls=':', label=f'Nyquist {nyquist:g} Hz')
        axis.grid(True, which='both', alpha=0.3)
    c = best.candidate
    ax.set_title(f'recommended: tau {c.tau * 1e3:.3g} ms, N/r {c.order}/{c.relative_degree}, '
                 f'{c.dob_input}; ||Delta Q||inf {best.delta_q_hinf:.3g}')
    ax.set_ylabel('magnitude')
    ax.set_ylim(1e-6, 1e3)
    ax.legend(fontsize=7, loc='lower left')
    phase.set_xlabel('frequency (Hz)')
    phase.set_ylabel('phase (deg)')
    phase.legend(fontsize=7, loc='lower left')
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)


def tradeoff_figure(result, path):
    """Write worst-case attenuation against noise gain, the stable candidates marked."""
    key = frequency_key(result.frequencies_hz[0])
    fig = Figure(figsize=(10, 5))
    ax = fig.add_subplot(1, 1, 1)
    stable_points = []
    hidden = 0
    for r in result.candidates:
        worst = r.worst_attenuation(key)
        if r.noise_gain is None or worst is None:
            hidden += 1
            continue
        ok = r.stable and r.plant_stable
        colour = 'tab:blue' if r.candidate.dob_input == 'commanded' else 'tab:purple'
        ax.scatter(r.noise_gain, worst, s=30, edgecolors=colour,
                   facecolors=colour if ok else 'none', zorder=3)
        if ok:
            stable_points.append((r.noise_gain, worst))
            if min(r.margins['phase_margin_deg']) < result.min_phase_margin:
                ax.scatter(r.noise_gain, worst, s=70, marker='x', color='black', zorder=4)
    if stable_points:
        # The stable region: at each noise gain, up to the best stable attenuation so far.
        points = sorted(stable_points)
        xs = [x for x, _ in points]
        best_so_far = np.maximum.accumulate([y for _, y in points])
        edge_x = xs + [xs[-1] * 1.5]
        edge_y = list(best_so_far) + [best_so_far[-1]]
        ax.fill_between(edge_x, min(y for _, y in points) / 1.5, edge_y, step='post',
                        color='tab:green', alpha=0.12, label='stable region (reached by a '
                        'stable candidate\nat this noise gain or less)')
    if math.isfinite(result.noise_bound):
        ax.axvline(result.noise_bound, color='tab:red', ls='--',
                   label=f'noise-gain bound {result.noise_bound:.3g} V/rad')
    best = result.recommended
    if best is not None:
        ax.scatter(best.noise_gain, best.worst_attenuation(key), s=160, marker='*',
                   color='tab:red', zorder=5, label='recommended')
    ax.scatter([], [], color='tab:blue', label='commanded, stable (filled)')
    ax.scatter([], [], color='tab:purple', label='applied, stable (filled)')
    ax.scatter([], [], facecolors='none', edgecolors='grey',
               label='unstable for Pn x/ M\nat some delay (hollow)')
    ax.scatter([], [], marker='x', color='black',
               label=f'stable, phase margin\n< {result.min_phase_margin:g} deg at some delay')
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlabel('noise gain, measurement to u, delay 0 (V/rad, H2)')
    ax.set_ylabel(f'worst attenuation at {key} Hz over delays 0..{result.delay_max}')
    if hidden:
        ax.set_title(f'not shown: {hidden} candidate(s) unstable with the plant model at some '
                     'delay', fontsize=9)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)


def write_plots(result, base, plant, directory, overwrite=False):
    """
    Write ``design_bode.png`` (if a design is recommended) and ``design_tradeoff.png``.

    Raises
    ------
    DobServoError
        If a figure exists and `overwrite` is false.

    """
    os.makedirs(directory, exist_ok=True)
    names = ['design_tradeoff.png'] + (['design_bode.png'] if result.recommended else [])
    for name in names:
        refuse_existing(os.path.join(directory, name), overwrite)
    tradeoff_figure(result, os.path.join(directory, 'design_tradeoff.png'))
    if result.recommended:
        bode_figure(result, base, plant, os.path.join(directory, 'design_bode.png'))
    return [os.path.join(directory, name) for name in names]
