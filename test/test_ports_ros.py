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
Ports (``runtime.ports``) and the composed servo's wiring by topic name.

The port tests run in this process on a node of their own rclpy ``Context``.
The wiring test builds the four real nodes in a child process (they use the
default context) and reports, as JSON, which DDS subscriptions each keeps and
which readers each connected output calls; a controller without its
reference port must make ``compose`` raise, naming the port.
"""

import json
import subprocess
import sys

from dob_servo.runtime.executor import take_messages
from dob_servo.runtime.messages import joint_state, SERVO_QOS
from dob_servo.runtime.ports import LocalSubscription, Ports, UnknownPortError
import pytest
import rclpy
from ros_helpers import DOMAIN, node_env
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros


@pytest.fixture
def node():
    """Yield a node of an rclpy context of its own (private domain), shut down after."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    test_node = rclpy.create_node('ports_probe', context=context)
    yield test_node
    test_node.destroy_node()
    rclpy.try_shutdown(context=context)


def subscribed_topics(test_node):
    """Return the topics `test_node` has DDS subscriptions of."""
    return sorted(sub.topic_name for sub in test_node.subscriptions)


def test_serve_locally_replaces_the_dds_subscription_once(node):
    ports = Ports(node)
    local_calls = []
    port = ports.subscribe(JointState, '/probe/in', lambda msg: None, SERVO_QOS,
                           on_local=local_calls.append)
    assert subscribed_topics(node) == ['/probe/in'], f'subscriptions: {subscribed_topics(node)}'
    assert ports.serve_locally('/probe/in') == 1, 'one DDS subscription replaced'
    assert subscribed_topics(node) == [], f'left: {subscribed_topics(node)}'
    assert isinstance(port.subscription, LocalSubscription), f'stand-in: {port.subscription}'
    assert take_messages(port.subscription) == [], 'a local stand-in takes nothing'
    assert port.subscription.get_publisher_count() == 1, 'the publisher in the process'
    assert ports.serve_locally('/probe/in') == 0, 'served locally twice replaces nothing'
    assert local_calls == [port, port], f'on_local calls: {local_calls}'


def test_input_without_subscription_is_served_by_its_hook_alone(node):
    ports = Ports(node)
    local_calls = []
    port = ports.add_input('/probe/in', print, on_local=local_calls.append)
    assert ports.serve_locally('/probe/in') == 0, 'no DDS subscription to replace'
    assert port.subscription is None and local_calls == [port], \
        f'subscription {port.subscription}, on_local calls {local_calls}'


def test_unknown_topic_raises_naming_it_and_the_ports(node):
    ports = Ports(node)
    ports.add_input('/probe/a', print)
    ports.publisher(JointState, '/probe/out', SERVO_QOS)
    for call, kind, known in ((ports.input_port, 'input', '/probe/a'),
                              (ports.output_port, 'output', '/probe/out'),
                              (ports.serve_locally, 'input', '/probe/a')):
        with pytest.raises(UnknownPortError) as raised:
            call('/probe/renamed')
        said = str(raised.value)
        assert f'no {kind} port /probe/renamed' in said and known in said, \
            f'{call.__name__}: {said}'


def test_connected_output_publishes_then_delivers_and_counts_local_readers(node):
    ports = Ports(node)
    output = ports.publisher(JointState, '/probe/out', SERVO_QOS)
    delivered, taken = [], []
    msg = joint_state('servo', 7, effort=[1.5])
    output.publish(msg)
    assert output.get_subscription_count() == 0, 'no reader yet'
    output.connect([taken.append], lambda callbacks, m: delivered.append((callbacks, m)), 2)
    output.publish(msg)
    assert delivered == [((taken.append,), msg)], f'delivered: {delivered}'
    assert output.get_subscription_count() == 2, \
        f'in-process readers counted: {output.get_subscription_count()}'
    assert output.topic_name == '/probe/out', 'the rest is the publisher'


