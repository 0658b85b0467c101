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
Player over real DDS: paced replay with remap and /clock, lockstep replay, bad input.

The player runs as its own process; this test process is the subscriber and,
for ``sync_to_clock``, a small fake lockstep plant that publishes ``/clock``
t_k and waits for the disturbance stamped t_k.
"""

import os
import subprocess
import sys
import time

from dob_servo.bag.writer import BagWriter
from dob_servo.wire import topics
import pytest

DOMAIN = str(150 + os.getpid() % 20)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = DOMAIN

rclpy = pytest.importorskip('rclpy')
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

pytestmark = pytest.mark.ros
QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
DT_NS = 1_000_000
OFFERED = [{'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
            'durability': 'volatile', 'deadline': {'sec': 0, 'nsec': 0},
            'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
            'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
            'avoid_ros_namespace_conventions': False}]


def disturbance(k):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
    msg.effort = [0.5 * k - 3.0]
    return msg


def make_bag(path, n):
    """Write a bag like a recorded run: /clock, /servo/disturbance, /servo/command."""
    with BagWriter(path) as bag:
        clock_id = bag.add_topic(topics.CLOCK, topics.CLOCK_TYPE, OFFERED)
        dist_id = bag.add_topic(topics.DISTURBANCE, topics.JOINT_STATE_TYPE, OFFERED)
        cmd_id = bag.add_topic(topics.COMMAND, topics.JOINT_STATE_TYPE, OFFERED)
        for k in range(n):
            t = 10_000_000_000 + k * DT_NS  # wall-like log times, 1 ms apart
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(k * DT_NS, 1_000_000_000)
            bag.write(clock_id, t, serialize_message(clock))
            bag.write(dist_id, t + 1000, serialize_message(disturbance(k)))
            bag.write(cmd_id, t + 2000, serialize_message(disturbance(-k)))


def start_player(*params):
    env = dict(os.environ, PYTHONUNBUFFERED='1', ROS_DOMAIN_ID=DOMAIN,
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    args = [sys.executable, '-m', 'dob_servo.player_node', '--ros-args']
    for param in params:
        args += ['-p', param]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.fixture(scope='module')
def node():
    rclpy.init(domain_id=int(DOMAIN))
    test_node = rclpy.create_node('player_test')
    yield test_node
    test_node.destroy_node()
    rclpy.shutdown()


def test_paced_replay_with_remap_and_clock(node, tmp_path):
    bag = str(tmp_path / 'rec')
    n = 300
    make_bag(bag, n)
    got, clocks = [], []
    sub = node.create_subscription(JointState, '/replay/disturbance',
                                   lambda m: got.append(m), QOS)
    csub = node.create_subscription(Clock, topics.CLOCK, lambda m: clocks.append(m), QOS)
    proc = start_player(f'bag:={bag}', f'topics:=[{topics.DISTURBANCE}]',
                        f"remap:=['{topics.DISTURBANCE}:=/replay/disturbance']",
                        'rate:=3.0', 'clock:=true', 'wait_for_subscribers:=1')
    start = time.monotonic()
    while proc.poll() is None and time.monotonic() - start < 20:
        rclpy.spin_once(node, timeout_sec=0.01)
    for _ in range(50):
        rclpy.spin_once(node, timeout_sec=0.01)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert len(got) == n, f'received {len(got)} of {n} replayed disturbances'
    assert [m.effort[0] for m in got] == [0.5 * k - 3.0 for k in range(n)]
    assert len(clocks) == n, f'{len(clocks)} /clock messages, expected {n}'
    assert clocks[-1].clock.sec * 10**9 + clocks[-1].clock.nanosec == \
        10_000_000_000 + (n - 1) * DT_NS + 1000, '/clock is not the log time'
    node.destroy_subscription(sub)
    node.destroy_subscription(csub)


@pytest.mark.parametrize('clock_every', [1, 10])
def test_sync_to_clock_feeds_lockstep_loop(node, tmp_path, clock_every):
    """Every step's d arrives; with /clock every 10 steps thanks to sync_lookahead."""
    bag = str(tmp_path / 'rec')
    n = 200
    make_bag(bag, n)
    got = {}
    sub = node.create_subscription(
        JointState, topics.DISTURBANCE,
        lambda m: got.__setitem__(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m),
        QOS)
    clock_pub = node.create_publisher(Clock, topics.CLOCK, QOS)
    proc = start_player(f'bag:={bag}', f'topics:=[{topics.DISTURBANCE}]',
                        'sync_to_clock:=true', 'wait_for_subscribers:=1',
                        f'sync_lookahead:={(clock_every - 1) * DT_NS / 1e9}')
    end = time.monotonic() + 15
    while (clock_pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) \
            and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    applied = []
    for k in range(n):
        if k % clock_every == 0:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(k * DT_NS, 1_000_000_000)
            clock_pub.publish(clock)
        step_end = time.monotonic() + 5
        while k * DT_NS not in got and time.monotonic() < step_end:
            rclpy.spin_once(node, timeout_sec=0.01)
        assert k * DT_NS in got, f'no disturbance for step {k}'
        applied.append(got[k * DT_NS].effort[0])
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert applied == [0.5 * k - 3.0 for k in range(n)], 'replayed d differs from recorded d'
    assert len(got) == n
    node.destroy_subscription(sub)
    node.destroy_publisher(clock_pub)


@pytest.mark.parametrize('case', ['missing', 'not_a_bag', 'unknown_topic', 'bad_remap'])
def test_bad_input_one_line_error(tmp_path, case):
    bag = str(tmp_path / 'rec')
    params = [f'bag:={bag}']
    if case == 'missing':
        expect = 'no such bag'
    elif case == 'not_a_bag':
        os.makedirs(bag)
        with open(os.path.join(bag, 'notes.txt'), 'w') as stream:
            stream.write('hello')
        expect = 'not a bag directory'
    elif case == 'unknown_topic':
        make_bag(bag, 3)
        params.append('topics:=[/servo/nope]')
        expect = 'no topic /servo/nope'
    else:
        make_bag(bag, 3)
        params.append("remap:=['/servo/nope:=/x']")
        expect = 'unknown topic /servo/nope'
    proc = start_player(*params)
    _, err = proc.communicate(timeout=20)
    assert proc.returncode != 0
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and expect in lines[0] and bag in lines[0], err
