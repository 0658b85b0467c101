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
Recorder over real DDS: exact message counts, signals, kill + recover, readers agree.

The recorder runs as its own process (``python -m dob_servo.nodes.recorder``);
this test process publishes with rclpy on a private domain.
"""

import os
import re
import shutil
import signal
import subprocess
import sys
import time

from dob_servo.bag import reader as bag_reader
from dob_servo.bag.recover import main as recover_main
from dob_servo.bag.recover import scan_mcap
from dob_servo.bag.series import load_run
from dob_servo.wire import topics
from mcap.reader import make_reader
import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

rclpy = pytest.importorskip('rclpy')
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from ros_helpers import DOMAIN, node_env, PATIENCE  # noqa: E402, I100

pytestmark = pytest.mark.ros
#: Reliable and volatile (the recorder must adapt its transient-local first request), with
#: the keep-last depth of the servo nodes' publishers (runtime.messages.SERVO_QOS): at 1 kHz a
#: depth of 10 overwrote samples the recorder had not acknowledged within 10 ms.
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


_STARTED = []


def start_recorder(output, *params, ready_file=None):
    """
    Start the recorder; with `ready_file`, return once it exists.

    The recorder writes `ready_file` from its executor once its publishers are
    matched (``ready_publishers``, 0 by default), i.e. after its SIGINT/SIGTERM
    handlers are installed: a signal sent before that would kill it unfinalised.
    """
    args = [sys.executable, '-m', 'dob_servo.nodes.recorder', '--ros-args',
            '-p', f'output:={output}']
    if ready_file is not None:
        args += ['-p', f'ready_file:={ready_file}']
    for param in params:
        args += ['-p', param]
    proc = subprocess.Popen(args, env=node_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _STARTED.append(proc)
    if ready_file is not None:
        end = time.monotonic() + PATIENCE
        while not os.path.exists(ready_file):
            assert proc.poll() is None, f'recorder exited early: {proc.communicate()}'
            assert time.monotonic() < end, f'recorder not ready within {PATIENCE} s'
            time.sleep(0.02)
    return proc


@pytest.fixture(autouse=True)
def _no_recorder_left_behind():
    """Kill, by PID, any recorder a test started and left running (e.g. after a failure)."""
    yield
    while _STARTED:
        proc = _STARTED.pop()
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)


@pytest.fixture(scope='module')
def node():
    rclpy.init(domain_id=int(DOMAIN))
    test_node = rclpy.create_node('bag_test_publisher')
    yield test_node
    test_node.destroy_node()
    rclpy.shutdown()


def wait_subscribed(node, publishers, proc, timeout=PATIENCE):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(p.get_subscription_count() > 0 for p in publishers):
            return
        assert proc.poll() is None, f'recorder exited early: {proc.communicate()}'
        rclpy.spin_once(node, timeout_sec=0.05)
    raise AssertionError(f'recorder did not subscribe within {timeout} s')


def joint_state(k, dt_ns=1_000_000):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * dt_ns, 1_000_000_000)
    msg.name = ['axis']
    msg.position = [0.001 * k]
    msg.velocity = [float(k)]
    msg.effort = [float(-k)]
    return msg


def state(k, fields):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=','.join(fields), size=len(fields),
                                          stride=len(fields))]
    msg.data = [k * 1e-3] + [float(k + i) for i in range(1, len(fields))]
    return msg


def make_publishers(node):
    """Create a publisher for every servo topic except /servo/reference."""
    pubs = {
        topics.CLOCK: node.create_publisher(Clock, topics.CLOCK, QOS),
        topics.JOINT_STATES: node.create_publisher(JointState, topics.JOINT_STATES, QOS),
        topics.COMMAND: node.create_publisher(JointState, topics.COMMAND, QOS),
        topics.DISTURBANCE: node.create_publisher(JointState, topics.DISTURBANCE, QOS),
        topics.CONTROLLER_STATE: node.create_publisher(
            Float64MultiArray, topics.CONTROLLER_STATE, QOS),
        topics.PLANT_STATE: node.create_publisher(
            Float64MultiArray, topics.PLANT_STATE, QOS),
    }
    return pubs


def run_steps(pubs, n, rate_hz=1000.0):
    """Publish n steps on every topic at rate_hz (realtime), like a 1 kHz run."""
    start = time.monotonic()
    for k in range(n):
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(k * 1_000_000, 1_000_000_000)
        pubs[topics.CLOCK].publish(clock)
        pubs[topics.JOINT_STATES].publish(joint_state(k))
        pubs[topics.DISTURBANCE].publish(joint_state(k))
        pubs[topics.COMMAND].publish(joint_state(k))
        pubs[topics.CONTROLLER_STATE].publish(state(k, topics.CONTROLLER_STATE_FIELDS))
        pubs[topics.PLANT_STATE].publish(state(k, topics.PLANT_STATE_FIELDS))
        delay = start + (k + 1) / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    for pub in pubs.values():
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=PATIENCE)), \
            f'{pub.topic_name}: not all messages acknowledged by the recorder'


def stop(proc, signum=signal.SIGINT, timeout=PATIENCE):
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def check_rosbags(bag_dir, expected):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    values = {}
    with Reader(bag_dir) as rdr:
        for conn, _, raw in rdr.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.msgtype == 'sensor_msgs/msg/JointState':
                values.setdefault(conn.topic, []).append(msg.velocity[0])
        types = {c.topic: c.msgtype for c in rdr.connections}
    for topic, count in expected.items():
        assert counts.get(topic, 0) == count, f'rosbags: {topic} has {counts.get(topic)} ' \
            f'messages, expected {count}'
        assert types[topic] == topics.SERVO_TOPICS[topic], \
            f'rosbags: {topic} has type {types[topic]}'
    for topic, seq in values.items():
        assert seq == [float(k) for k in range(len(seq))], \
            f'rosbags: {topic} values out of order or missing'


def check_mcap(bag_dir, expected):
    mcap_path = bag_reader.resolve_bag(bag_dir)[1][0]
    with open(mcap_path, 'rb') as stream:
        rdr = make_reader(stream)
        summary = rdr.get_summary()
        assert rdr.get_header().profile == 'ros2', 'the MCAP profile is not ros2'
        by_topic = {c.topic: c for c in summary.channels.values()}
        for topic, count in expected.items():
            channel = by_topic[topic]
            assert summary.statistics.channel_message_counts[channel.id] == count, topic
            assert channel.message_encoding == 'cdr', f'{topic}: {channel.message_encoding}'
            assert channel.metadata['topic_type_hash'].startswith('RIHS01_'), topic
            assert 'reliability: reliable' in channel.metadata['offered_qos_profiles'], topic
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == 'ros2msg' and schema.name == topics.SERVO_TOPICS[topic], \
                f'{topic}: schema {schema.name} ({schema.encoding})'
        assert summary.chunk_indexes, 'no chunk index'
        names = [m.name for m in rdr.iter_metadata()]
        assert 'rosbag2' in names, f'no rosbag2 metadata record: {names}'
        last = -1
        n = 0
        for _, _, message in rdr.iter_messages(log_time_order=False):
            assert message.log_time >= last, 'log time decreased in file order'
            last = message.log_time
            n += 1
        assert n == sum(expected.values()), \
            f'{n} messages in file order, expected {sum(expected.values())}'


@pytest.mark.slow
def test_records_every_message_at_1khz_and_sigint_finalises(node, tmp_path):
    bag = str(tmp_path / 'run')
    n = 1500
    proc = start_recorder(bag, 'compression:=zstd')
    pubs = make_publishers(node)
    wait_subscribed(node, list(pubs.values()), proc)
    run_steps(pubs, n)
    code, _, err = stop(proc)
    assert code == 0, f'recorder exit {code}: {err}'
    assert 'Traceback' not in err, err
    expected = {topic: n for topic in pubs}
    check_rosbags(bag, expected)
    check_mcap(bag, expected)
    info = bag_reader.read_metadata(bag)
    assert info['version'] == 9 and info['message_count'] == 6 * n, \
        f"metadata.yaml: version {info['version']}, {info['message_count']} messages"
    entries = {e['topic_metadata']['name']: e for e in info['topics_with_message_count']}
    assert entries[topics.CLOCK]['message_count'] == n, 'metadata.yaml: /clock count'
    offered = entries[topics.COMMAND]['topic_metadata']['offered_qos_profiles']
    assert offered and offered[0]['reliability'] == 'reliable', offered
    run = load_run(bag)
    assert run.controller['t'].shape == (n,)
    assert run.controller['r'][5] == 6.0, 'controller_state values decoded wrongly'
    assert run.joint_states['velocity'][-1] == n - 1, 'the last joint state is not step n - 1'
    assert run.disturbance['t'][10] == pytest.approx(0.010), 'disturbance stamps decoded wrongly'
    assert run.topics[topics.PLANT_STATE] == n, \
        f'{run.topics[topics.PLANT_STATE]} plant states, expected {n}'
    for t in pubs.values():
        node.destroy_publisher(t)


@pytest.mark.slow
def test_messages_the_middleware_lost_fail_the_recording(node, tmp_path):
    """
    A publisher that overwrites what the recorder has not yet received: counted, exit 1.

    A keep-last 1 writer bursting 16-kB states drops samples before the recorder's
    reader got them (the reliable stream then carries a gap; 11246 of 20000 here).
    The middleware reports them (``message_lost``); the recorder warns, finalises the
    bag without them, names the count and exits 1, and recorded + lost = sent.
    """
    bag = str(tmp_path / 'run')
    sent = 20000
    proc = start_recorder(bag)
    shallow = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64MultiArray, topics.PLANT_STATE, shallow)
    try:
        wait_subscribed(node, [pub], proc)
        msg = Float64MultiArray()
        msg.data = [0.0] * 2000
        for k in range(sent):
            msg.data[0] = float(k)
            pub.publish(msg)
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=PATIENCE))
        code, _, err = stop(proc)
    finally:
        node.destroy_publisher(pub)
    found = re.search(r'the middleware lost (\d+) messages', err)
    assert found, f'no lost-message error from the recorder (exit {code}):\n{err}'
    lost = int(found.group(1))
    assert code == 1 and 'Traceback' not in err, f'recorder exit {code}, expected 1:\n{err}'
    assert 'messages lost before the recorder got them' in err, f'no warning at the loss:\n{err}'
    recorded = bag_reader.read_metadata(bag)['message_count']
    assert lost > 0 and recorded + lost == sent, \
        f'{recorded} recorded + {lost} reported lost, {sent} sent'


@pytest.mark.slow
@pytest.mark.stress
def test_sigkill_then_recover_lz4(node, tmp_path):
    bag = str(tmp_path / 'killed')
    n = 600
    proc = start_recorder(bag, 'compression:=lz4', 'chunk_size:=4096')
    pubs = make_publishers(node)
    wait_subscribed(node, list(pubs.values()), proc)
    run_steps(pubs, n, rate_hz=4000.0)
    # Every message is acknowledged (in the recorder's queues); kill once its disk
    # thread has written more than half of them in whole chunks.
    mcap_path = os.path.join(bag, 'killed_0.mcap')
    end = time.monotonic() + PATIENCE
    while (written := len(scan_mcap(mcap_path).messages)) <= 0.5 * 6 * n:
        assert proc.poll() is None, f'recorder exited early: {proc.communicate()}'
        assert time.monotonic() < end, \
            f'the recorder wrote {written} of {6 * n} messages within {PATIENCE} s'
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=PATIENCE)
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml')), \
        'a SIGKILLed recorder cannot have written metadata.yaml'
    with pytest.raises(bag_reader.BagError, match='truncated'):
        bag_reader.BagReader(bag).open()
    with open(mcap_path, 'rb') as stream:
        killed = stream.read()
    assert recover_main([bag]) == 0, 'recover failed on the killed bag'
    with open(mcap_path, 'rb') as stream:
        assert stream.read() == killed, 'recover changed the killed bag'
    bag, mcap_path = bag + '.recovered', os.path.join(bag + '.recovered', 'killed_0.mcap')
    info = bag_reader.read_metadata(bag)
    total = info['message_count']
    assert total > 0.5 * 6 * n, f'only {total} messages recovered'
    assert total >= written, f'{total} messages recovered, {written} were on disk before the kill'
    from rosbags.rosbag2 import Reader
    with Reader(bag) as rdr:
        assert rdr.message_count == total, f'rosbags reads {rdr.message_count} of {total}'
        assert {c.topic for c in rdr.connections} >= {topics.CLOCK, topics.COMMAND}
    with open(mcap_path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary.statistics.message_count == total, 'MCAP statistics differ from metadata'
    assert all(c.compression == 'lz4' for c in summary.chunk_indexes), 'a chunk is not lz4'
    for t in pubs.values():
        node.destroy_publisher(t)


def test_sigterm_exit_zero_and_refuses_overwrite(tmp_path):
    bag = str(tmp_path / 'term')
    proc = start_recorder(bag, ready_file=tmp_path / 'term.ready')
    code, _, err = stop(proc, signal.SIGTERM)
    assert code == 0, err
    assert os.path.isfile(os.path.join(bag, 'metadata.yaml')), 'SIGTERM left no metadata.yaml'
    proc = start_recorder(bag)
    out, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 2, (
        f'exit code {proc.returncode} for an existing bag, expected 2: {err}')
    assert 'already exists' in err and bag in err, err
    assert 'Traceback' not in err, err
    proc = start_recorder(bag, 'overwrite:=true', ready_file=tmp_path / 'overwrite.ready')
    code, _, err = stop(proc)
    assert code == 0, err


def test_user_directory_refused_then_overwrite_keeps_user_files(tmp_path):
    bag = tmp_path / 'thesis'
    (bag / 'sub').mkdir(parents=True)
    (bag / 'thesis.txt').write_bytes(b'chapter 1\n')
    (bag / 'sub' / 'data.csv').write_bytes(b't,y\n')
    user = {'thesis.txt': b'chapter 1\n', 'sub/data.csv': b't,y\n'}
    proc = start_recorder(f'{bag}/')
    _, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 2, f'exit code {proc.returncode} for a user directory: {err}'
    assert str(bag) in err and 'overwrite:=true' in err and 'Traceback' not in err, err
    assert sorted(os.listdir(bag)) == ['sub', 'thesis.txt'], 'a refused recorder wrote files'
    proc = start_recorder(f'{bag}/', 'overwrite:=true', ready_file=tmp_path / 'user.ready')
    code, _, err = stop(proc, signal.SIGTERM)
    assert code == 0, err
    assert sorted(os.listdir(bag)) == ['metadata.yaml', 'sub', 'thesis.txt', 'thesis_0.mcap'], \
        f'unexpected files after overwrite:=true: {sorted(os.listdir(bag))}'
    for name, data in user.items():
        assert (bag / name).read_bytes() == data, f'overwrite:=true changed {name}'


def test_bad_parameters_one_line_error(tmp_path):
    proc = start_recorder(str(tmp_path / 'x'), 'compression:=brotli')
    _, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 2, f'exit code {proc.returncode} for a user error, expected 2'
    assert 'unknown compression' in err and 'Traceback' not in err, err
    assert not os.path.exists(tmp_path / 'x'), 'a refused recorder created its bag'


@pytest.mark.skipif(shutil.which('mcap') is None, reason='mcap CLI not installed')
def test_mcap_doctor(tmp_path):
    bag = str(tmp_path / 'doc')
    proc = start_recorder(bag, ready_file=tmp_path / 'doc.ready')
    code, _, err = stop(proc)
    assert code == 0, err
    result = subprocess.run(['mcap', 'doctor', os.path.join(bag, 'doc_0.mcap')],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
