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
The viewer layouts and ``report --combined``, checked against bags the package writes.

A layout's series are resolved independently of :mod:`dob_servo.report.layouts`:
every message of a bag written as the recorder writes it
(:func:`servo_bags.write_servo_bag`) is flattened into the names the viewers
give its fields, PlotJuggler's (``/topic/<joint>/position`` for a JointState,
``/topic/data[i]`` for an array) and Foxglove's message paths
(``/topic.position[0]``, ``/topic.data[i]``), with the ``mcap`` library's
reader; each curve of a layout must name one of them. The combined file is
read back with the ``mcap`` library and the package's reader and compared
message by message with its sources.
"""

from collections import Counter, defaultdict
import json
import os
from pathlib import Path
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

from dob_servo.bag.reader import BagReader
from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.report import cli as report_cli
from dob_servo.report import layouts
from dob_servo.wire import cdr, topics
from mcap.reader import make_reader
import pytest

from servo_bags import write_servo_bag

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / 'config'
STEPS = 400


def flattened_fields(mcap_path):
    """
    Return the series names the viewers make of a file's messages.

    Returns
    -------
    tuple of set
        ``(plotjuggler, foxglove)``: PlotJuggler's series names and Foxglove's
        message paths of every numeric value present in at least one message.

    """
    plotjuggler, foxglove = set(), set()
    with open(mcap_path, 'rb') as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            topic = channel.topic
            if schema.name == topics.JOINT_STATE_TYPE:
                _, names, *arrays = cdr.decode_joint_state(message.data)
                for field, values in zip(('position', 'velocity', 'effort'), arrays):
                    for index, value in enumerate(values):
                        plotjuggler.add(f'{topic}/{names[index]}/{field}')
                        foxglove.add(f'{topic}.{field}[{index}]')
            elif schema.name == topics.MULTI_ARRAY_TYPE:
                _, values = cdr.decode_float64_multi_array(message.data)
                for index in range(len(values)):
                    plotjuggler.add(f'{topic}/data[{index}]')
                    foxglove.add(f'{topic}.data[{index}]')
    return plotjuggler, foxglove


def state_labels(mcap_path, topic):
    """Return the field labels a state topic's first message carries."""
    with open(mcap_path, 'rb') as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=[topic]):
            labels, _ = cdr.decode_float64_multi_array(message.data)
            return labels[0].split(',')
    raise AssertionError(f'{mcap_path}: no message on {topic}')


def foxglove_paths(layout):
    """Return ``{panel title: [(path, label)]}`` of a Foxglove layout."""
    return {config['foxglovePanelTitle']: [(p['value'], p['label']) for p in config['paths']]
            for config in layout['configById'].values()}


def plotjuggler_curves(text):
    """Return ``{dock title: [curve name]}`` of a PlotJuggler layout."""
    root = ET.fromstring(text)
    return {area.get('name'): [curve.get('name') for curve in area.iter('curve')]
            for area in root.iter('DockArea')}


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Two runs, PID and PID + DOB, written as the recorder writes them."""
    out = tmp_path_factory.mktemp('bags')
    made = {}
    for variant, log_base in (('pid', 1_700_000_000_000_000_000),
                              ('pid_dob', 1_700_000_100_000_000_000)):
        result = simulate(paper_experiment('step_disturbance', variant), steps=STEPS)
        path = out / 'step_disturbance' / variant
        write_servo_bag(result, path, start_ns=5_000_000_000 if variant == 'pid' else 0,
                        log_base=log_base)
        made[variant] = path
    return made


def test_shipped_layouts_are_the_generated_ones():
    """``config/`` holds what :mod:`~dob_servo.report.layouts` writes (no hand edits lost)."""
    fox = (CONFIG / layouts.FOXGLOVE_FILE).read_text(encoding='utf-8')
    assert fox == layouts.foxglove_text(layouts.foxglove_layout()), \
        'config/foxglove/servo.json differs; run python -m dob_servo.report.layouts'
    pj = (CONFIG / layouts.PLOTJUGGLER_FILE).read_text(encoding='utf-8')
    assert pj == layouts.plotjuggler_layout(), \
        'config/plotjuggler/servo.xml differs; run python -m dob_servo.report.layouts'


def test_shipped_layouts_name_fields_of_a_recorded_bag(bags):
    """Every curve of both shipped layouts is a field the recorder's bag carries."""
    mcap = next(bags['pid'].glob('*.mcap'))
    pj_names, fox_paths = flattened_fields(mcap)
    fox = json.loads((CONFIG / layouts.FOXGLOVE_FILE).read_text(encoding='utf-8'))
    pj = plotjuggler_curves((CONFIG / layouts.PLOTJUGGLER_FILE).read_text(encoding='utf-8'))
    fox_views = foxglove_paths(fox)
    assert set(fox_views) == set(pj), f'the two layouts differ in views: {fox_views} {pj}'
    for title, paths in fox_views.items():
        for path, _ in paths:
            assert path in fox_paths, \
                f'Foxglove panel {title!r}: {path} is in no message; paths: {sorted(fox_paths)}'
    for title, names in pj.items():
        for name in names:
            assert name in pj_names, \
                f'PlotJuggler plot {title!r}: {name} is no series; series: {sorted(pj_names)}'
    assert len(layout_series(fox_views)) == 9, f'curves: {fox_views}'


