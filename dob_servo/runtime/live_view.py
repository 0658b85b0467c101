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
Live view: the servo topics served over the Foxglove WebSocket protocol, without a ROS install.

A :class:`LiveView` is a node of its own (``<owner>_live_view``) with its own
executor in a thread of its own, at the lowest CPU priority (nice 19), which
the realtime set-up of the loop leaves ordinary (neither SCHED_FIFO nor pinned
to ``realtime_cpu``, as the server's threads; :func:`~.realtime.keep_ordinary`): it
subscribes to the servo topics over DDS (``raw=True``, best effort, so no
writer ever waits for it) and hands each message's CDR bytes, as received, to
a ``foxglove-sdk`` WebSocket server (``ros2msg`` schemas, ``cdr`` encoding:
the Foxglove app decodes them as it decodes a ROS 2 bag). The owner's
realtime stepping thread and its executor never touch it: the only cost on
their path is one more best-effort reader per topic for DDS to send to, and
the GIL the relay thread takes for each message (measured by
``bench/bench_foxglove.py``). The server keeps at most
:data:`MESSAGE_BACKLOG` messages per client and drops the oldest: a slow
viewer loses samples, it never slows the loop.
"""

import os
import threading
import time

from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .realtime import keep_ordinary
from ..bag.typedefs import message_definition
from ..core.errors import ConfigError
from ..wire.topics import CLOCK_TYPE, JOINT_STATE_TYPE, MULTI_ARRAY_TYPE, SERVO_TOPICS

__all__ = ['LiveView', 'LiveViewError', 'MESSAGE_BACKLOG', 'RELAY_QOS', 'RELAY_THREAD_NICE']

#: Messages the server buffers per client before it drops the oldest (2 s of 6 topics at
#: 1 kHz).
MESSAGE_BACKLOG = 12_000
#: The relay's readers: best effort (no writer waits for an acknowledgement), volatile.
RELAY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
#: The relay thread's nice value (Linux: per thread).
RELAY_THREAD_NICE = 19
_MESSAGE_TYPES = {JOINT_STATE_TYPE: JointState, MULTI_ARRAY_TYPE: Float64MultiArray,
                  CLOCK_TYPE: Clock}


class LiveViewError(ConfigError):
    """The live view cannot start (the port is taken, ``foxglove-sdk`` is missing)."""


def _thread_ids():
    return {int(tid) for tid in os.listdir('/proc/self/task')}


def _start_server(name, host, port):
    """Return ``(foxglove module, server, ids of the threads the server started)``."""
    try:
        import foxglove
    except ImportError:
        raise LiveViewError('foxglove_port needs the foxglove-sdk package '
                            '(pip install -r requirements.txt)') from None
    before = _thread_ids()
    try:
        server = foxglove.start_server(name=name, host=host, port=port,
                                       message_backlog_size=MESSAGE_BACKLOG)
    except RuntimeError as error:
        reason = ' '.join(str(error).split())
        raise LiveViewError(f'foxglove_port {port}: cannot serve on {host}:{port} '
                            f'({reason})') from None
    return foxglove, server, _thread_ids() - before


class LiveView:
    """
    Serve the servo topics to Foxglove over WebSocket from a thread of their own.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node whose process serves the view (its name names the relay node
        and the server, its context is used).
    port : int
        TCP port of the WebSocket server, 1..65535.
    host : str
        Address to listen on (``127.0.0.1``: this machine only).
    topics : dict, optional
        ``{topic: type}`` to serve; the servo topics but ``/clock`` if None.

    Raises
    ------
    LiveViewError
        If the server cannot start.

    """

    def __init__(self, owner, port, host='127.0.0.1', topics=None):
        if topics is None:
            topics = {t: kind for t, kind in SERVO_TOPICS.items() if kind != CLOCK_TYPE}
        self.foxglove, self.server, server_threads = _start_server(
            f'dob_servo {owner.get_name()}', host, port)
        self.port = self.server.port
        self.host = host
        self.relayed = 0
        name = f'{owner.get_name()}_live_view'
        # A node-local rename outranks a process-wide ``-r __node:=`` (the owner's).
        self.node = Node(name, context=owner.context, namespace=owner.get_namespace(),
                         cli_args=['--ros-args', '-r', f'__node:={name}'])
        self.channels = {}
        for topic, kind in topics.items():
            schema = self.foxglove.Schema(name=kind, encoding='ros2msg',
                                          data=message_definition(kind).encode())
            channel = self.foxglove.Channel(self.node.resolve_topic_name(topic),
                                            message_encoding='cdr', schema=schema)
            self.channels[topic] = channel
            self.node.create_subscription(_MESSAGE_TYPES[kind], topic, self._relay(channel),
                                          RELAY_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=owner.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, name='live_view', daemon=True)
        self.thread.start()
        #: The view's threads: the loop's realtime set-up leaves them ordinary.
        self.thread_ids = frozenset(server_threads | {self.thread.native_id})
        keep_ordinary(self.thread_ids)

    def _relay(self, channel):
        def relay(data):
            channel.log(data, log_time=time.time_ns())
            self.relayed += 1
        return relay

    def _spin(self):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), RELAY_THREAD_NICE)
        except (AttributeError, OSError):  # pragma: no cover - not Linux, or not allowed
            pass
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def readers_of(self, topic):
        """Return how many of `topic`'s matched readers are this view's (0 or 1)."""
        return int(topic in self.channels)

    @property
    def url(self):
        """Return the address a Foxglove app connects to (``ws://host:port``)."""
        return f'ws://{self.host}:{self.port}'

    def close(self):
        """Stop the relay thread and the server (idempotent)."""
        if self.server is None:
            return
        self.executor.shutdown(timeout_sec=1.0)
        self.thread.join(timeout=2.0)
        self.node.destroy_node()
        self.server.stop()
        self.server = None
        keep_ordinary(self.thread_ids, keep=False)
