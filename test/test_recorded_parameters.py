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
The nodes' parameters in a bag, and the report's models taken from them (no ROS).

Bags are written by the offline simulator (:mod:`dob_servo.report.synthetic`)
with the parameters stored as the recorder stores them. The expected
amplitudes are the continuous-time |T_yd(j 2 pi)| of
:func:`dob_servo.core.paper.paper_closed_loops` at tau = 2 ms and 1 ms. The
recording of real nodes is in ``test_own_settings_ros.py``.
"""

from dataclasses import replace
import json
import math
import os
from pathlib import Path

from dob_servo.bag.errors import BagError
from dob_servo.bag.recorded_params import (encode_parameters, PARAMETERS_RECORD, read_parameters,
                                           RecordedParameters)
from dob_servo.bag.recover import recover_bag
from dob_servo.bag.writer import BagWriter
from dob_servo.core import paper, timeresp
from dob_servo.core.config import experiment_files, experiment_from_files, merge_params_files
from dob_servo.core.simulate import simulate
from dob_servo.report import cli as report_cli
from dob_servo.report import synthetic
from dob_servo.report.models import NO_RECORD_NOTE
from dob_servo.wire import topics
import pytest

REPO = Path(__file__).resolve().parents[1]
#: Relative agreement of the report's predicted amplitude with |T_yd| (a 3 s run).
AMPLITUDE_RTOL = 1e-3


def tau2_file(directory):
    """Write a params file that sets the DOB's tau to 2 ms; return its path."""
    path = Path(directory) / 'tau2.yaml'
    path.write_text('/controller:\n  ros__parameters:\n    dob.tau: 0.002\n', encoding='utf-8')
    return path


def exact_amplitude(tau):
    """Return 3 |T_yd(j 2 pi)| (rad) of the paper's loop with the DOB at `tau` (s)."""
    _, with_dob = paper.paper_closed_loops(tau=tau,
                                           derivative_tf=paper.SERVO_DERIVATIVE_FILTER_TIME)
    return timeresp.sine_amplitude(with_dob.t_yd, 3.0, 1.0)


def predicted_amplitude(report_dir):
    """Return the report's predicted 1 Hz amplitude of its first run, and the run section."""
    data = json.loads((Path(report_dir) / 'report.json').read_text(encoding='utf-8'))
    section = data['runs'][0]
    return section['predicted']['disturbance']['periodic']['amplitude'], section, data


def report(*args):
    """Run the report CLI here; fail with its exit code."""
    code = report_cli.main([str(a) for a in args] + ['--no-figures'])
    assert code == 0, f'report {args} exited with {code}'


@pytest.fixture(scope='module')
def tau2_bags(tmp_path_factory):
    """Simulate a 3 s tau = 2 ms sine-disturbance run; write it with and without parameters."""
    work = tmp_path_factory.mktemp('tau2')
    files = experiment_files('sine_disturbance', 'pid_dob') + [tau2_file(work)]
    experiment = experiment_from_files(files)
    result = simulate(replace(experiment, plant=replace(experiment.plant, duration=3.0)))
    params = merge_params_files(files)
    params['plant']['duration'] = 3.0
    recorded, bare = work / 'recorded', work / 'bare'
    synthetic.write_result_bag(result, str(recorded), parameters=params)
    synthetic.write_result_bag(result, str(bare))
    return work, recorded, bare, params


def test_parameters_round_trip_and_rosbag2_readers(tmp_path):
    bag = tmp_path / 'b'
    nodes = {'/controller': {'kp': 10.0, 'dob.tau': 0.002, 'u_max': math.inf,
                             'nominal.den': [0.0254, 1.0, 0.0], 'dob.enabled': True,
                             'dob.method': 'tustin', 'dob.order': 2}}
    with BagWriter(str(bag)) as writer:
        cid = writer.add_topic(topics.CLOCK, topics.CLOCK_TYPE)
        writer.add_metadata(PARAMETERS_RECORD, encode_parameters(nodes, {'/plant': 'gone'}))
        for k in range(10):
            writer.write(cid, k, bytes(4) + k.to_bytes(4, 'little') + bytes(4), k)
        with pytest.raises(BagError, match='reserved'):
            writer.add_metadata('rosbag2', {'a': 'b'})
    got = read_parameters(str(bag))
    assert got == RecordedParameters(nodes=nodes, missing={'/plant': 'gone'}), \
        f'parameters read back differ: {got}'
    from mcap.reader import make_reader
    with open(bag / 'b_0.mcap', 'rb') as stream:
        names = [m.name for m in make_reader(stream).iter_metadata()]
    assert names.count(PARAMETERS_RECORD) == 1 and 'rosbag2' in names, \
        f'mcap metadata records: {names}'
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        assert reader.message_count == 10, 'rosbags does not read the bag'
        assert len(list(reader.messages())) == 10, 'rosbags does not read the messages'