def mosaic_leaves(node):
    """Return the panel ids of a Foxglove mosaic tree (a string leaf or a split)."""
    if isinstance(node, str):
        return [node]
    assert set(node) >= {'first', 'second', 'direction'}, f'not a mosaic split: {node}'
    assert node['direction'] in ('row', 'column'), 'direction ' + node['direction']
    return mosaic_leaves(node['first']) + mosaic_leaves(node['second'])


def check_foxglove_format(layout):
    """Assert what Foxglove's layout import reads: panels by id, a mosaic, the plot paths."""
    assert {'configById', 'layout'} <= set(layout), f'keys: {sorted(layout)}'
    leaves = mosaic_leaves(layout['layout'])
    assert sorted(leaves) == sorted(layout['configById']), \
        f'mosaic {leaves} against panels ' + str(sorted(layout['configById']))
    for panel, config in layout['configById'].items():
        kind, _, instance = panel.partition('!')
        assert kind in ('Plot', 'StateTransitions') and instance, f'panel id {panel!r}'
        assert config['paths'], f'{panel}: no paths'
        methods = {path['timestampMethod'] for path in config['paths']}
        assert methods == {'receiveTime'}, f'{panel}: curves on several time axes {methods}'
        for value in (path['value'] for path in config['paths']):
            assert re.fullmatch(r'(/[A-Za-z0-9_]+)+\.[a-z_]+\[\d+\]', value), \
                f'{panel}: {value!r} is not a /topic.field[i] message path'
        if kind == 'Plot':
            axis = config['xAxisVal']
            assert axis == 'timestamp', f'{panel}: x axis {axis}'


def check_plotjuggler_format(text):
    """Assert the structure of PlotJuggler's saved layouts: root, tab, splitter, plots."""
    root = ET.fromstring(text)
    assert root.tag == 'root', f'root element {root.tag}'
    widget = root.find('tabbed_widget')
    assert widget is not None and widget.get('parent') == 'main_window', 'no tabbed_widget'
    tabs = widget.findall('Tab')
    assert len(tabs) == 1 and tabs[0].get('containers') == '1', 'one Tab, one Container'
    splitter = tabs[0].find('Container/DockSplitter')
    areas = splitter.findall('DockArea')
    count = splitter.get('count')
    assert int(count) == len(areas) == len(layouts.VIEWS), \
        f'splitter count {count}, {len(areas)} dock areas'
    sizes = [float(size) for size in splitter.get('sizes').split(';')]
    assert len(sizes) == len(areas) and abs(sum(sizes) - 1.0) < 1e-4, f'sizes {sizes}'
    for area in areas:
        plot, title = area.find('plot'), area.get('name')
        assert plot is not None and plot.get('mode') == 'TimeSeries', f'{title}: no time plot'
        assert plot.findall('curve'), f'{title}: no curves'
    assert widget.find('currentTabIndex') is not None, 'no currentTabIndex'


