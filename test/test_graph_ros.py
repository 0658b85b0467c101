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
watched topic is warned about once. ``SilentWriterCheck`` says once that a
topic's writer sent nothing.
"""

import contextlib
from types import SimpleNamespace

from dob_servo.runtime.graph import SilentWriterCheck, SingleWriterGuard, UNKNOWN_NODE
from dob_servo.runtime.node import EXIT_CROSS_TALK, NodeExit
import pytest
import rclpy
from rclpy.node import Node
from ros_helpers import DOMAIN
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros


@contextlib.contextmanager
def node_factory():
    """Yield ``make(name, namespace)``, making nodes on a fresh rclpy context shut down after."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    try:
        yield lambda name, namespace: Node(name, namespace=namespace, context=context)
    finally:
        rclpy.shutdown(context=context)


def assert_stops_naming(guard, parts):
    """Assert the guard's next check stops the node (exit 4) with each of `parts` said."""
    with pytest.raises(NodeExit) as stopped:
        guard.check()
    message = stopped.value.message
    assert stopped.value.code == EXIT_CROSS_TALK, f'exit code {stopped.value.code}'
    for part in parts:
        assert part in message, f'the error does not name {part!r}: {message}'


def test_guard_stops_on_a_second_writer_and_warns_once_on_a_second_command_writer():
    with node_factory() as make:
        owner = make('plant', '/guard_test')
        owner.create_publisher(JointState, 'joint_states_probe', 10)
        guard = SingleWriterGuard(owner, ('joint_states_probe',), watched=('command_probe',))
        other = make('intruder', '/elsewhere')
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


def test_guard_of_a_reader_stops_on_a_second_writer_of_a_shared_topic():
    """A reader's `shared` topic: one writer is the run's, a second one is fatal, named."""
    with node_factory() as make:
        reader = make('controller', '/guard_test')
        plant = make('plant', '/guard_test')
        plant.create_publisher(JointState, 'shared_probe', 10)
        guard = SingleWriterGuard(reader, (), shared=('shared_probe',))
        guard.check()  # one writer: the run's plant
        other = make('plant', '/other_run')
        other.create_publisher(JointState, '/guard_test/shared_probe', 10)
        assert_stops_naming(guard, ('a second writer of /guard_test/shared_probe',
                                    '(namespace /guard_test', '(namespace /other_run',
                                    'besides plant'))


def test_guard_of_a_reader_waits_for_the_name_of_the_first_writer(monkeypatch):
    """
    A shared topic's writers are named, the first one too, before the guard stops.

    Discovery may list a writer before its node's name; CI's controller stopped naming
    the first one ``_NODE_NAME_UNKNOWN_``. The graph's answers are given here, since
    discovery cannot be made to leave a name out on demand.
    """
    def writer(name, namespace, gid):
        return SimpleNamespace(node_name=name, node_namespace=namespace,
                               endpoint_gid=bytes([gid]) * 16)
    second = writer('plant', '/other_run', 2)
    answers = iter([[writer(UNKNOWN_NODE, '_NODE_NAMESPACE_UNKNOWN_', 1), second],
                    [writer('plant', '/name_test', 1), second]])
    with node_factory() as make:
        reader = make('controller', '/name_test')
        guard = SingleWriterGuard(reader, (), shared=('first_writer_probe',))
        monkeypatch.setattr(reader, 'get_publishers_info_by_topic', lambda topic: next(answers))
        guard.check()  # the first writer nameless: wait for its name
        assert_stops_naming(guard, ('a second writer of /name_test/first_writer_probe',
                                    'besides plant (namespace /name_test',
                                    'plant (namespace /other_run'))


def test_a_matched_writer_that_sends_nothing_is_said_once(capfd):
    """A topic with a writer and no sample: one error naming the writer and the way out."""
    with node_factory() as make:
        reader = make('controller', '/silent_test')
        writer = make('plant', '/silent_test')
        writer.create_publisher(JointState, 'silent_probe', 10)
        silent = SilentWriterCheck(reader, 'silent_probe', after=0.0)
        nobody = SilentWriterCheck(reader, 'nobody_probe', after=0.0)
        for _ in range(3):
            silent.check()  # the first look starts the silence
            nobody.check()
        said = capfd.readouterr().err
        assert said.count('no sample on /silent_test/silent_probe') == 1, \
            f'expected one error about the silent writer:\n{said}'
        for part in ('plant (namespace /silent_test', 'FASTDDS_BUILTIN_TRANSPORTS=UDPv4'):
            assert part in said, f'the error does not name {part!r}:\n{said}'
        assert 'nobody_probe' not in said, f'a topic without writers was reported:\n{said}'
        silent.received()
        assert silent.timer is None, 'the check goes on after the first sample'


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
