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
The single-writer rule: a topic of one node of a run has no second publisher.

Two runs on one ``ROS_DOMAIN_ID`` drive each other (each plant takes the other
run's commands), and nothing in the samples says so. A node that owns a topic
(the plant ``/clock``, ``/joint_states`` and ``/servo/plant_state``, the
controller ``/servo/controller_state``, each source its signal) holds a
:class:`SingleWriterGuard`: once at creation and then every
:data:`CHECK_PERIOD` s (one topic per timer tick) it asks the ROS graph for
the publishers of its topics, and a second one stops the node with
:data:`~dob_servo.runtime.node.EXIT_CROSS_TALK` and a message naming both.
The plant's ``/clock`` and ``/joint_states`` are also watched by the nodes
that read them (the controller and the sources: `shared`): two writers of
either stop them the same way, naming both. So each run that shares a domain
with another names the cause, whichever of its nodes sees it first; a node
that waited for the owner's own check instead failed on the mixed stream with
another message (CI: a run exited 1 without naming the second writer).
A topic that may have other writers but should not (the plant's
``/servo/command``) gets one warning per new writer instead.

:class:`SilentWriterCheck` says, once, that a topic has had a matched writer
for :data:`SILENT_WRITER_S` s and not one sample has come. Fast DDS 2.14's
shared-memory transport can do that to a node restarted after a SIGKILL
(eProsima/Fast-DDS#5053, #5469): its reader matches and stays empty. A
restarted controller here did so once in about 50 restarts beside two CPU
hogs; started with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` it does not use that
transport.
"""

import os
import time

from rclpy.clock import Clock, ClockType

from .node import EXIT_CROSS_TALK, NodeExit
from ..wire.topics import relative

__all__ = ['CHECK_PERIOD', 'NAME_WAIT', 'SILENT_WRITER_S', 'SilentWriterCheck',
           'SingleWriterGuard', 'writer_name']

#: Seconds between two looks at the graph (wall clock, also under use_sim_time).
CHECK_PERIOD = 0.5
#: Seconds a second writer may stay nameless before the node stops anyway: discovery
#: can report a publisher before the name of its node (``_NODE_NAME_UNKNOWN_``).
NAME_WAIT = 3.0
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'
#: Seconds a topic may have a matched writer and no sample before a node says so.
SILENT_WRITER_S = 5.0


def writer_name(info):
    """Return ``node (namespace ns, gid g)`` of a ``TopicEndpointInfo``."""
    gid = ''.join(format(byte, '02x') for byte in info.endpoint_gid[:16])
    return f'{info.node_name} (namespace {info.node_namespace}, gid {gid})'


class SingleWriterGuard:
    """
    Stop a node when a topic only it may write has another publisher.

    Parameters
    ----------
    node : rclpy.node.Node
        The node; its publishers of `topics` must exist already.
    topics : iterable of str
        Topics only `node` may publish: a second publisher is fatal.
    watched : iterable of str, optional
        Topics where each new other publisher gets one warning.
    shared : iterable of str, optional
        Topics another node of the run publishes alone: a second publisher is fatal.
    period : float, optional
        Seconds between two checks of a topic (s). A wall-clock timer on the
        node's executor looks at one topic per tick, so it holds the GIL for
        one graph query at a time (tens of microseconds), never for all of them.

    """

    def __init__(self, node, topics, watched=(), shared=(), period=CHECK_PERIOD):
        self.node = node
        self.topics = tuple(node.resolve_topic_name(relative(topic)) for topic in topics)
        self.watched = tuple(node.resolve_topic_name(relative(topic)) for topic in watched)
        self.shared = tuple(node.resolve_topic_name(relative(topic)) for topic in shared)
        self.expected = {}  # topic: GIDs of the writers no warning is needed for
        self.warned = set()
        self.nameless_since = {}  # topic: monotonic time a nameless second writer was seen
        self.rounds = [(topic, self.check_topic) for topic in self.topics] + \
            [(topic, self.check_shared) for topic in self.shared] + \
            [(topic, self.warn_new_writers) for topic in self.watched]
        self.next = 0
        self.timer = node.create_timer(period / max(len(self.rounds), 1), self.check_next,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.check()

    def check_next(self):
        """Timer: check the next topic of the round."""
        if self.rounds:
            topic, check = self.rounds[self.next]
            self.next = (self.next + 1) % len(self.rounds)
            check(topic)

    def others(self, topic):
        """Return the publishers of `topic` beyond the first one that is this node."""
        infos = self.node.get_publishers_info_by_topic(topic)
        me = (self.node.get_name(), self.node.get_namespace())
        for index, info in enumerate(infos):
            if (info.node_name, info.node_namespace) == me:
                return infos[:index] + infos[index + 1:]
        return infos

    def check(self):
        """
        Look at the graph once: raise NodeExit on a second writer, warn on a new one.

        Raises
        ------
        NodeExit
            With :data:`~dob_servo.runtime.node.EXIT_CROSS_TALK`, naming the topic,
            this node and the other publishers.

        """
        for topic, check in self.rounds:
            check(topic)

    def check_topic(self, topic):
        """Raise NodeExit if `topic` has a publisher beside this node (see :meth:`check`)."""
        others = self.others(topic)
        me = f'this node {self.node.get_name()} (namespace {self.node.get_namespace()})'
        self._stop_on(topic, others, me)

    def check_shared(self, topic):
        """Raise NodeExit if `topic` (another node's alone) has more than one publisher."""
        infos = self.node.get_publishers_info_by_topic(topic)
        if len(infos) > 1:
            self._stop_on(topic, infos[1:], writer_name(infos[0]), named=infos)

    def _stop_on(self, topic, others, owner, named=None):
        """
        Raise NodeExit naming `others`, the writers of `topic` besides `owner`.

        While one of the writers in `named` (default `others`) has no name yet,
        wait for it (bounded by :data:`NAME_WAIT`), so that the error names them:
        CI once got a shared topic's first writer, the owner, still nameless.
        """
        named = others if named is None else named
        if others and any(info.node_name == UNKNOWN_NODE for info in named):
            # Wait (bounded) for discovery to name the writer, so the error can name it.
            first = self.nameless_since.setdefault(topic, time.monotonic())
            if time.monotonic() - first < NAME_WAIT:
                return
        if others:
            domain = os.environ.get('ROS_DOMAIN_ID', '0')
            names = ', '.join(map(writer_name, others))
            raise NodeExit(EXIT_CROSS_TALK, (
                f'error: a second writer of {topic}: {names} besides {owner}; '
                'only one node of a run may publish it '
                f'(another run on ROS_DOMAIN_ID {domain}?)'))

    def warn_new_writers(self, topic):
        """Warn once about each publisher of `topic` beside its first (a live one)."""
        infos = self.node.get_publishers_info_by_topic(topic)
        known = self.expected.setdefault(topic, set())
        gids = [bytes(info.endpoint_gid) for info in infos]
        if len(infos) == 1 or not known.intersection(gids):
            known.update(gids[:1])  # the first writer seen (a restarted peer: a new one)
        for info, gid in zip(infos, gids):
            if gid not in known and gid not in self.warned:
                self.warned.add(gid)
                self.node.get_logger().warn(
                    f'another writer of {topic}: {writer_name(info)}; its messages are '
                    'checked one by one like any other')


class SilentWriterCheck:
    """
    Say once, as an error, that `topic` has writers but no sample came in `after` s.

    Call :meth:`received` at the first sample; the check then ends. The node
    carries on (the writer may only be paused), and the plant's watchdog keeps
    the servo safe meanwhile.

    Parameters
    ----------
    node : rclpy.node.Node
        The reader's node: its graph, its logger and a 1-s wall-clock timer.
    topic : str
        The topic read.
    after : float
        Seconds with at least one writer and no sample (wall clock).

    """

    def __init__(self, node, topic, after=SILENT_WRITER_S):
        self.node, self.topic, self.after = node, node.resolve_topic_name(relative(topic)), after
        self.matched_since = None
        self.timer = node.create_timer(1.0, self.check,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def received(self):
        """Stop looking: the first sample came (or the silence was said)."""
        if self.timer is not None:
            self.timer.cancel()
            self.timer = None

    def check(self):
        """Look at the graph; say it once the writers have been silent for `after` s."""
        if self.timer is None:
            return
        writers = self.node.get_publishers_info_by_topic(self.topic)
        now = time.monotonic()
        if not writers:
            self.matched_since = None
            return
        if self.matched_since is None:
            self.matched_since = now
        elif now - self.matched_since >= self.after:
            self.received()  # said once: no more looks at the graph
            names = ', '.join(writer_name(info) for info in writers)
            self.node.get_logger().error(
                f'no sample on {self.topic} in {now - self.matched_since:.0f} s from its '
                f'{len(writers)} writer(s): {names}. If the writer runs, its samples do not '
                "reach this node: after a SIGKILL of a node, Fast DDS 2.14's shared-memory "
                'transport can leave a restarted reader matched and empty '
                '(eProsima/Fast-DDS#5053); restart this node with '
                'FASTDDS_BUILTIN_TRANSPORTS=UDPv4')