def test_shipped_layouts_follow_the_viewers_formats():
    """The JSON and the XML parse and have the structure each viewer's layout files have."""
    check_foxglove_format(json.loads((CONFIG / layouts.FOXGLOVE_FILE).read_text(
        encoding='utf-8')))
    check_plotjuggler_format((CONFIG / layouts.PLOTJUGGLER_FILE).read_text(encoding='utf-8'))


def layout_series(views):
    """Return every ``(path, label)`` of the views."""
    return [item for paths in views.values() for item in paths]


def test_layouts_show_y_r_u_delta_d_with_units_and_the_state(bags):
    """The views plot the named signals, with units, and the DOB and supervisor state."""
    mcap = next(bags['pid'].glob('*.mcap'))
    controller = state_labels(mcap, topics.CONTROLLER_STATE)
    fox = json.loads((CONFIG / layouts.FOXGLOVE_FILE).read_text(encoding='utf-8'))
    by_label = {label: path for path, label in layout_series(foxglove_paths(fox))}

    def state(name):
        return f'{topics.CONTROLLER_STATE}.data[{controller.index(name)}]'

    expected = {
        'y (rad)': f'{topics.JOINT_STATES}.position[0]',
        'r (rad)': f'{topics.REFERENCE}.position[0]',
        'u commanded (V)': f'{topics.COMMAND}.effort[0]',
        'u applied (V)': f'{topics.JOINT_STATES}.effort[0]',
        'd (V)': f'{topics.DISTURBANCE}.effort[0]',
        'δ (V)': state('delta'),
        'DOB on': state('dob_enabled'),
        'supervisor fault': state('supervisor_fault'),
    }
    for label, path in expected.items():
        assert by_label.get(label) == path, \
            f'{label!r} plots {by_label.get(label)}, expected {path} (labels of the bag: ' \
            f'{controller})'
    for title in foxglove_paths(fox):
        assert re.search(r'\((rad|V)\)|\(0 none', title), f'no unit in the title {title!r}'


def test_layout_values_match_the_bag(bags):
    """The series a layout names carry the run's values (y, δ) at the recorded step."""
    result = simulate(paper_experiment('step_disturbance', 'pid'), steps=STEPS)
    mcap = next(bags['pid'].glob('*.mcap'))
    fox = json.loads((CONFIG / layouts.FOXGLOVE_FILE).read_text(encoding='utf-8'))
    by_label = {label: path for path, label in layout_series(foxglove_paths(fox))}
    values = defaultdict(list)
    with open(mcap, 'rb') as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if schema.name == topics.JOINT_STATE_TYPE:
                _, _, position, _, effort = cdr.decode_joint_state(message.data)
                first = position[0] if len(position) else None
                values[f'{channel.topic}.position[0]'].append(first)
                values[f'{channel.topic}.effort[0]'].append(effort[0] if len(effort) else None)
            elif schema.name == topics.MULTI_ARRAY_TYPE:
                _, data = cdr.decode_float64_multi_array(message.data)
                for index, value in enumerate(data):
                    values[f'{channel.topic}.data[{index}]'].append(value)
    for label, column in (('y (rad)', result.y), ('d (V)', result.d), ('δ (V)', result.delta),
                          ('r (rad)', result.r), ('u commanded (V)', result.u),
                          ('DOB on', result.dob_enabled)):
        got = values[by_label[label]]
        assert got == list(column), f'{label} in the bag differs from the run ({by_label[label]})'


def read_back(path, publish_times=None):
    """
    Return ``{topic: [(log time, data)]}`` and ``{topic: (schema, channel)}`` of a file.

    `publish_times`, a dict, gets ``{topic: [(publish time, data)]}``.
    """
    messages, kinds = defaultdict(list), {}
    with open(path, 'rb') as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            messages[channel.topic].append((message.log_time, message.data))
            if publish_times is not None:
                publish_times.setdefault(channel.topic, []).append(
                    (message.publish_time, message.data))
            kinds[channel.topic] = (schema, channel)
    return messages, kinds


