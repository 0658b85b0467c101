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
The report's figures, read from their matplotlib artists (issue 21 req 4, 3), no ROS.

The report runs in this process on bags of the offline simulator with the
parameters the recorder stores; each Figure it draws is kept and its axes,
lines, texts and legends are compared with the simulator's arrays and the
experiment's settings:

- the step figure has an axis on 4-5 s, the second after the disturbance
  step, with y - r of each run (PID 0.0404 rad peak, PID + DOB 0.000868 rad);
- d(t) is drawn;
- the command axis clipped around the derivative kick names the range it hides
  (up to 343/386 V);
- no text says "delta": δ is typeset;
- every legend lies outside every data axes and inside the figure;
- runs with three τ keep a distinct colour and a label naming τ in every figure;
- each design's Bode figure names it, and its title follows the eq. (12) verdict.
"""

from pathlib import Path
import re

from dob_servo.report import cli as report_cli
from dob_servo.report import figures, synthetic
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.text import Text
import numpy as np
import pytest
from test_report_recorded import (params_of, simulate_params, write_tau_bags,
                                  write_verdict_bags)

#: The step experiment's disturbance step (s) and the zoom length after it (s).
STEP_TIME = 4.0
ZOOM_S = 1.0


def report_with_figures(bags, out):
    """Run the report here on `bags`; return ``{figure function: [Figure, ...]}``."""
    made = {}

    def keep(function):
        def wrapped(*args, **kwargs):
            figure = function(*args, **kwargs)
            made.setdefault(function.__name__, []).append(figure)
            return figure
        return wrapped
    with pytest.MonkeyPatch.context() as patch:
        for name in ('response_figure', 'estimate_figure', 'bode_figure'):
            patch.setattr(figures, name, keep(getattr(figures, name)))
        code = report_cli.main([str(b) for b in bags] + ['--out', str(out), '--jobs', '1'])
    assert code == 0, f'report on {bags} exited with {code}'
    return made


def axes_titled(figure, start):
    """Return the one axes of `figure` whose title starts with `start`."""
    found = [ax for ax in figure.axes if ax.get_title().startswith(start)]
    assert len(found) == 1, f'{len(found)} axes titled {start!r}: ' + \
        repr([ax.get_title() for ax in figure.axes])
    return found[0]


def every_figure(made):
    return [figure for made_by in made.values() for figure in made_by]


@pytest.fixture(scope='module')
def step_pair(tmp_path_factory):
    """Return the paper's step-disturbance pair (8 s): simulator results, the report's figures."""
    work = tmp_path_factory.mktemp('step')
    results = {}
    for variant in ('pid', 'pid_dob'):
        params = params_of(variant, 'step_disturbance')
        assert params['disturbance']['start_time'] == STEP_TIME, params['disturbance']
        results[variant] = simulate_params(params)
        synthetic.write_result_bag(results[variant], str(work / variant), parameters=params)
    made = report_with_figures([work / 'pid', work / 'pid_dob'], work / 'report')
    return results, made, work / 'report'


def test_step_figure_zooms_on_the_second_after_the_disturbance_step(step_pair):
    results, made, _ = step_pair
    (figure,) = made['response_figure']
    zoom = axes_titled(figure, 'zoom')
    assert zoom.get_xlim() == pytest.approx((STEP_TIME, STEP_TIME + ZOOM_S), abs=1e-12), \
        f'zoom axis on {zoom.get_xlim()} s, the step is at {STEP_TIME} s'
    peaks = {}
    for line, variant in zip(zoom.get_lines(), ('pid', 'pid_dob')):
        result = results[variant]
        inside = (result.t >= STEP_TIME) & (result.t <= STEP_TIME + ZOOM_S)
        np.testing.assert_allclose(line.get_xdata(), result.t[inside], rtol=0, atol=1e-12,
                                   err_msg=f'{variant}: zoom times')
        np.testing.assert_allclose(line.get_ydata(), (result.y - result.r)[inside], rtol=0,
                                   atol=1e-12, err_msg=f'{variant}: zoom shows y - r')
        peaks[variant] = float(np.max(np.abs(result.y - result.r)[inside]))
        assert f'{peaks[variant]:.3g} rad' in line.get_label(), \
            f'{variant}: label {line.get_label()!r}, peak |y - r| {peaks[variant]:.4g} rad'
    assert peaks['pid'] == pytest.approx(0.0404, abs=5e-5) and \
        peaks['pid_dob'] == pytest.approx(0.000868, abs=5e-7), \
        f'peaks {peaks} rad (issue 21: 0.040, 0.0009)'
    low, high = zoom.get_ylim()
    assert low <= -max(abs(np.min((r.y - r.r)[r.t >= STEP_TIME])) for r in results.values()) \
        and high >= peaks['pid'], f'zoom y range {low, high} cuts the data'


def test_disturbance_is_drawn(step_pair):
    results, made, _ = step_pair
    (figure,) = made['response_figure']
    ax = axes_titled(figure, 'disturbance d(t)')
    (line,) = ax.get_lines()
    t = np.asarray(line.get_xdata())
    expected = np.where(t >= STEP_TIME - 1e-9, 0.5, 0.0)   # 0.5 V from 4 s, the experiment
    np.testing.assert_array_equal(line.get_ydata(), expected, err_msg='d(t) drawn')
    assert t[0] == 0.0 and t[-1] >= results['pid'].t[-1] - 0.01, f'd drawn over {t[0]}-{t[-1]} s'
    assert ax.get_ylabel() == 'd (V)', ax.get_ylabel()


def test_clipped_command_axis_names_the_range_it_hides(step_pair):
    results, made, _ = step_pair
    (figure,) = made['response_figure']
    ax = axes_titled(figure, 'u clipped')
    low, high = ax.get_ylim()
    u = np.concatenate([results[v].u for v in ('pid', 'pid_dob')])
    assert u.max() > high and u.min() < low, f'u {u.min()}..{u.max()} V inside {low, high}'
    peaks = [float(results[v].u[np.argmax(np.abs(results[v].u))]) for v in ('pid', 'pid_dob')]
    assert [round(p) for p in peaks] == [343, 386], f'the derivative kicks {peaks} V'
    title = ax.get_title()
    expected = (f'u clipped to [{low:.3g}, {high:.3g}] V; hides {u.min():.3g} to {low:.3g} V '
                f'and {high:.3g} to {u.max():.3g} V (peaks 343/386 V)')
    assert title == expected, f'title {title!r}, expected {expected!r}'
    unclipped = axes_titled(figure, 'disturbance d(t)')
    assert 'clipped' not in unclipped.get_title(), unclipped.get_title()


def test_clip_note_names_both_sides():
    curves = [np.array([-7.0, 0.0, 1.0]), np.array([0.0, 9.5])]
    note = figures.clip_note('u', 'V', (-2.0, 2.0), curves)
    assert note == 'u clipped to ±2 V; hides -7 to -2 V and 2 to 9.5 V (peaks -7/9.5 V)', note
    assert figures.clip_note('u', 'V', (-2.0, 2.0), [np.zeros(3)]) == 'u clipped to ±2 V'


def test_delta_is_typeset(step_pair):
    _, made, out = step_pair
    texts = [text.get_text() for figure in every_figure(made) for text in figure.findobj(Text)]
    plain = [text for text in texts if re.search(r'(?<![\\A-Za-z])delta', text, re.IGNORECASE)]
    assert not plain, f'texts that spell delta: {plain}'
    assert any(r'$\delta$' == text for text in texts) and any('δ' in text for text in texts), \
        'no typeset δ in the figures'
    report = (out / 'report.md').read_text(encoding='utf-8')
    assert 'u and δ against d](' in report, 'report.md names the estimate figure with "delta"'


def legend_boxes(figure):
    """Return (legend, its window extent) of every legend of `figure`, drawn as saved."""
    figure.set_dpi(figures.DPI)
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    renderer = canvas.get_renderer()
    legends = [ax.get_legend() for ax in figure.axes if ax.get_legend()] + list(figure.legends)
    return [(legend, legend.get_window_extent(renderer)) for legend in legends]


def assert_legends_outside(figure, name):
    boxes = legend_boxes(figure)
    assert boxes, f'{name}: no legend'
    outer = figure.bbox
    for legend, box in boxes:
        labels = [t.get_text() for t in legend.get_texts()]
        assert box.x0 >= outer.x0 and box.x1 <= outer.x1 and box.y0 >= outer.y0 and \
            box.y1 <= outer.y1, f'{name}: legend {labels} at {box.bounds} leaves the figure ' \
            f'{outer.bounds}'
        for ax in figure.axes:
            area = ax.get_window_extent()
            overlap = (min(box.x1, area.x1) - max(box.x0, area.x0),
                       min(box.y1, area.y1) - max(box.y0, area.y0))
            assert min(overlap) <= 0.0, \
                f'{name}: legend {labels} {box.bounds} covers the axes ' \
                f'{ax.get_title()!r} {area.bounds} by {overlap} px'


def test_legends_lie_outside_the_data_axes(step_pair, tau_figures):
    for made in (step_pair[1], tau_figures[0]):
        for function, made_by in made.items():
            for i, figure in enumerate(made_by):
                assert_legends_outside(figure, f'{function} {i}')


def test_legend_check_sees_a_legend_on_the_data():
    """The check above fails for a legend placed inside the axes."""
    from matplotlib.figure import Figure
    figure = Figure()
    ax = figure.subplots()
    ax.plot([0, 1], [0, 1], label='y')
    ax.legend(loc='center')
    with pytest.raises(AssertionError, match='covers the axes'):
        assert_legends_outside(figure, 'inside')


@pytest.fixture(scope='module')
def tau_figures(tmp_path_factory):
    """Return the figures of PID and DOB runs with τ = 0.5, 1 and 5 ms (3-s sine runs)."""
    work = tmp_path_factory.mktemp('taus')
    bags, _ = write_tau_bags(work)
    return report_with_figures(bags, work / 'report'), work / 'report'


def test_tau_runs_keep_distinct_colours_and_labels_in_every_figure(tau_figures):
    made, _ = tau_figures
    (response,) = made['response_figure']
    ax = response.axes[0]
    lines = [line for line in ax.get_lines() if line.get_label().startswith('y, ')]
    labels = [line.get_label() for line in lines]
    assert labels == ['y, PID', 'y, PID + DOB, τ = 0.5 ms', 'y, PID + DOB, τ = 1 ms',
                      'y, PID + DOB, τ = 5 ms'], f'labels {labels}'
    colours = [line.get_color() for line in lines]
    assert len(set(colours)) == 4, f'colours {dict(zip(labels, colours))}'
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert all(label in legend for label in labels), f'legend {legend}'
    for other in response.axes[1:]:
        for line in other.get_lines():
            name = line.get_label().split(', ', 1)[-1].split(':')[0]
            if name in [label[3:] for label in labels]:
                assert line.get_color() == colours[[lb[3:] for lb in labels].index(name)], \
                    f'{other.get_title()!r}: {line.get_label()} in {line.get_color()}'
    (estimate,) = made['estimate_figure']
    tops = [ax.get_title() for ax in estimate.axes[:4]]
    for tau in ('0.5', '1', '5'):
        assert any(f'τ = {tau} ms' in title for title in tops), f'estimate titles {tops}'


def test_each_design_has_its_bode_figure_named_by_it(tau_figures):
    made, out = tau_figures
    titles = [figure.get_suptitle() for figure in made['bode_figure']]
    assert titles == ['τ = 1 ms', 'τ = 0.5 ms', 'τ = 5 ms'], f'Bode figures {titles}'
    for i in (1, 2, 3):
        assert (out / f'fig_bode_{i}.png').is_file(), f'fig_bode_{i}.png not written'


def test_bode_title_follows_the_verdict(tmp_path):
    """The paper's models fail eq. (12); a nominal 5 % above the plant passes (0.05)."""
    write_verdict_bags(tmp_path)
    made = report_with_figures([tmp_path / 'paper', tmp_path / 'close'], tmp_path / 'r')
    verdicts = []
    for figure in made['bode_figure']:
        title = figure.axes[1].get_title()
        norm = float(re.search(r'\$ = ([0-9.e+-]+) ', title).group(1))
        verdicts.append((title.endswith('so the test holds'), norm))
    assert verdicts[0][0] is False and verdicts[0][1] > 1.0, f'paper models: {verdicts[0]}'
    # Pn = 1.05 P: Delta = P/Pn - 1 = 1/1.05 - 1 at every frequency, and max |Q| = Q(0) = 1
    assert verdicts[1][0] is True and verdicts[1][1] == pytest.approx(
        abs(1 / 1.05 - 1), rel=2e-3), f'nominal 5 % off: {verdicts[1]}'


def test_report_md_has_no_fixed_caption(step_pair):
    _, _, out = step_pair
    report = Path(out / 'report.md').read_text(encoding='utf-8')
    assert 'it does not at low frequency' not in report, 'the fixed Bode caption is back'
