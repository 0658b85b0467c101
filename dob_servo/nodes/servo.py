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
executor thread, which runs the sources and the controller; the command goes
back as one assignment the stepping thread reads at its next deadline. The
stepping thread never runs the controller: no GIL-bound work on its deadline
path but its own.
"""

from collections import deque
import time

from .controller import ControllerNode
from .disturbance import DisturbanceNode
from .plant import PlantNode
from .reference import ReferenceNode
from ..core.errors import ConfigError
from ..runtime.node import run_node

__all__ = ['compose', 'DELIVERY_BATCH', 'IntraProcess', 'IntraProcessPublisher',
           'LocalSubscription', 'main', 'Servo']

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
        self.delivering = False
        self.wake = node.create_guard_condition(self.deliver)

    def post(self, callbacks, msg):
        """Deliver `msg` to each of `callbacks` now, or after the running one."""
        self.queue.append((callbacks, msg))
        if not self.delivering:
            self.deliver()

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
                    return
                callbacks, msg = queue.popleft()
                for callback in callbacks:
                    callback(msg)
            if queue:
                self.wake.trigger()
        finally:
            self.delivering = False


class IntraProcessPublisher:
    """
    A publisher that also hands each message to in-process subscribers directly.

    It stands in for the node's publisher: ``publish`` sends over DDS and
    then delivers; ``get_subscription_count`` counts the in-process
    subscriptions too (as rclcpp's does); the rest is the publisher's.

    Parameters
    ----------
    publisher : rclpy.publisher.Publisher
        The node's DDS publisher.
    post : callable
        ``IntraProcess.post`` or ``post_newest``.
    callbacks : tuple of callable
        The in-process subscribers' callbacks.
    local_subscriptions : int
        How many DDS subscriptions of the topic in the process these replace.

    """

    def __init__(self, publisher, post, callbacks, local_subscriptions):
        self.publisher = publisher
        self.post = post
        self.callbacks = tuple(callbacks)
        self.local_subscriptions = local_subscriptions

    def publish(self, msg):
        """Publish `msg` over DDS, then deliver it in the process."""
        self.publisher.publish(msg)
        self.post(self.callbacks, msg)

    def get_subscription_count(self):
        """Return the DDS subscriptions plus the in-process ones."""
        return self.publisher.get_subscription_count() + self.local_subscriptions

    def __getattr__(self, name):
        return getattr(self.publisher, name)


class LocalSubscription:
    """
    What stands in for a DDS subscription served in the process.

    It has its one publisher (the composed node's) and never a message from
    the middleware: :func:`~dob_servo.runtime.executor.take_messages` takes
    nothing from it.
    """

    raw = True
    msg_type = None

    def __init__(self, topic_name):
        self.topic_name = topic_name
        self.handle = self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def take_message(self, msg_type, raw):
        """Return None: the messages come by direct call."""
        return None

    def get_publisher_count(self):
        """Return 1: the publisher in the process."""
        return 1


def _replace_subscription(node, attribute):
    """Destroy the DDS subscription `node.<attribute>` (if any); return how many (0 or 1)."""
    subscription = getattr(node, attribute)
    if subscription is None:
        return 0
    topic = subscription.topic_name
    node.destroy_subscription(subscription)
    setattr(node, attribute, LocalSubscription(topic))
    return 1


def compose(plant, controller, reference, disturbance):
    """
    Wire the four nodes' control path by direct calls (see the module docstring).

    Called once, after the nodes are built and before the executor has them.
    """
    realtime = plant.mode == 'realtime'
    if controller.realtime != realtime:
        raise ConfigError(
            f"servo: the plant's mode is {plant.mode} and the controller's "
            f"{'realtime' if controller.realtime else 'lockstep'}; set mode once, for both "
            "(-p mode:=... joins /**, or a params file's /** section)")
    intra = IntraProcess(controller)
    sources = (reference, disturbance)
    local_joint_states = _replace_subscription(controller, 'js_sub')
    for source in sources:
        local_joint_states += _replace_subscription(source, 'sub')
        if source.jump_handle is not None:
            # The plant's joint states step the sources; /clock still goes out over DDS.
            source.jump_handle.unregister()
            source.jump_handle = None
    _replace_subscription(controller, 'ref_sub')
    _replace_subscription(plant, 'cmd_sub')
    _replace_subscription(plant, 'dist_sub')
    if realtime:
        stepper = plant.stepper
        stepper.command_sub = plant.cmd_sub
        stepper.disturbance_sub = plant.dist_sub
        # The plant already raised the shared executor thread (above the controller's).
        controller.realtime_priority = 0

        def take_command(msg):
            entry = plant.read_input(msg, 'bad_command')
            if entry is not None:
                stepper.hold_command(entry[0], entry[1], time.monotonic_ns())

        def take_disturbance(msg):
            entry = plant.read_input(msg, 'bad_disturbance')
            if entry is not None:
                stepper.add_disturbance(*entry)
        joint_state_post = intra.post_newest
    else:
        take_command, take_disturbance = plant.on_command, plant.on_disturbance
        joint_state_post = intra.post
    plant.js_pub = IntraProcessPublisher(
        plant.js_pub, joint_state_post,
        [source.on_joint_state for source in sources] + [controller.on_joint_state],
        local_joint_states)
    controller.cmd_pub = IntraProcessPublisher(controller.cmd_pub, intra.post,
                                               [take_command], 1)
    reference.pub = IntraProcessPublisher(reference.pub, intra.post,
                                          [controller.on_reference], 1)
    disturbance.pub = IntraProcessPublisher(disturbance.pub, intra.post, [take_disturbance], 1)
    # The process ends with the plant's run: every node's readers get their last samples.
    plant.exit_publishers += [controller.cmd_pub, controller.state_pub, reference.pub,
                              disturbance.pub]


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
