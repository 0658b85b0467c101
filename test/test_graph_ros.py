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
``runtime.graph.SingleWriterGuard`` with real rclpy nodes in one process, over DDS.

A second publisher of a guarded topic stops the node (``NodeExit`` with
``EXIT_CROSS_TALK``) naming the topic and both nodes; a second publisher of a
watched topic is warned about once.
"""

from dob_servo.runtime.graph import SingleWriterGuard
from dob_servo.runtime.node import EXIT_CROSS_TALK, NodeExit
import pytest
import rclpy
from rclpy.node import Node
from ros_helpers import DOMAIN
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros


def assert_stops_naming(guard, parts):
    """Assert the guard's next check stops the node (exit 4) with each of `parts` said."""
    with pytest.raises(NodeExit) as stopped:
        guard.check()
    message = stopped.value.message
    assert stopped.value.code == EXIT_CROSS_TALK, f'exit code {stopped.value.code}'
    for part in parts:
        assert part in message, f'the error does not name {part!r}: {message}'


def test_guard_stops_on_a_second_writer_and_warns_once_on_a_second_command_writer():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    try:
        owner = Node('plant', namespace='/guard_test', context=context)
        owner.create_publisher(JointState, 'joint_states_probe', 10)
        guard = SingleWriterGuard(owner, ('joint_states_probe',), watched=('command_probe',))
        other = Node('intruder', namespace='/elsewhere', context=context)
        commands = [other.create_publisher(JointState, '/guard_test/command_probe', 10)
                    for _ in range(2)]
        guard.check()
        guard.check()
        assert len(guard.warned) == 1, \
            f'two writers of the command topic: {len(guard.warned)} warnings, expected 1'
        other.create_publisher(JointState, '/guard_test/joint_states_probe', 10)
        assert_stops_naming(guard, ('/guard_test/joint_states_probe',
                                    'intruder (namespace /elsewhere',
                                    'besides this node plant (namespace /guard_test)'))
        assert len(commands) == 2
    finally:
        rclpy.shutdown(context=context)


def test_guard_of_a_reader_stops_on_a_second_writer_of_a_shared_topic():
    """A reader's `shared` topic: one writer is the run's, a second one is fatal, named."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    try:
        reader = Node('controller', namespace='/guard_test', context=context)
        plant = Node('plant', namespace='/guard_test', context=context)
        plant.create_publisher(JointState, 'shared_probe', 10)
        guard = SingleWriterGuard(reader, (), shared=('shared_probe',))
        guard.check()  # one writer: the run's plant
        other = Node('plant', namespace='/other_run', context=context)
        other.create_publisher(JointState, '/guard_test/shared_probe', 10)
        assert_stops_naming(guard, ('a second writer of /guard_test/shared_probe',
                                    '(namespace /guard_test', '(namespace /other_run',
                                    'besides plant'))
    finally:
        rclpy.shutdown(context=context)


def test_the_report_pool_counts_the_middlewares_threads():
    """
    With a participant alive, the report's pool sees native threads and does not fork.

    Threading does not list the middleware's threads; a forked worker died in CI.
    """
    import os
    import threading

    from dob_servo.report.cli import _single_threaded
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    try:
        Node('pool_probe', context=context)
        tasks = len(os.listdir('/proc/self/task'))
        assert tasks > threading.active_count(), \
            f'{tasks} OS threads, {threading.active_count()} Python threads: no native ones'
        assert not _single_threaded(), f'{tasks} OS threads taken for one'
    finally:
        rclpy.shutdown(context=context)