WIRING = """
import json, sys
import rclpy
from dob_servo.nodes.servo import compose, Servo
from dob_servo.runtime.ports import UnknownPortError
from dob_servo.wire.topics import REFERENCE

rclpy.init(args=['--ros-args', '-p', 'mode:=' + sys.argv[1], '-p', 'use_sim_time:=' + sys.argv[2],
                 '-p', 'realtime_priority:=60'])
nodes = [component() for component in Servo.COMPONENTS]
plant, controller, reference, disturbance = nodes
del controller.ports.inputs[REFERENCE]
try:
    compose(*nodes)
    refused = ''
except UnknownPortError as error:
    refused = str(error)
for node in nodes:
    node.destroy_node()
nodes = Servo.create_nodes()
names = {id(node.ports.inputs[topic].take): f'{node.get_name()}:{topic}'
         for node in nodes for topic in node.ports.inputs}
report = {'refused': refused,
          'subscriptions': {node.get_name(): sorted(s.topic_name for s in node.subscriptions)
                            for node in nodes},
          'wired': {f'{node.get_name()}:{topic}': [names[id(take)] for take in out.callbacks]
                    for node in nodes for topic, out in node.ports.outputs.items()},
          'local': {f'{node.get_name()}:{topic}': out.local_subscriptions
                    for node in nodes for topic, out in node.ports.outputs.items()},
          'newest': [f'{node.get_name()}:{topic}' for node in nodes
                     for topic, out in node.ports.outputs.items()
                     if out.post is not None and out.post.__name__ == 'post_newest'],
          'exit_flushed': sorted(p.topic_name for p in nodes[0].exit_publishers),
          'controller_priority': nodes[1].realtime_priority,
          'clock_triggered': [node.get_name() for node in nodes[2:] if node.jump_handle]}
print(json.dumps(report))
for node in nodes:
    node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.parametrize('mode, sim_time', [('lockstep', False), ('lockstep', True),
                                            ('realtime', False)])
def test_compose_wires_the_loop_by_topic_and_refuses_a_missing_port(mode, sim_time):
    """The four wires of the loop, the DDS subscriptions they replace, the exit flush."""
    done = subprocess.run([sys.executable, '-c', WIRING, mode, str(sim_time).lower()],
                          capture_output=True, text=True, timeout=300, env=node_env())
    assert done.returncode == 0, f'child failed ({done.returncode}):\n{done.stderr}'
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report['refused'].startswith('controller has no input port /servo/reference'), \
        f"compose without the controller's reference port: {report['refused']!r}"
    assert report['wired'] == {
        'plant:/joint_states': ['reference:/joint_states', 'disturbance:/joint_states',
                                'controller:/joint_states'],
        'controller:/servo/command': ['plant:/servo/command'],
        'controller:/servo/controller_state': [],
        'reference:/servo/reference': ['controller:/servo/reference'],
        'disturbance:/servo/disturbance': ['plant:/servo/disturbance']}, \
        f"wired: {report['wired']}"
    # Without use_sim_time the sources step on the joint states: 3 DDS readers replaced.
    # With it they step on /clock, and then on the joint states delivered in the process.
    assert report['local'] == {
        'plant:/joint_states': 1 if sim_time else 3, 'controller:/servo/command': 1,
        'controller:/servo/controller_state': 0, 'reference:/servo/reference': 1,
        'disturbance:/servo/disturbance': 1}, f"local readers: {report['local']}"
    for name, topics in report['subscriptions'].items():
        loop_topics = {'/joint_states', '/servo/command', '/servo/reference',
                       '/servo/disturbance'} & set(topics)
        assert not loop_topics, f'{name} still reads {sorted(loop_topics)} over DDS: {topics}'
    assert report['newest'] == (['plant:/joint_states'] if mode == 'realtime' else []), \
        f"outputs handed over as the newest: {report['newest']}"
    assert {'/servo/command', '/servo/controller_state', '/servo/reference',
            '/servo/disturbance', '/joint_states'} <= set(report['exit_flushed']), \
        f"flushed at exit: {report['exit_flushed']}"
    assert report['controller_priority'] == (0 if mode == 'realtime' else 60), \
        f"controller's realtime_priority after compose: {report['controller_priority']}"
    assert report['clock_triggered'] == [], \
        f"sources still stepped by /clock: {report['clock_triggered']}"
