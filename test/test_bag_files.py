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

"""Bag layer without ROS processes: writer, readers agree, recover, series, layouts, bad input."""

import os

from dob_servo.bag import reader as bag_reader
from dob_servo.bag import typedefs
from dob_servo.bag.errors import BagError, OutputExistsError
from dob_servo.bag.recover import main as recover_main
from dob_servo.bag.series import load_run, load_states
from dob_servo.bag.writer import BagWriter
from dob_servo.core.config import paper_experiment
from dob_servo.core.errors import DobServoError
from dob_servo.core.simulate import simulate
from dob_servo.report import runs as report_runs
from dob_servo.report.synthetic import write_result_bag
from dob_servo.wire import cdr, topics
import numpy as np
import pytest

pytest.importorskip('rclpy')
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402


def js(k):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    msg.name = ['axis']
    msg.position, msg.velocity, msg.effort = [k * 0.5], [1.0], [float(k)]
    return serialize_message(msg)


def write(path, n, compression='zstd', chunk_size=1 << 20):
    with BagWriter(path, compression=compression, chunk_size=chunk_size) as bag:
        cid = bag.add_topic(topics.DISTURBANCE, topics.JOINT_STATE_TYPE)
        for k in range(n):
            bag.write(cid, 1000 + k, js(k))


def test_definition_and_hash_like_rosbag2():
    text = typedefs.message_definition('sensor_msgs/msg/JointState')
    assert '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert text.index('MSG: std_msgs/Header') < text.index('MSG: builtin_interfaces/Time')
    assert typedefs.type_hash('sensor_msgs/msg/JointState').startswith('RIHS01_')


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_readers_agree(tmp_path, compression):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    bag = str(tmp_path / 'b')
    write(bag, 500, compression)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as rdr:
        values = [store.deserialize_cdr(raw, c.msgtype).effort[0]
                  for c, _, raw in rdr.messages()]
    assert values == [float(k) for k in range(500)], 'rosbags disagrees'
    run = load_run(bag, require=(topics.DISTURBANCE,))
    assert list(run.disturbance['value']) == values
    assert run.metadata['message_count'] == 500


