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
A node's ports: its inputs and outputs keyed by topic name, to wire nodes in one process.

A node registers each topic it reads with the callable that takes one message
of it (an :class:`InputPort`), and each topic it publishes with its publisher
(an :class:`OutputPort`, which the node publishes through). Over DDS nothing
changes. The composed ``servo`` (:func:`dob_servo.nodes.servo.compose`) wires
its nodes through the ports alone: :meth:`Ports.serve_locally` ends a node's
DDS reading of a topic (its messages then come by direct call), and
:meth:`OutputPort.connect` makes a publisher hand each message to the readers'
callables too. A topic a node has no port for raises :class:`UnknownPortError`.
"""

from ..wire.topics import relative

__all__ = ['InputPort', 'LocalSubscription', 'OutputPort', 'Ports', 'UnknownPortError']


class UnknownPortError(LookupError):
    """A node has no port for the topic asked for."""


class LocalSubscription:
    """
    What stands in for a DDS subscription served in the process.

    It has its one publisher (the composed node's) and never a message from
    the middleware: :func:`~dob_servo.runtime.executor.take_messages` takes
    nothing from it.

    Parameters
    ----------
    topic_name : str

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


class InputPort:
    """
    One topic a node reads.

    Parameters
    ----------
    topic : str
    take : callable
        ``take(msg)``: what a message delivered in the process is given to.
    subscription : rclpy.subscription.Subscription or None
        The node's DDS subscription of the topic, if it has one.
    on_local : callable, optional
        ``on_local(port)``, called once the topic is served in the process
        (the node points its own readers at the stand-in subscription).

    Attributes
    ----------
    subscription : Subscription, LocalSubscription or None
        What the node reads the topic from (a :class:`LocalSubscription` once served locally).

    """

    def __init__(self, topic, take, subscription=None, on_local=None):
        self.topic = topic
        self.take = take
        self.subscription = subscription
        self.on_local = on_local


class OutputPort:
    """
    A node's publisher of one topic; once connected, it also delivers in the process.

    It stands in for the publisher: ``publish`` sends over DDS and then hands
    the message to the connected readers; ``get_subscription_count`` counts
    the in-process readers too (as rclcpp's does); the rest is the publisher's.

    Parameters
    ----------
    publisher : rclpy.publisher.Publisher
    from_other_thread : bool
        The node publishes it from a thread of its own, not the executor's
        (the realtime plant's stepping thread).

    """

    def __init__(self, publisher, from_other_thread=False):
        self.publisher = publisher
        self.from_other_thread = from_other_thread
        self.callbacks = ()
        self.post = None
        self.local_subscriptions = 0
        self.local_first = False
        self.send = publisher.publish

    def connect(self, callbacks, post, local_subscriptions, local_first=False):
        """
        Deliver each message published from now on to `callbacks` too.

        Parameters
        ----------
        callbacks : sequence of callable
            The in-process readers' ``take(msg)``.
        post : callable
            ``post(callbacks, msg)``: how a message is delivered (the composed
            servo's ``IntraProcess.post``, ``post_now`` or ``post_newest``).
        local_subscriptions : int
            How many DDS subscriptions of the topic in the process these replace.
        local_first : bool
            Deliver in the process before sending over DDS (the realtime loop:
            the in-process readers are the control path, DDS readers observe).

        """
        self.callbacks = tuple(callbacks)
        self.post = post
        self.local_subscriptions = local_subscriptions
        self.local_first = local_first

    def send_through(self, send):
        """Send over DDS with ``send(publisher, msg)`` from now on (the composed servo's)."""
        publisher = self.publisher
        self.send = lambda msg: send(publisher, msg)

    def publish(self, msg):
        """Send `msg` over DDS and deliver it in the process (if connected)."""
        if self.post is None:
            self.send(msg)
        elif self.local_first:
            self.post(self.callbacks, msg)
            self.send(msg)
        else:
            self.send(msg)
            self.post(self.callbacks, msg)

    def get_subscription_count(self):
        """Return the DDS subscriptions plus the in-process ones."""
        return self.publisher.get_subscription_count() + self.local_subscriptions

    def __getattr__(self, name):
        return getattr(self.publisher, name)


class Ports:
    """
    The inputs and outputs of one node, keyed by topic name.

    A port's key is the topic's name in the root namespace
    (:mod:`dob_servo.wire.topics`); over DDS the node reads and writes it as
    a relative name, so the node's namespace moves it.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the subscriptions and publishers.

    Attributes
    ----------
    inputs : dict of str to InputPort
    outputs : dict of str to OutputPort

    """

    def __init__(self, node):
        self.node = node
        self.inputs = {}
        self.outputs = {}

    def subscribe(self, msg_type, topic, callback, qos, take=None, on_local=None, **options):
        """
        Create the DDS subscription of `topic` and register it as an input port.

        `callback` serves the DDS subscription (``options`` go to
        ``create_subscription``); `take` (default: `callback`) takes a message
        delivered in the process. Returns the :class:`InputPort`.
        """
        subscription = self.node.create_subscription(msg_type, relative(topic), callback, qos,
                                                     **options)
        return self.add_input(topic, take or callback, subscription, on_local)

    def add_input(self, topic, take, subscription=None, on_local=None):
        """Register an input port of `topic` (see :class:`InputPort`); return it."""
        port = InputPort(topic, take, subscription, on_local)
        self.inputs[topic] = port
        return port

    def publisher(self, msg_type, topic, qos, from_other_thread=False):
        """Create the DDS publisher of `topic` and return it as an output port."""
        port = OutputPort(self.node.create_publisher(msg_type, relative(topic), qos),
                          from_other_thread)
        self.outputs[topic] = port
        return port

    def input_port(self, topic):
        """Return the input port of `topic`; raise :class:`UnknownPortError` if none."""
        return self._port(self.inputs, topic, 'input')

    def output_port(self, topic):
        """Return the output port of `topic`; raise :class:`UnknownPortError` if none."""
        return self._port(self.outputs, topic, 'output')

    def serve_locally(self, topic):
        """
        End the DDS reading of `topic`: its messages come by direct call from now on.

        The DDS subscription (if any) is destroyed and a
        :class:`LocalSubscription` stands in for it; the port's ``on_local``
        is called. Returns how many DDS subscriptions were replaced (0 or 1).
        """
        port = self.input_port(topic)
        replaced = 0
        if port.subscription is not None and not isinstance(port.subscription,
                                                            LocalSubscription):
            self.node.destroy_subscription(port.subscription)
            port.subscription = LocalSubscription(topic)
            replaced = 1
        if port.on_local is not None:
            port.on_local(port)
        return replaced

    def _port(self, ports, topic, kind):
        try:
            return ports[topic]
        except KeyError:
            raise UnknownPortError(
                f'{self.node.get_name()} has no {kind} port {topic} (it has: '
                f"{', '.join(sorted(ports)) or 'none'})") from None
