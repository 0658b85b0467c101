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
PNG figures of the report (matplotlib ``Figure`` objects, Agg, no pyplot state).

Plots are decimated to about :data:`MAX_POINTS` samples per curve (the numbers
of the report always use every sample). Per experiment group: the responses
overlaid with and without the DOB (as Figs. 4-7 of the paper) and u, delta
against d; once: the Bode magnitudes of Q, 1 - Q, S_DOB, T_DOB and 1/|Delta|.
"""

import math

from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator
import numpy as np

__all__ = ['bode_figure', 'COLOURS', 'DPI', 'estimate_figure', 'MAX_POINTS', 'response_figure']

MAX_POINTS = 2000
DPI = 90
COLOURS = {'pid': 'tab:red', 'pid_dob': 'tab:blue'}


def _decimate(*arrays):
    n = arrays[0].size
    step = max(1, int(math.ceil(n / MAX_POINTS)))
    return [a[::step] for a in arrays]


def _robust_limits(ax, arrays, low=0.5, high=99.5):
    """Clip the y range to percentiles so a one-sample spike (derivative kick) does not rule it."""
    values = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return False
    lo, hi = np.percentile(values, [low, high])
    full_lo, full_hi = float(np.min(values)), float(np.max(values))
    span = hi - lo
    if span <= 0.0:
        return False
    if full_hi - full_lo > 3.0 * span:
        ax.set_ylim(lo - 0.15 * span, hi + 0.15 * span)
        return True
    return False


def _label(run):
    return 'PID + DOB' if run.dob else 'PID'


def _mark_onset(ax, run):
    dist = run.disturbance
    if dist.kind != 'none' and dist.start_time > run.t[0]:
        ax.axvline(dist.start_time, color='0.6', lw=0.8, ls=':')


def response_figure(runs, path, title):
    """
    Write the overlaid responses of one experiment group.

    Panels: (a) y of every run with r; (b) without a reference, the runs
    with the DOB alone on their own scale (the paper's Fig. 6 view), else the
    error r - y of every run; (c) the command u.

    Parameters
    ----------
    runs : list of Run
        Runs of one group.
    path : str
        PNG file to write.
    title : str
        Figure title.

    """
    with_dob = [r for r in runs if r.dob]
    panels = 3 if with_dob and len(with_dob) < len(runs) else 2
    fig = Figure(figsize=(8.0, 2.3 * panels + 0.6))
    fig.subplots_adjust(left=0.1, right=0.97, top=1.0 - 0.45 / (2.3 * panels + 0.6),
                        bottom=0.5 / (2.3 * panels + 0.6), hspace=0.3)
    axes = fig.subplots(panels, 1, sharex=True)
    ax = axes[0]
    ref = runs[0]
    if ref.reference.kind != 'none':
        t, r = _decimate(ref.t, ref.r)
        ax.plot(t, r, color='k', lw=1.0, ls='--', label='r')
    for run in runs:
        t, y = _decimate(run.t, run.y)
        ax.plot(t, y, color=COLOURS[run.variant], lw=1.1, label=f'y, {_label(run)}')
        _mark_onset(ax, run)
    ax.set_ylabel('position (rad)')
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc='upper right')
    ax.grid(alpha=0.3)
    if panels == 3:
        ax = axes[1]
        if ref.reference.kind == 'none':
            # the paper's Fig. 6: the output with the DOB on its own scale
            for run in with_dob:
                t, y = _decimate(run.t, run.y)
                ax.plot(t, y, color=COLOURS[run.variant], lw=1.0, label=f'y, {_label(run)}')
            ax.set_ylabel('position (rad)')
            ax.set_title('with the DOB alone (own scale)', fontsize=9)
        else:
            for run in runs:
                t, y, r = _decimate(run.t, run.y, run.r)
                ax.plot(t, r - y, color=COLOURS[run.variant], lw=1.0,
                        label=f'r - y, {_label(run)}')
            ax.set_ylabel('error r - y (rad)')
            ax.set_title('tracking error', fontsize=9)
        ax.legend(fontsize=8, loc='upper right')
        ax.grid(alpha=0.3)
    ax = axes[-1]
    curves = []
    for run in runs:
        t, u = _decimate(run.t, run.u)
        ax.plot(t, u, color=COLOURS[run.variant], lw=0.9, label=f'u, {_label(run)}')
        curves.append(run.u)
    clipped = _robust_limits(ax, curves)
    ax.set_ylabel('command u (V)' + (' (clipped)' if clipped else ''))
    ax.set_xlabel('time (s)')
    ax.legend(fontsize=8, loc='upper right')
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=DPI)


def estimate_figure(runs, path, title):
    """
    Write u and delta against d, and the estimate error delta - d, for each run of a group.

    Parameters
    ----------
    runs : list of Run
        Runs of one group, one column each.
    path : str
        Where the PNG goes.
    title : str
        Overall title above the columns.

    """
    fig = Figure(figsize=(4.2 * len(runs), 5.0))
    fig.subplots_adjust(left=0.1, right=0.98, top=0.88, bottom=0.1, wspace=0.28, hspace=0.2)
    axes = np.asarray(fig.subplots(2, len(runs), sharex=True, squeeze=False))
    for j, run in enumerate(runs):
        t, d, delta, u = _decimate(run.t, run.d, run.delta, run.u)
        ax = axes[0, j]
        ax.plot(t, u, color='0.55', lw=0.8, label='u')
        ax.plot(t, d, color='k', lw=1.2, label='d')
        ax.plot(t, delta, color=COLOURS[run.variant], lw=1.0, ls='--', label='delta')
        clipped = _robust_limits(ax, [run.u, run.d, run.delta])
        ax.set_title(f'{run.label} ({_label(run)})', fontsize=9)
        ax.set_ylabel('V' + (' (clipped)' if clipped else ''))
        ax.legend(fontsize=7, loc='upper right')
        ax.grid(alpha=0.3)
        ax = axes[1, j]
        raw = run.delta - run.d
        delayed = run.delta - run.d_previous
        t, raw, delayed = _decimate(run.t, raw, delayed)
        ax.plot(t, raw, color='0.6', lw=0.8, label='delta_k - d_k')
        ax.plot(t, delayed, color=COLOURS[run.variant], lw=0.9, label='delta_k - d_(k-1)')
        clipped = _robust_limits(ax, [run.delta - run.d])
        ax.set_ylabel('estimate error (V)' + (' (clipped)' if clipped else ''))
        ax.set_xlabel('time (s)')
        ax.legend(fontsize=7, loc='upper right')
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=DPI)


def bode_figure(bode, robust, path):
    """
    Write the Bode magnitudes of Q, 1 - Q, S_DOB, T_DOB, and Q against 1/|Delta| (eq. 12).

    Parameters
    ----------
    bode : dict
        From :func:`dob_servo.report.robustness.bode_data`.
    robust : dict
        From :func:`dob_servo.report.robustness.robust_stability`.
    path : str
        PNG file to write.

    """
    f = bode['frequency_hz']
    mag = bode['magnitude']

    def db(x):
        return 20.0 * np.log10(np.maximum(x, 1e-300))

    fig = Figure(figsize=(8.0, 6.4))
    fig.subplots_adjust(left=0.1, right=0.97, top=0.95, bottom=0.08, hspace=0.25)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for name, style in (('Q', '-'), ('1 - Q', '--'), ('S_DOB', '-'), ('T_DOB', ':')):
        ax1.semilogx(f, db(mag[name]), ls=style, lw=1.2, label=f'|{name}|')
    ax1.set_ylabel('magnitude (dB)')
    ax1.set_ylim(-160.0, 40.0)
    ax1.set_title('DOB filter and sensitivities, eqs. (2), (3), (13)', fontsize=10)
    ax1.legend(fontsize=8, loc='lower left')
    ax2.semilogx(f, db(mag['Q']), lw=1.2, label='|Q|')
    ax2.semilogx(f, db(mag['1/|Delta|']), lw=1.2, label='1/|Delta|')
    ax2.semilogx(f, db(mag['Delta Q']), lw=1.0, ls='--', label='|Delta Q|')
    ax2.axhline(0.0, color='k', lw=0.8)
    peak_hz = robust['delta_q_peak_hz']
    norm = robust['delta_q_hinf']
    ax2.plot([peak_hz], [20.0 * math.log10(norm)], 'ko', ms=4)
    verdict = 'holds' if robust['small_gain_satisfied'] else 'fails'
    ax2.set_title(f'eq. (12): ||Delta Q||_inf = {norm:.3g} ({20 * math.log10(norm):.1f} dB) '
                  f'at {peak_hz:.3g} Hz, so the test {verdict}', fontsize=10)
    ax2.set_ylabel('magnitude (dB)')
    ax2.set_xlabel('frequency (Hz)')
    ax2.set_ylim(-120.0, 40.0)
    ax2.legend(fontsize=8, loc='lower left')
    for ax in (ax1, ax2):
        # plain tick labels and no minor ticks: log-axis mathtext labels are slow to lay out
        ax.xaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f'{x:g}'))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=DPI)
