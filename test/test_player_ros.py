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
Player over real DDS: paced replay with remap and /clock, lockstep replay, start_paused, bad input.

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

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

rclpy = pytest.importorskip('rclpy')
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from ros_helpers import DOMAIN, node_env, PATIENCE  # noqa: E402, I100

pytestmark = pytest.mark.ros
#: Deeper than any replay here: a keep-last reader that the test's executor drains
#: more slowly than the player publishes (a loaded host) must not overwrite samples.
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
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
    env = node_env()
    args = [sys.executable, '-m', 'dob_servo.nodes.player', '--ros-args']
    for param in params:
        args += ['-p', param]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.fixture(scope='module')
def node():
    rclpy.init(domain_id=DOMAIN)
    test_node = rclpy.create_node('player_test')
    yield test_node
    test_node.destroy_node()
    rclpy.shutdown()


@pytest.mark.slow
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
                        'rate:=3.0', 'clock:=true', 'wait_for_subscribers:=1',
                        'start_paused:=true')
    # Its publishers seeing our subscriptions (wait_for_subscribers) is not enough: our
    # readers may match them later (discovery is not symmetric; up to seconds beside CPU
    # hogs), and a volatile reader loses what came before (44 of 300 once). So, as a
    # user who needs every message: started paused, and started once our readers match.
    spin_until(node, lambda: sub.get_publisher_count() > 0 and csub.get_publisher_count() > 0,
               PATIENCE, "the player's publishers to match our readers", proc)
    client = AsyncParameterClient(node, 'player')
    assert client.wait_for_services(timeout_sec=PATIENCE), 'no /player parameter services'
    results = call(node, client.set_parameters([Parameter('start_paused', value=False)]),
                   'set_parameters start_paused:=false').results
    assert results[0].successful, f'start_paused refused: {results[0].reason}'
    # It exits once every sample is acknowledged, i.e. in our reader queues: take them all.
    end = time.monotonic() + PATIENCE
    while (proc.poll() is None or len(got) < n or len(clocks) < n) \
            and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    _, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 0, err
    assert len(got) == n, f'received {len(got)} of {n} replayed disturbances'
    assert [m.effort[0] for m in got] == [0.5 * k - 3.0 for k in range(n)], \
        'replayed disturbances differ from the recorded ones or come out of order'
    assert len(clocks) == n, f'{len(clocks)} /clock messages, expected {n}'
    assert clocks[-1].clock.sec * 10**9 + clocks[-1].clock.nanosec == \
        10_000_000_000 + (n - 1) * DT_NS + 1000, '/clock is not the log time'
    node.destroy_subscription(sub)
    node.destroy_subscription(csub)


@pytest.mark.slow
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
    end = time.monotonic() + PATIENCE
    while (clock_pub.get_subscription_count() == 0 or sub.get_publisher_count() == 0) \
            and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    assert clock_pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0, \
        f'the player did not match our /clock and disturbance topics within {PATIENCE} s'
    applied = []
    for k in range(n):
        if k % clock_every == 0:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(k * DT_NS, 1_000_000_000)
            clock_pub.publish(clock)
        step_end = time.monotonic() + PATIENCE
        while k * DT_NS not in got and time.monotonic() < step_end:
            rclpy.spin_once(node, timeout_sec=0.01)
        assert k * DT_NS in got, f'no disturbance for step {k}'
        applied.append(got[k * DT_NS].effort[0])
    _, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 0, err
    assert applied == [0.5 * k - 3.0 for k in range(n)], 'replayed d differs from recorded d'
    assert len(got) == n, f'{len(got)} distinct disturbance stamps, expected {n}'
    node.destroy_subscription(sub)
    node.destroy_publisher(clock_pub)


def spin_until(node, predicate, timeout, what, proc):
    """Spin `node` until `predicate()`; fail with `what` if the player exits or time runs out."""
    end = time.monotonic() + timeout
    while not predicate():
        assert proc.poll() is None, f'player exited ({proc.returncode}) before {what}: ' \
            + proc.communicate()[1]
        assert time.monotonic() < end, f'timed out after {timeout} s waiting for {what}'
        rclpy.spin_once(node, timeout_sec=0.01)


def call(node, future, what):
    """Spin `node` until the service call `future` is answered; return its result."""
    rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
    assert future.done(), f'{what}: no answer within 10 s'
    return future.result()


@pytest.mark.slow
def test_start_paused_then_started_at_runtime(node, tmp_path):
    """A player started paused sends nothing until start_paused is set false at run time."""
    bag = str(tmp_path / 'rec')
    n = 50
    make_bag(bag, n)
    got = []
    sub = node.create_subscription(JointState, topics.DISTURBANCE, got.append, QOS)
    proc = start_player(f'bag:={bag}', f'topics:=[{topics.DISTURBANCE}]',
                        'start_paused:=true')
    try:
        spin_until(node, lambda: sub.get_publisher_count() > 0, 20,
                   "the player's publisher to match", proc)
        client = AsyncParameterClient(node, 'player')
        assert client.wait_for_services(timeout_sec=10.0), 'no /player parameter services'
        described = call(node, client.describe_parameters(['start_paused', 'bag']),
                         'describe_parameters').descriptors
        assert [d.read_only for d in described] == [False, True], \
            f'read_only of start_paused, bag: {[d.read_only for d in described]}'
        # Matched and serving its parameters: a second of spinning must bring nothing.
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
        assert got == [], f'a paused player published {len(got)} messages'
        results = call(node, client.set_parameters([Parameter('start_paused', value=False)]),
                       'set_parameters start_paused:=false').results
        assert results[0].successful, f'start_paused refused: {results[0].reason}'
        spin_until(node, lambda: len(got) == n, 20, f'{n} messages after the start', proc)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert [m.effort[0] for m in got] == [0.5 * k - 3.0 for k in range(n)], \
            'played disturbances differ from the bag'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        node.destroy_subscription(sub)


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
    _, err = proc.communicate(timeout=PATIENCE)
    assert proc.returncode == 2, f'exit code {proc.returncode} for a user error, expected 2'
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and expect in lines[0] and bag in lines[0], err
