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
overlaid with and without the DOB (as Figs. 4-7 of the paper), with a zoom on
the second after a disturbance step, the disturbance d(t) and the command u;
and u, δ against d. Per design: the Bode magnitudes of Q, 1 - Q, S_DOB, T_DOB
and 1/|Δ|. Each run keeps its label and colour in every figure
(:func:`dob_servo.report.designs.run_styles`); legends sit outside the axes,
so they cover no data; an axis whose range is clipped (a derivative kick)
names the range it hides in its title.
"""

import math

from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator
import numpy as np

__all__ = ['bode_figure', 'clip_note', 'COLOURS', 'DPI', 'estimate_figure', 'MAX_POINTS',
           'response_figure', 'ZOOM_S']

MAX_POINTS = 2000
DPI = 90
#: Colour of a run without a style, by variant.
COLOURS = {'pid': 'tab:red', 'pid_dob': 'tab:blue'}
#: Length of the zoom after a disturbance step (s).
ZOOM_S = 1.0
#: Room on the right of the axes for the legends (fraction of the figure width).
_LEGEND_ROOM = 0.3


def _decimate(*arrays):
    n = arrays[0].size
    step = max(1, int(math.ceil(n / MAX_POINTS)))
    return [a[::step] for a in arrays]


def _robust_limits(ax, arrays, low=0.5, high=99.5):
    """
    Clip the y range to percentiles so a one-sample spike (derivative kick) does not rule it.

    Returns
    -------
    tuple of float or None
        The limits of the data shown (before the margin), None when nothing is clipped.

    """
    values = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    lo, hi = np.percentile(values, [low, high])
    full_lo, full_hi = float(np.min(values)), float(np.max(values))
    span = hi - lo
    if span <= 0.0:
        return None
    if full_hi - full_lo > 3.0 * span:
        ax.set_ylim(lo - 0.15 * span, hi + 0.15 * span)
        return float(lo - 0.15 * span), float(hi + 0.15 * span)
    return None


def clip_note(name, unit, limits, arrays):
    """
    Return the text naming the range a clipped axis hides.

    For example ``u clipped to [-1.79, 4.8] V; hides -223 to -1.79 V and 4.8 to
    386 V (peaks 343/386 V)``.

    Parameters
    ----------
    name, unit : str
        The quantity and its unit.
    limits : tuple of float
        The axis limits.
    arrays : list of ndarray
        The curves; each with values outside the limits adds its extreme one to
        the peaks.

    """
    lo, hi = limits
    if abs(lo + hi) <= 0.02 * (hi - lo):
        shown = f'±{max(abs(lo), abs(hi)):.3g} {unit}'
    else:
        shown = f'[{lo:.3g}, {hi:.3g}] {unit}'
    peaks = []
    below, above = math.inf, -math.inf
    for array in arrays:
        a = np.asarray(array, dtype=float)
        outside = a[np.isfinite(a) & ((a < lo) | (a > hi))]
        if outside.size:
            peaks.append(float(outside[np.argmax(np.abs(outside))]))
            below, above = min(below, float(np.min(outside))), max(above, float(np.max(outside)))
    ranges = []
    if below < lo:
        ranges.append(f'{below:.3g} to {lo:.3g} {unit}')
    if above > hi:
        ranges.append(f'{hi:.3g} to {above:.3g} {unit}')
    if not ranges:
        return f'{name} clipped to {shown}'
    hidden = '/'.join(f'{p:.3g}' for p in peaks)
    return f'{name} clipped to {shown}; hides ' + ' and '.join(ranges) + \
        f' (peaks {hidden} {unit})'


def _style(run, styles):
    style = (styles or {}).get(run.label)
    if style is None:
        return ('PID + DOB' if run.dob else 'PID'), COLOURS[run.variant]
    return style['label'], style['colour']


def _legend(ax, fontsize=8):
    """Place the legend of `ax` outside it, on the right."""
    ax.legend(fontsize=fontsize, loc='upper left', bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0)


def _plot_runs(ax, runs, styles, name, value, lw=1.0):
    """Plot ``value(run)`` of every run against its time, in its colour, with its label."""
    for run in runs:
        label, colour = _style(run, styles)
        t, v = _decimate(run.t, value(run))
        ax.plot(t, v, color=colour, lw=lw, label=f'{name}, {label}')


def _mark_onset(ax, run):
    dist = run.disturbance
    if dist.kind != 'none' and dist.start_time > run.t[0]:
        ax.axvline(dist.start_time, color='0.6', lw=0.8, ls=':')


def _zoom_window(runs):
    """Return (start, end) of the zoom after a disturbance step inside the runs, or None."""
    dist = runs[0].disturbance
    if dist.kind != 'step' or not runs[0].t[0] < dist.start_time < runs[0].t[-1]:
        return None
    return dist.start_time, dist.start_time + ZOOM_S


def _same_disturbance(runs):
    first = runs[0]
    return all(r.t.size == first.t.size and np.array_equal(r.t, first.t) and
               np.array_equal(r.d, first.d) for r in runs[1:])


def response_figure(runs, path, title, styles=None):
    """
    Write the overlaid responses of one experiment group.

    Panels: y of every run with r; without a reference, the runs with the DOB
    alone on their own scale (the paper's Fig. 6 view), else the error r - y of
    every run (when the group has runs with and without the DOB); after a
    disturbance step, y - r over the :data:`ZOOM_S` s that follow it; the
    disturbance d(t) each run's plant applied; the command u.

    Parameters
    ----------
    runs : list of Run
        Runs of one group.
    path : str
        PNG file to write.
    title : str
        Figure title.
    styles : dict, optional
        ``{run label: {'label', 'colour'}}``.

    Returns
    -------
    matplotlib.figure.Figure

    """
    with_dob = [r for r in runs if r.dob]
    second = bool(with_dob) and len(with_dob) < len(runs)
    zoom = _zoom_window(runs)
    kinds = ['y'] + (['second'] if second else []) + (['zoom'] if zoom else []) + ['d', 'u']
    height = 2.1 * len(kinds) + 0.8
    fig = Figure(figsize=(10.0, height))
    fig.subplots_adjust(left=0.09, right=1.0 - _LEGEND_ROOM, top=1.0 - 0.45 / height,
                        bottom=0.5 / height, hspace=0.45)
    axes = dict(zip(kinds, fig.subplots(len(kinds), 1)))
    for kind, ax in axes.items():
        if kind not in ('y', 'zoom'):
            ax.sharex(axes['y'])
    ref = runs[0]
    ax = axes['y']
    if ref.reference.kind != 'none':
        t, r = _decimate(ref.t, ref.r)
        ax.plot(t, r, color='k', lw=1.0, ls='--', label='r')
    _plot_runs(ax, runs, styles, 'y', lambda run: run.y, lw=1.1)
    for run in runs:
        _mark_onset(ax, run)
    ax.set_ylabel('position (rad)')
    ax.set_title(title, fontsize=10)
    if second:
        _second_panel(axes['second'], runs, with_dob, styles)
    if zoom:
        _zoom_panel(axes['zoom'], runs, zoom, styles)
    _disturbance_panel(axes['d'], runs, styles)
    ax = axes['u']
    _plot_runs(ax, runs, styles, 'u', lambda run: run.u, lw=0.9)
    curves = [run.u for run in runs]
    limits = _robust_limits(ax, curves)
    ax.set_ylabel('command u (V)')
    ax.set_title(clip_note('u', 'V', limits, curves) if limits else 'command u', fontsize=9)
    ax.set_xlabel('time (s)')
    for ax in axes.values():
        _legend(ax)
        ax.grid(alpha=0.3)
    fig.savefig(path, dpi=DPI)
    return fig


def _second_panel(ax, runs, with_dob, styles):
    if runs[0].reference.kind == 'none':
        # the paper's Fig. 6: the output with the DOB on its own scale
        _plot_runs(ax, with_dob, styles, 'y', lambda run: run.y)
        ax.set_ylabel('position (rad)')
        ax.set_title('with the DOB alone (own scale)', fontsize=9)
    else:
        _plot_runs(ax, runs, styles, 'r - y', lambda run: run.r - run.y)
        ax.set_ylabel('error r - y (rad)')
        ax.set_title('tracking error', fontsize=9)


def _zoom_panel(ax, runs, window, styles):
    start, end = window
    for run in runs:
        label, colour = _style(run, styles)
        inside = (run.t >= start) & (run.t <= end)
        deviation = (run.y - run.r)[inside]
        peak = float(np.max(np.abs(deviation))) if deviation.size else math.nan
        ax.plot(run.t[inside], deviation, color=colour, lw=1.0,
                label=f'{label}: peak |y - r| {peak:.3g} rad')
    ax.set_xlim(start, end)
    ax.set_ylabel('y - r (rad)')
    ax.set_title(f'zoom: {start:g} to {end:g} s, after the disturbance step', fontsize=9)


def _disturbance_panel(ax, runs, styles):
    if _same_disturbance(runs):
        t, d = _decimate(runs[0].t, runs[0].d)
        ax.plot(t, d, color='k', lw=1.0, label='d, every run')
    else:
        _plot_runs(ax, runs, styles, 'd', lambda run: run.d, lw=0.9)
    ax.set_ylabel('d (V)')
    ax.set_title('disturbance d(t) the plant applied', fontsize=9)


def estimate_figure(runs, path, title, styles=None):
    """
    Write u and δ against d, and the estimate error δ - d, for each run of a group.

    Parameters
    ----------
    runs : list of Run
        Runs of one group, one column each.
    path : str
        Where the PNG goes.
    title : str
        Overall title above the columns.
    styles : dict, optional
        ``{run label: {'label', 'colour'}}``.

    Returns
    -------
    matplotlib.figure.Figure

    """
    fig = Figure(figsize=(4.6 * len(runs), 6.2))
    fig.subplots_adjust(left=0.1 / len(runs) + 0.03, right=0.98, top=0.84, bottom=0.24,
                        wspace=0.3, hspace=0.45)
    axes = np.asarray(fig.subplots(2, len(runs), sharex=True, squeeze=False))
    for j, run in enumerate(runs):
        label, colour = _style(run, styles)
        t, d, delta, u = _decimate(run.t, run.d, run.delta, run.u)
        top, bottom = axes[0, j], axes[1, j]
        top.plot(t, u, color='0.55', lw=0.8, label='u')
        top.plot(t, d, color='k', lw=1.2, label='d')
        top.plot(t, delta, color=colour, lw=1.0, ls='--', label=r'$\delta$')
        curves = [run.u, run.d, run.delta]
        limits = _robust_limits(top, curves)
        top.set_title(f'{run.label}: {label}' +
                      ('\n' + clip_note('u, d, δ', 'V', limits, curves) if limits else ''),
                      fontsize=8)
        top.set_ylabel('V')
        raw = run.delta - run.d
        delayed = run.delta - run.d_previous
        t, raw, delayed = _decimate(run.t, raw, delayed)
        bottom.plot(t, raw, color='0.6', lw=0.8, label=r'$\delta_k - d_k$')
        bottom.plot(t, delayed, color=colour, lw=0.9, label=r'$\delta_k - d_{k-1}$')
        limits = _robust_limits(bottom, [run.delta - run.d])
        bottom.set_title(clip_note('δ - d', 'V', limits, [run.delta - run.d]) if limits
                         else 'estimate error', fontsize=8)
        bottom.set_ylabel('estimate error (V)')
        bottom.set_xlabel('time (s)')
        handles, labels = top.get_legend_handles_labels()
        more, more_labels = bottom.get_legend_handles_labels()
        # below the column, under its x label: outside every axes
        bottom.legend(handles + more, labels + more_labels, fontsize=8, ncol=3,
                      loc='upper center', bbox_to_anchor=(0.5, -0.3), borderaxespad=0.0)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=DPI)
    return fig


def bode_figure(bode, robust, path, name=''):
    """
    Write the Bode magnitudes of Q, 1 - Q, S_DOB, T_DOB, and Q against 1/|Δ| (eq. 12).

    Parameters
    ----------
    bode : dict
        From :func:`dob_servo.report.robustness.bode_data`.
    robust : dict
        From :func:`dob_servo.report.robustness.robust_stability`.
    path : str
        PNG file to write.
    name : str
        The design (what tells it from the others), '' for the only one.

    Returns
    -------
    matplotlib.figure.Figure

    """
    f = bode['frequency_hz']
    mag = bode['magnitude']

    def db(x):
        return 20.0 * np.log10(np.maximum(x, 1e-300))

    fig = Figure(figsize=(10.0, 6.4))
    fig.subplots_adjust(left=0.08, right=1.0 - 0.24, top=0.92, bottom=0.08, hspace=0.3)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for key, label, style in (('Q', '$|Q|$', '-'), ('1 - Q', '$|1 - Q|$', '--'),
                              ('S_DOB', r'$|S_{DOB}|$', '-'), ('T_DOB', r'$|T_{DOB}|$', ':')):
        ax1.semilogx(f, db(mag[key]), ls=style, lw=1.2, label=label)
    ax1.set_ylabel('magnitude (dB)')
    ax1.set_ylim(-160.0, 40.0)
    ax1.set_title('DOB filter and sensitivities, eqs. (2), (3), (13)', fontsize=10)
    ax2.semilogx(f, db(mag['Q']), lw=1.2, label='$|Q|$')
    ax2.semilogx(f, db(mag['1/|Delta|']), lw=1.2, label=r'$1/|\Delta|$')
    ax2.semilogx(f, db(mag['Delta Q']), lw=1.0, ls='--', label=r'$|\Delta Q|$')
    ax2.axhline(0.0, color='k', lw=0.8)
    peak_hz = robust['delta_q_peak_hz']
    norm = robust['delta_q_hinf']
    norm_db = 20.0 * math.log10(max(norm, 1e-300))
    ax2.plot([peak_hz], [norm_db], 'ko', ms=4)
    verdict = 'holds' if robust['small_gain_satisfied'] else 'fails'
    ax2.set_title(rf'eq. (12): $\|\Delta Q\|_\infty$ = {norm:.3g} ({norm_db:.1f} dB) at '
                  f'{peak_hz:.3g} Hz, so the test {verdict}', fontsize=10)
    ax2.set_ylabel('magnitude (dB)')
    ax2.set_xlabel('frequency (Hz)')
    ax2.set_ylim(-120.0, 40.0)
    if name:
        fig.suptitle(name, fontsize=10)
    for ax in (ax1, ax2):
        # plain tick labels and no minor ticks: log-axis mathtext labels are slow to lay out
        ax.xaxis.set_major_locator(LogLocator(base=10.0, numticks=12))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f'{x:g}'))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.grid(alpha=0.3)
        _legend(ax)
    fig.savefig(path, dpi=DPI)
    return fig
