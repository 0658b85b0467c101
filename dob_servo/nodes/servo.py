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
Composed servo loop: plant, controller, reference and disturbance as four nodes in one process.

As ROS 2 composition runs components in one container, the four nodes keep
their own names (/plant, /controller, /reference, /disturbance), parameters
(params-file sections, parameter services: ``ros2 param set /controller ...``)
and topics: everything is still published over DDS, for the recorder and any
other observer. As rclcpp's intra-process communication does, the messages
between the four skip DDS: the publisher hands each message to the in-process
subscribers directly, and their DDS subscriptions are not created. A ``-p``
rule sets the parameter in every node that declares it (as in a component
container); set one node's value in its params-file section, rename one node
with ``-r NODE:__node:=NAME``.

Lockstep gives the samples of the separate processes (and of ``dob-servo
simulate``), only faster. In realtime the plant's stepping thread only hands
the joint state over (the newest one; one not answered in time is skipped and
counted in the controller's faults as ``skipped_joint_states``) and wakes the
executor thread, which runs the sources and the controller by direct calls;
the command goes back as one assignment the stepping thread reads at its next
deadline. The executor thread sends its DDS copies (set-points, command,
controller state) only after the command is handed over: a DDS send costs
0.1 ms on a slow host with a recorder, four of them per step were most of the
round trip. The stepping thread never runs the controller: no GIL-bound work
on its deadline path but its own.
"""

from collections import deque

from .controller import ControllerNode
from .disturbance import DisturbanceNode
from .plant import PlantNode
from .reference import ReferenceNode
from ..core.errors import ConfigError
from ..runtime.node import run_node
from ..wire.topics import COMMAND, DISTURBANCE, JOINT_STATES, REFERENCE

__all__ = ['compose', 'DELIVERY_BATCH', 'IntraProcess', 'main', 'Servo']

#: In-process deliveries per executor wake-up: a lockstep run yields to the
#: executor between batches, so parameter services and timers are served meanwhile.
DELIVERY_BATCH = 200


class IntraProcess:
    """
    The in-process deliveries of a composed loop, all made in the executor thread.

    A message published in the executor thread is delivered at once, or, while
    a delivery runs, queued behind it (so the lockstep loop runs as a loop, not
    as a recursion). A message published in another thread (the realtime
    plant's stepping thread) replaces any one of its kind still waiting and
    wakes the executor (the realtime controller counts the joint states so
    skipped from the gaps of the stamps it answers, ``skipped_joint_states``).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the guard condition waking the executor.

    """

    def __init__(self, node):
        self.queue = deque()
        self.newest = deque(maxlen=1)  # append and popleft are atomic across threads
        self.later = deque()  # (publisher, msg): DDS sends held until a delivery ends
        self.delivering = False
        self.wake = node.create_guard_condition(self.deliver)

    def post(self, callbacks, msg):
        """Deliver `msg` to each of `callbacks` now, or after the running one."""
        self.queue.append((callbacks, msg))
        if not self.delivering:
            self.deliver()

    @staticmethod
    def post_now(callbacks, msg):
        """Deliver `msg` to each of `callbacks` now (realtime: no reader answers in turn)."""
        for callback in callbacks:
            callback(msg)

    def send_after_delivery(self, publisher, msg):
        """Send `msg` over DDS once the running delivery has ended (now, if none runs)."""
        if self.delivering:
            self.later.append((publisher, msg))
        else:
            publisher.publish(msg)

    def post_newest(self, callbacks, msg):
        """Hand `msg` over from any thread, replacing the one waiting; wake the executor."""
        self.newest.append((callbacks, msg))
        self.wake.trigger()

    def deliver(self):
        """Make up to :data:`DELIVERY_BATCH` deliveries; wake the executor for the rest."""
        if self.delivering:
            return
        self.delivering = True
        try:
            queue = self.queue
            try:
                queue.append(self.newest.popleft())
            except IndexError:
                pass
            for _ in range(DELIVERY_BATCH):
                if not queue:
                    break
                callbacks, msg = queue.popleft()
                for callback in callbacks:
                    callback(msg)
            if queue:
                self.wake.trigger()
        finally:
            self.delivering = False
        later = self.later
        while later:
            publisher, msg = later.popleft()
            publisher.publish(msg)


def _wire(intra, publisher, topic, readers, realtime):
    """
    Deliver `publisher`'s `topic` to each of `readers` by direct call, not over DDS.

    The readers' DDS subscriptions of the topic are destroyed; the messages
    still go out over DDS for any other reader. A node without a port of
    the topic raises ``UnknownPortError``.
    """
    output = publisher.ports.output_port(topic)
    takes = [reader.ports.input_port(topic).take for reader in readers]
    replaced = sum(reader.ports.serve_locally(topic) for reader in readers)
    if output.from_other_thread:
        # It waits as the newest one for the executor, which is woken before the DDS send.
        output.connect(takes, intra.post_newest, replaced, local_first=True)
    elif realtime:
        output.connect(takes, intra.post_now, replaced, local_first=True)
    else:
        output.connect(takes, intra.post, replaced)


def compose(plant, controller, reference, disturbance):
    """
    Wire the four nodes' control path by direct calls (see the module docstring).

    Called once, after the nodes are built and before the executor has them.
    The nodes are wired by topic name through their ports
    (:mod:`dob_servo.runtime.ports`).
    """
    realtime = plant.mode == 'realtime'
    if controller.realtime != realtime:
        raise ConfigError(
            f"servo: the plant's mode is {plant.mode} and the controller's "
            f"{'realtime' if controller.realtime else 'lockstep'}; set mode once, for both "
            "(-p mode:=... joins /**, or a params file's /** section)")
    if controller.command_interface != ('float64_multi_array' if plant.array_commands
                                        else 'joint_state'):
        raise ConfigError(
            f"servo: the controller's command_interface is {controller.command_interface} and "
            "the plant's another; set command_interface once, in /**")
    intra = IntraProcess(controller)
    # A joint state reaches the sources before the controller: the set-points they
    # publish for it reach the controller ahead of the joint state they answer
    # (realtime) or are queued ahead of the command that answers it (lockstep).
    _wire(intra, plant, JOINT_STATES, (reference, disturbance, controller), realtime)
    _wire(intra, controller, COMMAND, (plant,), realtime)
    _wire(intra, reference, REFERENCE, (controller,), realtime)
    _wire(intra, disturbance, DISTURBANCE, (plant,), realtime)
    if realtime:
        for node in (controller, reference, disturbance):
            for output in node.ports.outputs.values():
                output.send_through(intra.send_after_delivery)
        # The plant already raised the shared executor thread (above the controller's).
        controller.leave_thread_scheduling()
    # The run starts once every node's output has its observers (the recorder:
    # wait_for_output_subscribers), and ends once their readers have the last samples.
    for node in (controller, reference, disturbance):
        plant.wait_for_observers_of(node.ports.outputs)
        plant.flush_at_exit(list(node.ports.outputs.values()))


class Servo:
    """The composition: plant, controller, reference, disturbance (``create_nodes``)."""

    NODE_NAME = 'servo'
    COMPONENTS = (PlantNode, ControllerNode, ReferenceNode, DisturbanceNode)

    @classmethod
    def create_nodes(cls):
        """Create the four nodes and compose them; return them, the plant first."""
        nodes = []
        try:
            for component in cls.COMPONENTS:
                nodes.append(component())
            names = [node.get_fully_qualified_name() for node in nodes]
            if len(set(names)) < len(names):
                raise ConfigError(
                    f'servo runs four nodes, and they must have four names, got {names} '
                    '(rename one with -r NODE:__node:=NAME, not all with -r __node:=NAME)')
            compose(*nodes)
        except BaseException:
            for node in nodes:
                node.destroy_node()
            raise
        return nodes


def main(args=None):
    """Run the composed servo loop."""
    return run_node(Servo, args)


if __name__ == '__main__':
    raise SystemExit(main())