def test_no_record_is_none_and_recover_keeps_it(tmp_path):
    bag = tmp_path / 'b'
    with BagWriter(str(bag), chunk_size=256) as writer:
        cid = writer.add_topic(topics.CLOCK, topics.CLOCK_TYPE)
        writer.write(cid, 0, bytes(12), 0)
    assert read_parameters(str(bag)) is None, 'a bag without the record gave parameters'
    cut = tmp_path / 'cut'
    nodes = {'/plant': {'model.num': [15.985, 18.75], 'sample_time': 0.001}}
    writer = BagWriter(str(cut), chunk_size=256).open()
    cid = writer.add_topic(topics.CLOCK, topics.CLOCK_TYPE)
    writer.add_metadata(PARAMETERS_RECORD, encode_parameters(nodes, {}))
    writer.write_many((cid, k, bytes(12), k) for k in range(200))
    writer._stream.close()  # killed: no summary, no footer, no metadata.yaml
    mcap = cut / 'cut_0.mcap'
    os.truncate(mcap, os.path.getsize(mcap) // 2)
    recovered = recover_bag(str(cut))
    assert read_parameters(recovered['output']).nodes == nodes, \
        'recover lost the parameters record'


def test_report_predicts_from_recorded_parameters(tau2_bags, tmp_path):
    _, recorded, _, _ = tau2_bags
    report(recorded, '--out', tmp_path / 'r')
    amplitude, section, data = predicted_amplitude(tmp_path / 'r')
    expected, paper_value = exact_amplitude(0.002), exact_amplitude(0.001)
    assert abs(expected - paper_value) > 10 * AMPLITUDE_RTOL * expected, 'test cannot tell'
    assert amplitude == pytest.approx(expected, rel=AMPLITUDE_RTOL), \
        f'predicted {amplitude} rad, |T_yd| at tau = 2 ms gives {expected} (1 ms: {paper_value})'
    assert section['models']['q']['tau'] == 0.002, f"models {section['models']}"
    assert data['models']['origin'] == 'recorded', f"models {data['models']}"
    text = (tmp_path / 'r' / 'report.md').read_text(encoding='utf-8')
    assert 'dob_servo.parameters' in text and str(recorded) in text, \
        'report.md does not say the models are the recorded ones'


def test_report_without_record_falls_back_with_a_note(tau2_bags, tmp_path):
    _, _, bare, _ = tau2_bags
    report(bare, '--out', tmp_path / 'r')
    amplitude, section, data = predicted_amplitude(tmp_path / 'r')
    assert amplitude == pytest.approx(exact_amplitude(0.001), rel=AMPLITUDE_RTOL), \
        f'predicted {amplitude} rad, not the config/paper.yaml loop'
    assert data['models']['note'] == NO_RECORD_NOTE, f"note {data['models']['note']!r}"
    text = (tmp_path / 'r' / 'report.md').read_text(encoding='utf-8')
    assert NO_RECORD_NOTE in text, 'report.md does not say the bag holds no parameters'


def test_params_file_overrides_recorded_and_says_so(tau2_bags, tmp_path):
    _, recorded, _, _ = tau2_bags
    paper_yaml = REPO / 'config' / 'paper.yaml'
    report(recorded, '--out', tmp_path / 'r', '--params-file', paper_yaml)
    amplitude, section, data = predicted_amplitude(tmp_path / 'r')
    assert amplitude == pytest.approx(exact_amplitude(0.001), rel=AMPLITUDE_RTOL), \
        f'predicted {amplitude} rad: --params-file did not override the recorded tau'
    assert data['models']['origin'] == 'files', f"models {data['models']}"
    text = (tmp_path / 'r' / 'report.md').read_text(encoding='utf-8')
    assert str(paper_yaml) in text and 'override the parameters recorded' in text, \
        'report.md does not say --params-file overrides the recorded parameters'


def test_runs_with_different_parameters_are_each_predicted(tau2_bags, tmp_path):
    _, recorded, bare, _ = tau2_bags
    report(bare, recorded, '--out', tmp_path / 'r')
    data = json.loads((tmp_path / 'r' / 'report.json').read_text(encoding='utf-8'))
    amplitudes = {s['label']: s['predicted']['disturbance']['periodic']['amplitude']
                  for s in data['runs']}
    assert amplitudes['bare'] == pytest.approx(exact_amplitude(0.001), rel=AMPLITUDE_RTOL) and \
        amplitudes['recorded'] == pytest.approx(exact_amplitude(0.002), rel=AMPLITUDE_RTOL), \
        f'per-run predictions {amplitudes}'
    assert data['models_differ'] == ['recorded'], f"models_differ {data['models_differ']}"
    text = (tmp_path / 'r' / 'report.md').read_text(encoding='utf-8')
    assert 'Run recorded:' in text, 'report.md does not list the run with other models'