def test_combined_file_holds_every_message_of_each_run(bags, tmp_path, capsys):
    """``report --combined``: each run's messages, bytes, schemas, log times under its prefix."""
    out = tmp_path / 'compare.mcap'
    code = report_cli.main(['--combined', str(out), str(bags['pid']), str(bags['pid_dob'])])
    assert code == 0, f'report --combined failed: {capsys.readouterr()}'
    recorded_at = {}
    combined, kinds = read_back(out, recorded_at)
    for prefix, variant in (('/pid', 'pid'), ('/pid_dob', 'pid_dob')):
        source, source_kinds = read_back(next(bags[variant].glob('*.mcap')))
        assert sum(map(len, source.values())) > 6 * STEPS, f'source {variant}: {source.keys()}'
        for topic, items in source.items():
            mine = combined.get(prefix + topic)
            assert mine is not None, f'{prefix}{topic} missing; topics: {sorted(combined)}'
            assert len(mine) == len(items), \
                f'{prefix}{topic}: {len(mine)} messages, {variant} has {len(items)}'
            assert Counter(recorded_at[prefix + topic]) == Counter(items), \
                f'{prefix}{topic}: (original log time, payload) pairs differ from {variant}'
            assert [d for _, d in sorted(mine, key=lambda m: m[0])] == \
                [d for _, d in sorted(items, key=lambda m: m[0])], \
                f'{prefix}{topic}: messages out of their recorded order'
            schema, channel = kinds[prefix + topic]
            source_schema, source_channel = source_kinds[topic]
            assert (schema.name, schema.encoding, schema.data, channel.message_encoding) == \
                (source_schema.name, source_schema.encoding, source_schema.data,
                 source_channel.message_encoding), f'{prefix}{topic}: schema or encoding differs'
            assert dict(channel.metadata) == dict(source_channel.metadata), \
                f'{prefix}{topic}: channel metadata differs'
    assert sorted(combined) == sorted(
        p + t for p in ('/pid', '/pid_dob') for t in read_back(
            next(bags['pid'].glob('*.mcap')))[0]), f'extra topics: {sorted(combined)}'
    assert kinds['/pid/joint_states'][0].encoding == 'ros2msg', 'schema encoding'
    assert kinds['/pid/joint_states'][1].message_encoding == 'cdr', 'message encoding'
    with BagReader(str(out)) as bag:
        counts = {name: info.count for name, info in bag.topics.items()}
        seen = Counter(name for name, *_ in bag.messages())
    assert counts == {t: len(m) for t, m in combined.items()}, f'own reader counts: {counts}'
    assert seen == Counter(counts), f'own reader messages: {seen}'


def test_combined_file_aligns_the_runs_step_by_step(bags, tmp_path):
    """Step k of each run is logged at k dt in the combined file, whatever its stamps."""
    out = tmp_path / 'compare.mcap'
    assert report_cli.main(['--combined', str(out), str(bags['pid']), str(bags['pid_dob'])]) == 0
    combined, _ = read_back(out)
    dt_ns = 1_000_000
    for prefix in ('/pid', '/pid_dob'):
        for topic in (topics.JOINT_STATES, topics.REFERENCE, topics.DISTURBANCE):
            items = sorted(combined[prefix + topic])
            stamps = [cdr.decode_clock(data) for _, data in items]
            logs = [log for log, _ in items]
            assert logs == [k * dt_ns for k in range(len(items))], \
                f'{prefix}{topic}: log times {logs[:5]}..., expected k * {dt_ns}'
            assert stamps[0] == (5_000_000_000 if prefix == '/pid' else 0), \
                f'{prefix}{topic}: first stamp {stamps[0]} (payload changed?)'
        states = sorted(combined[prefix + topics.CONTROLLER_STATE])
        assert [log for log, _ in states] == [k * dt_ns for k in range(STEPS)], \
            f'{prefix} controller state not on the steps'