def test_truncated_recover_and_errors(tmp_path, capsys):
    bag = str(tmp_path / 'b')
    write(bag, 3000, chunk_size=8192)
    mcap_path = os.path.join(bag, 'b_0.mcap')
    os.truncate(mcap_path, os.path.getsize(mcap_path) // 2)
    os.remove(os.path.join(bag, 'metadata.yaml'))
    assert bag_reader.info_main([bag]) == 1
    err = capsys.readouterr().err.strip()
    assert 'truncated' in err and mcap_path in err and len(err.splitlines()) == 1, err
    assert recover_main([bag]) == 0
    run = load_run(bag + '.recovered', require=(topics.DISTURBANCE,))
    n = len(run.disturbance['value'])
    assert 0 < n < 3000
    assert list(run.disturbance['value']) == [float(k) for k in range(n)]
    with pytest.raises(BagError, match='no topic /servo/controller_state'):
        load_run(bag + '.recovered')
    assert issubclass(BagError, DobServoError)
    assert bag_reader.info_main([str(tmp_path / 'none')]) == 1
    with open(tmp_path / 'x.mcap', 'wb') as stream:
        stream.write(b'not an mcap file at all')
    assert bag_reader.info_main([str(tmp_path / 'x.mcap')]) == 1
    assert 'not an MCAP file' in capsys.readouterr().err


def test_refuses_overwrite(tmp_path):
    bag = str(tmp_path / 'b')
    write(bag, 3)
    with pytest.raises(BagError, match='already exists'):
        write(bag, 3)
    with BagWriter(bag, overwrite=True) as writer:
        writer.add_topic(topics.CLOCK, topics.CLOCK_TYPE)
    assert set(bag_reader.BagReader(bag).open().topics) == {topics.CLOCK}


def test_overwrite_keeps_user_files(tmp_path):
    bag = tmp_path / 'thesis'
    (bag / 'sub').mkdir(parents=True)
    (bag / 'thesis.txt').write_bytes(b'chapter 1\n')
    (bag / 'sub' / 'data.csv').write_bytes(b't,y\n')
    with pytest.raises(OutputExistsError, match='already exists'):
        write(str(bag), 3)
    assert sorted(os.listdir(bag)) == ['sub', 'thesis.txt'], 'a refused writer wrote files'
    for name in (topics.DISTURBANCE, topics.CLOCK):  # an earlier bag, then its replacement
        with BagWriter(str(bag), overwrite=True) as writer:
            writer.add_topic(name, topics.JOINT_STATE_TYPE)
    assert set(bag_reader.BagReader(str(bag)).open().topics) == {topics.CLOCK}, 'not replaced'
    assert (bag / 'thesis.txt').read_bytes() == b'chapter 1\n', 'thesis.txt changed'
    assert (bag / 'sub' / 'data.csv').read_bytes() == b't,y\n', 'sub/data.csv changed'
    empty = tmp_path / 'empty'
    empty.mkdir()
    write(str(empty), 3)  # an empty directory is taken without overwrite
    assert bag_reader.read_metadata(str(empty))['message_count'] == 3, 'empty directory refused'


#: /servo/plant_state before it named the applied command (bags recorded until issue 10).
PLANT_STATE_FIELDS_V1 = ('t', 'y_true', 'y_measured', 'velocity', 'u', 'd', 'u_plus_d')


def write_plant_states(path, labels, rows):
    with BagWriter(path) as bag:
        for topic, fields in ((topics.CONTROLLER_STATE, topics.CONTROLLER_STATE_FIELDS),
                              (topics.PLANT_STATE, labels)):
            cid = bag.add_topic(topic, topics.MULTI_ARRAY_TYPE)
            for k, row in enumerate(rows):
                values = row if topic == topics.PLANT_STATE else [k * 1e-3] + [0.0] * (
                    len(fields) - 1)
                bag.write(cid, k * 1_000_000, cdr.encode_float64_multi_array(
                    ','.join(fields), values))


def test_plant_state_old_and_new_layouts(tmp_path):
    """Both layouts load by their labels; what an old bag lacks is NaN; others are refused."""
    old_rows = [[k * 1e-3, 0.1 * k, 0.1 * k, 0.0, 1.0 + k, 2.0, 3.0 + k] for k in range(4)]
    write_plant_states(str(tmp_path / 'old'), PLANT_STATE_FIELDS_V1, old_rows)
    plant = load_run(str(tmp_path / 'old')).plant
    assert set(topics.PLANT_STATE_FIELDS) <= set(plant), f'fields {sorted(plant)}'
    np.testing.assert_array_equal(plant['u'], [1.0, 2.0, 3.0, 4.0], err_msg='old layout u')
    np.testing.assert_array_equal(plant['u_plus_d'], [3.0, 4.0, 5.0, 6.0],
                                  err_msg='old layout u_plus_d')
    np.testing.assert_array_equal(plant['disturbance'], [2.0] * 4,
                                  err_msg="old layout's d is the disturbance")
    assert np.all(np.isnan(plant['command_t'])), 'an old bag has no command_t: NaN expected'

    new_rows = [row + [row[0]] for row in old_rows]
    write_plant_states(str(tmp_path / 'new'), topics.PLANT_STATE_FIELDS, new_rows)
    plant = load_run(str(tmp_path / 'new')).plant
    np.testing.assert_array_equal(plant['command_t'], [0.0, 1e-3, 2e-3, 3e-3],
                                  err_msg='new layout command_t')

    swapped = ('t', 'y_true', 'y_measured', 'velocity', 'd', 'u', 'u_plus_d')
    write_plant_states(str(tmp_path / 'other'), swapped, old_rows)
    with pytest.raises(BagError, match='do not match'):
        load_run(str(tmp_path / 'other'))


#: The state layouts as bags recorded them before the two ``d`` fields had
#: distinct names: the derivative term (controller) and the disturbance (plant).
CONTROLLER_STATE_FIELDS_D = ('t', 'r', 'y', 'error', 'u_r', 'p', 'i', 'd', 'delta', 'u',
                             'dob_enabled', 'saturated', 'supervisor_fault')
PLANT_STATE_FIELDS_D = ('t', 'y_true', 'y_measured', 'velocity', 'u', 'd', 'u_plus_d',
                        'command_t')


def test_bag_with_the_old_d_fields_reads_with_their_meaning(tmp_path):
    """An old bag's two ``d`` fields load as d_term and disturbance, like a new bag's."""
    result = simulate(paper_experiment('sine_disturbance', 'pid_dob'), steps=600)
    gap = float(np.max(np.abs(result.d_term - result.d)))
    assert gap > 1.0, f'derivative term and disturbance differ by only {gap:.3g} V: no test'
    write_result_bag(result, str(tmp_path / 'old'),
                     fields=(CONTROLLER_STATE_FIELDS_D, PLANT_STATE_FIELDS_D))
    write_result_bag(result, str(tmp_path / 'new'))
    for load in (load_run, load_states):
        old, new = load(str(tmp_path / 'old')), load(str(tmp_path / 'new'))
        for what, series in (('controller', old.controller), ('plant', old.plant)):
            assert 'd' not in series, f'{load.__name__}: {what} state still has a field d'
        np.testing.assert_array_equal(old.controller['d_term'], result.d_term,
                                      err_msg=f"{load.__name__}: the controller's d is "
                                      'not the derivative term')
        np.testing.assert_array_equal(old.plant['disturbance'], result.d,
                                      err_msg=f"{load.__name__}: the plant's d is not "
                                      'the disturbance')
        for what, old_series, new_series in (('controller', old.controller, new.controller),
                                             ('plant', old.plant, new.plant)):
            assert old_series.keys() == new_series.keys(), \
                f'{load.__name__}: {what} fields {sorted(old_series)} != {sorted(new_series)}'
            for name in new_series:
                np.testing.assert_array_equal(old_series[name], new_series[name],
                                              err_msg=f'{load.__name__}: {what} {name}')
    run = report_runs.load(str(tmp_path / 'old'))
    np.testing.assert_array_equal(run.d, result.d,
                                  err_msg="the report's d of an old bag is not the disturbance")
