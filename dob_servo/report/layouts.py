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
Foxglove and PlotJuggler layouts of the servo topics, for one run or several overlaid.

The same four views in both viewers, each a list of :class:`Series`:

1. the position y (``/joint_states``) against the reference r (``/servo/reference``), rad;
2. the command u (``/servo/command``) and the input the plant applied
   (``/joint_states`` effort), V;
3. the DOB's estimate δ (``/servo/controller_state``) against the disturbance d
   (``/servo/disturbance``), V;
4. the DOB and supervisor state (``dob_enabled``, ``supervisor_fault``, ``saturated``
   of ``/servo/controller_state``).

:func:`foxglove_layout` returns the layout as Foxglove's "Export layout" writes it
(``configById``, ``layout``, ``globalVariables``, ``userNodes``, ``playbackConfig``);
:func:`plotjuggler_layout` the XML of PlotJuggler's "Save layout" (``<root>``,
``<tabbed_widget>``, ``<Tab>``, ``<Container>``, ``<DockSplitter>``, ``<DockArea>``,
``<plot>``, ``<curve name="/topic/field"/>``). The curve names are the series
PlotJuggler's ROS 2 parser makes: ``/topic/<joint>/position`` for a
``sensor_msgs/JointState`` (its parser names the arrays by joint), and
``/topic/data[i]`` for a ``std_msgs/Float64MultiArray`` (the generic one), with
``i`` the field's place in :data:`~dob_servo.wire.topics.CONTROLLER_STATE_FIELDS`.

A run's topics get a prefix (``''`` for a bag as recorded, ``/pid`` for a run in
a combined file). ``config/foxglove/servo.json`` and ``config/plotjuggler/servo.xml``
are these layouts for one run without prefix; ``python -m dob_servo.report.layouts
DIR`` writes them again (a test keeps the committed files equal to them).
"""

from dataclasses import dataclass
import json
import os
import sys
from typing import Optional, Sequence
from xml.sax.saxutils import quoteattr

from dob_servo.wire import topics

__all__ = ['DEFAULT_JOINT', 'FOXGLOVE_FILE', 'foxglove_layout', 'foxglove_text', 'main',
           'PLOTJUGGLER_FILE', 'plotjuggler_layout', 'Series', 'VIEWS']

#: The plant's default ``joint``: the JointState arrays PlotJuggler names by it.
DEFAULT_JOINT = 'servo'
#: Paths of the shipped layouts, relative to the package's ``config`` directory.
FOXGLOVE_FILE = os.path.join('foxglove', 'servo.json')
PLOTJUGGLER_FILE = os.path.join('plotjuggler', 'servo.xml')

#: matplotlib's tab10, one colour per curve of a view.
_COLOURS = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2',
            '#7f7f7f', '#bcbd22', '#17becf')


@dataclass(frozen=True)
class Series:
    """
    One curve: a field of a topic.

    Attributes
    ----------
    topic : str
        Topic name without the run's prefix.
    field : str
        ``position`` / ``velocity`` / ``effort`` of a JointState's only joint, or a
        label of the Float64MultiArray state (``delta``...).
    label : str
        Legend text, with the unit.

    """

    topic: str
    field: str
    label: str

    @property
    def joint_state(self) -> bool:
        """Return whether the topic is a ``sensor_msgs/JointState`` topic."""
        return topics.SERVO_TOPICS[self.topic] == topics.JOINT_STATE_TYPE

    def index(self) -> int:
        """Return the field's place in the state's ``data`` array."""
        fields = {topics.CONTROLLER_STATE: topics.CONTROLLER_STATE_FIELDS,
                  topics.PLANT_STATE: topics.PLANT_STATE_FIELDS}[self.topic]
        return fields.index(self.field)

    def foxglove_path(self, prefix: str) -> str:
        """Return the Foxglove message path, e.g. ``/pid/joint_states.position[0]``."""
        if self.joint_state:
            return f'{prefix}{self.topic}.{self.field}[0]'
        return f'{prefix}{self.topic}.data[{self.index()}]'

    def plotjuggler_name(self, prefix: str, joint: str = DEFAULT_JOINT) -> str:
        """Return PlotJuggler's series name, e.g. ``/pid/joint_states/servo/position``."""
        if self.joint_state:
            return f'{prefix}{self.topic}/{joint}/{self.field}'
        return f'{prefix}{self.topic}/data[{self.index()}]'


#: The views, ``(title with units, state view?, series)``, top to bottom.
VIEWS = (
    ('Position: y against reference r (rad)', False, (
        Series(topics.JOINT_STATES, 'position', 'y (rad)'),
        Series(topics.REFERENCE, 'position', 'r (rad)'))),
    ('Command u and the input the plant applied (V)', False, (
        Series(topics.COMMAND, 'effort', 'u commanded (V)'),
        Series(topics.JOINT_STATES, 'effort', 'u applied (V)'))),
    ('DOB estimate δ against disturbance d (V)', False, (
        Series(topics.CONTROLLER_STATE, 'delta', 'δ (V)'),
        Series(topics.DISTURBANCE, 'effort', 'd (V)'))),
    ('DOB on (1) · supervisor fault (0 none, 1 DOB off, 2 held at 0 V) · saturated (1)',
     True, (
         Series(topics.CONTROLLER_STATE, 'dob_enabled', 'DOB on'),
         Series(topics.CONTROLLER_STATE, 'supervisor_fault', 'supervisor fault'),
         Series(topics.CONTROLLER_STATE, 'saturated', 'saturated'))),
)