def test_combined_layouts_overlay_the_runs(bags, tmp_path):
    """The layouts beside the combined file plot each curve of both runs, and they exist."""
    out = tmp_path / 'compare.mcap'
    assert report_cli.main(['--combined', str(out), str(bags['pid']), str(bags['pid_dob'])]) == 0
    pj_names, fox_paths = flattened_fields(out)
    fox = json.loads((tmp_path / 'compare.foxglove.json').read_text(encoding='utf-8'))
    pj_text = (tmp_path / 'compare.plotjuggler.xml').read_text(encoding='utf-8')
    check_foxglove_format(fox)
    check_plotjuggler_format(pj_text)
    views = foxglove_paths(fox)
    single = foxglove_paths(layouts.foxglove_layout())
    for title, paths in views.items():
        wanted = {p.replace('/', prefix + '/', 1) for p, _ in single[title]
                  for prefix in ('/pid', '/pid_dob')}
        assert {p for p, _ in paths} == wanted, f'{title}: {paths}'
        for path, label in paths:
            assert path in fox_paths, f'{title}: {path} in no message of the combined file'
            run = 'pid_dob' if path.startswith('/pid_dob/') else 'pid'
            assert label.endswith(', ' + run), f'{path}: label {label!r} names no run'
    for title, names in plotjuggler_curves(pj_text).items():
        assert len(names) == 2 * len(single[title]), f'{title}: {names}'
        for name in names:
            assert name in pj_names, f'PlotJuggler {title!r}: {name} is no series'
    root = ET.fromstring(pj_text)
    info = root.find('previouslyLoaded_Datafiles/fileInfo')
    assert info is not None and info.get('filename') == 'compare.mcap', 'data file not named'
    selected = info.find('plugin/parameters').get('selected_topics').split(';')
    assert sorted(selected) == sorted(read_back(out)[0]), f'selected topics: {selected}'


def test_combined_file_passes_mcap_doctor(bags, tmp_path):
    """The ``mcap`` CLI's ``doctor`` accepts the combined file."""
    mcap = shutil.which('mcap')
    if mcap is None:
        pytest.skip('mcap CLI not on PATH (source .ros-clients/env.sh)')
    out = tmp_path / 'compare.mcap'
    assert report_cli.main(['--combined', str(out), str(bags['pid']), str(bags['pid_dob'])]) == 0
    proc = subprocess.run([mcap, 'doctor', str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, f'mcap doctor:\n{proc.stdout}{proc.stderr}'


def test_combined_refuses_to_overwrite(bags, tmp_path, capsys):
    """An existing output is refused in one line, exit 2, and left as it was."""
    out = tmp_path / 'compare.mcap'
    layout = tmp_path / 'compare.foxglove.json'
    layout.write_text('mine', encoding='utf-8')
    code = report_cli.main(['--combined', str(out), str(bags['pid']), str(bags['pid_dob'])])
    err = capsys.readouterr().err
    assert code == 2 and err.count('\n') == 1 and 'exists' in err, f'code {code}: {err!r}'
    assert layout.read_text(encoding='utf-8') == 'mine', 'the user file was replaced'
    assert not out.exists(), 'the combined file was written anyway'
    code = report_cli.main(['--combined', str(out), '--overwrite', str(bags['pid']),
                            str(bags['pid_dob'])])
    assert code == 0 and out.exists(), f'--overwrite failed: {capsys.readouterr()}'


def test_combined_prefixes_from_names_and_labels(bags, tmp_path, capsys):
    """Runs sharing a name get their parent's too; LABEL=BAG names one; clashes are refused."""
    out = tmp_path / 'same.mcap'
    twin = tmp_path / 'other' / 'pid'
    shutil.copytree(bags['pid'], twin)
    assert report_cli.main(['--combined', str(out), str(bags['pid']), str(twin)]) == 0, \
        capsys.readouterr()
    names = set(read_back(out)[0])
    assert f'/step_disturbance/pid{topics.JOINT_STATES}' in names and \
        f'/other/pid{topics.JOINT_STATES}' in names, f'topics: {sorted(names)}'
    out = tmp_path / 'labelled.mcap'
    assert report_cli.main(['--combined', str(out), 'tau 0.5ms=' + str(bags['pid_dob']),
                            str(bags['pid'])]) == 0, capsys.readouterr()
    assert f'/tau_0_5ms{topics.JOINT_STATES}' in set(read_back(out)[0]), 'label not used'
    capsys.readouterr()
    code = report_cli.main(['--combined', str(tmp_path / 'clash.mcap'),
                            'a=' + str(bags['pid']), 'a=' + str(bags['pid_dob'])])
    err = capsys.readouterr().err
    assert code == 2 and 'prefix /a' in err and err.count('\n') == 1, f'{code}: {err!r}'
    assert not os.path.exists(tmp_path / 'clash.mcap'), 'a refused run wrote a file'
