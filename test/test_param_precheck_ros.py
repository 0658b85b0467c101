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
runtime.param_precheck in-process: a set over ROS runs its slow check off the executor thread.

A node with one parameter, in its own rclpy Context, spun by the package's
LeanExecutor in a thread; a client in the same executor calls its
``set_parameters`` and ``set_parameters_atomically`` services. The precheck's
work waits for a timer callback of the executor: it can only come if the
executor keeps running while the work runs (a blocked executor times the wait
out). The on-set callback runs after the work, in the executor thread, and its
refusal still reaches the client with its reason.
"""

import threading
import time

from dob_servo.runtime.executor import LeanExecutor
from dob_servo.runtime.param_precheck import precheck_parameter_sets
import pytest
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import DOMAIN

pytestmark = pytest.mark.ros

WAIT_S = 10.0


class Subject:
    """The node under test and the record of where each callback ran."""

    def __init__(self, context):
        self.node = Node('precheck_subject', context=context)
        self.node.declare_parameter('x', 0.0)
        self.events = []
        self.ticked = threading.Event()
        self.node.add_on_set_parameters_callback(self.on_set)
        self.wrapped = precheck_parameter_sets(self.node, self.prepare)
        self.node.create_timer(0.01, self.tick)

    def tick(self):
        self.events.append(('tick', threading.get_ident()))
        self.ticked.set()

    def prepare(self, parameters):
        self.events.append(('prepare', threading.get_ident()))
        self.ticked.clear()

        def work():
            # Only an executor that keeps spinning meanwhile can fire the timer.
            self.events.append(('work', threading.get_ident(), self.ticked.wait(WAIT_S)))
        return work

    def on_set(self, parameters):
        self.events.append(('on_set', threading.get_ident()))
        value = parameters[0].value
        if value < 0:
            return SetParametersResult(successful=False, reason=f'x must be >= 0, got {value}')
        return SetParametersResult(successful=True)


def spin_until(executor, stop):
    """Spin `executor` in this thread until `stop` is set (then nothing waits in it)."""
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)


def call(client, request):
    """Call a service and wait for the reply (the executor thread answers)."""
    assert client.wait_for_service(timeout_sec=WAIT_S), f'{client.srv_name} not available'
    future = client.call_async(request)
    deadline = time.monotonic() + WAIT_S
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.005)
    assert future.done(), f'no reply from {client.srv_name} within {WAIT_S} s'
    return future.result()


@pytest.mark.parametrize('service', ['set_parameters', 'set_parameters_atomically'])
def test_the_check_runs_while_the_executor_serves_and_refusals_keep_their_reason(service):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    executor = LeanExecutor(context=context)
    stop = threading.Event()
    spinner = None
    try:
        subject = Subject(context)
        assert subject.wrapped == 2, f'{subject.wrapped} set services wrapped, expected 2'
        caller = Node('precheck_caller', context=context)
        kind = SetParameters if service == 'set_parameters' else SetParametersAtomically
        client = caller.create_client(kind, f'/precheck_subject/{service}')
        executor.add_node(subject.node)
        executor.add_node(caller)
        spinner = threading.Thread(target=spin_until, args=(executor, stop), daemon=True)
        spinner.start()
        for value, accepted in ((1.5, True), (-2.0, False)):
            subject.events.clear()
            request = kind.Request(parameters=[Parameter('x', value=value).to_parameter_msg()])
            reply = call(client, request)
            result = reply.results[0] if service == 'set_parameters' else reply.result
            assert result.successful == accepted, f'x={value}: {result}'
            if not accepted:
                assert 'x must be >= 0, got -2.0' in result.reason, f'reason {result.reason!r}'
            steps = [e for e in subject.events if e[0] != 'tick']
            names = [e[0] for e in steps]
            assert names == ['prepare', 'work', 'on_set'], f'x={value}: order {names}'
            executor_thread = steps[0][1]
            assert steps[1][1] != executor_thread, 'the work ran in the executor thread'
            assert steps[1][2], 'the executor fired no timer while the work ran (blocked)'
            assert steps[2][1] == executor_thread, 'the on-set callback left the executor thread'
        assert subject.node.get_parameter('x').value == 1.5, 'the refused set changed x'
    finally:
        stop.set()
        if spinner is not None:
            spinner.join(WAIT_S)
        executor.shutdown()
        rclpy.shutdown(context=context)