def _runs(runs: Optional[Sequence[tuple[str, str]]]) -> list[tuple[str, str]]:
    return list(runs) if runs else [('', '')]


def _label(series: Series, run_label: str) -> str:
    return f'{series.label}, {run_label}' if run_label else series.label


def foxglove_layout(runs: Optional[Sequence[tuple[str, str]]] = None) -> dict:
    """
    Return the Foxglove layout of the views, each run's curves overlaid.

    Every curve is drawn on the log time (``receiveTime``): the states have no
    header, and a view mixing header stamps with log times would put its
    curves on two time axes (a bag recorded on the wall clock). The package's
    recorder logs on the loop's clock (``use_sim_time``), a combined file on
    each run's step time from its start.

    Parameters
    ----------
    runs : sequence of (str, str), optional
        ``(topic prefix, label)`` of each run; one run without prefix if None.

    Returns
    -------
    dict
        The JSON object of an exported Foxglove layout.

    """
    runs = _runs(runs)
    config = {}
    ids = []
    for number, (title, state, members) in enumerate(VIEWS):
        paths = []
        for series in members:
            for prefix, run_label in runs:
                path = {'value': series.foxglove_path(prefix), 'enabled': True,
                        'timestampMethod': 'receiveTime',
                        'label': _label(series, run_label)}
                if not state:
                    path['color'] = _COLOURS[len(paths) % len(_COLOURS)]
                paths.append(path)
        if state:
            panel = f'StateTransitions!servo{number}'
            config[panel] = {'foxglovePanelTitle': title, 'paths': paths, 'isSynced': True}
        else:
            panel = f'Plot!servo{number}'
            config[panel] = {
                'foxglovePanelTitle': title, 'paths': paths, 'showLegend': True,
                'legendDisplay': 'top', 'showPlotValuesInLegend': False,
                'showXAxisLabels': True, 'showYAxisLabels': True, 'isSynced': True,
                'xAxisVal': 'timestamp', 'sidebarDimension': 240}
        ids.append(panel)
    return {'configById': config, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1}, 'layout': _mosaic(ids)}


def _mosaic(ids: list[str]):
    """Return Foxglove's mosaic tree stacking `ids` top to bottom in equal heights."""
    if len(ids) == 1:
        return ids[0]
    return {'first': ids[0], 'second': _mosaic(ids[1:]), 'direction': 'column',
            'splitPercentage': round(100.0 / len(ids), 3)}


def foxglove_text(layout: dict) -> str:
    """Return a layout as the file's text (2-space indents, UTF-8 characters, final newline)."""
    return json.dumps(layout, indent=2, ensure_ascii=False) + '\n'


def plotjuggler_layout(runs: Optional[Sequence[tuple[str, str]]] = None,
                       joint: str = DEFAULT_JOINT, data_file: Optional[str] = None,
                       data_topics: Sequence[str] = ()) -> str:
    """
    Return the PlotJuggler layout (XML) of the views, each run's curves overlaid.

    Parameters
    ----------
    runs : sequence of (str, str), optional
        ``(topic prefix, label)`` of each run; one run without prefix if None.
    joint : str
        The plant's ``joint`` (PlotJuggler names JointState series by it).
    data_file : str, optional
        An MCAP file (relative to the layout's directory) PlotJuggler loads with
        the layout, on log time; none if None.
    data_topics : sequence of str
        The topics of `data_file` PlotJuggler reads (it reads only those listed).

    Returns
    -------
    str
        The XML document.

    """
    runs = _runs(runs)
    count = len(VIEWS)
    sizes = ';'.join([f'{1.0 / count:.6f}'] * count)
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", '<root>',
             ' <tabbed_widget name="Main Window" parent="main_window">',
             '  <Tab tab_name="servo" containers="1">', '   <Container>',
             f'    <DockSplitter orientation="-" count="{count}" sizes="{sizes}">']
    for title, _, members in VIEWS:
        lines += [f'     <DockArea name={quoteattr(title)}>',
                  '      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">',
                  '       <limitY/>']
        number = 0
        for series in members:
            for prefix, _ in runs:
                name = quoteattr(series.plotjuggler_name(prefix, joint))
                colour = _COLOURS[number % len(_COLOURS)]
                lines.append(f'       <curve name={name} color="{colour}"/>')
                number += 1
        lines += ['      </plot>', '     </DockArea>']
    lines += ['    </DockSplitter>', '   </Container>', '  </Tab>',
              '  <currentTabIndex index="0"/>', ' </tabbed_widget>',
              ' <use_relative_time_offset enabled="1"/>',
              ' <streaming_buffer_size value="60"/>']
    if data_file is not None:
        selected = ';'.join(data_topics)
        lines += [' <previouslyLoaded_Datafiles>',
                  f'  <fileInfo filename={quoteattr(data_file)} prefix="">',
                  '   <plugin ID="DataLoad MCAP">',
                  '    <parameters use_timestamp="0" use_mcap_log_time="1" '
                  'clamp_large_arrays="0" max_array_size="500" '
                  f'selected_topics={quoteattr(selected)}/>',
                  '   </plugin>', '  </fileInfo>', ' </previouslyLoaded_Datafiles>']
    lines.append('</root>')
    return '\n'.join(lines) + '\n'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Write the shipped layouts under the config directory given (default ``config``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    config = args[0] if args else 'config'
    for name, text in ((FOXGLOVE_FILE, foxglove_text(foxglove_layout())),
                       (PLOTJUGGLER_FILE, plotjuggler_layout())):
        path = os.path.join(config, name)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, 'w', encoding='utf-8') as stream:
            stream.write(text)
        print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
