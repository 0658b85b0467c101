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

A :class:`LiveView` starts the relay as a process of its own
(``python -m dob_servo.runtime.live_view``, under ``SCHED_IDLE``, ended with its owner):
a node ``<owner>_live_view`` in the owner's namespace that subscribes to the
servo topics over DDS (``raw=True``, best effort, so no writer ever waits for
it) and hands each message's CDR bytes, as received, to a ``foxglove-sdk``
WebSocket server (``ros2msg`` schemas, ``cdr`` encoding: the Foxglove app
decodes them as it decodes a ROS 2 bag). In a process of its own it takes no
GIL from the owner's realtime stepping thread (a relay thread in the plant's
process raised the missed periods from 0.05-0.2 % to 2.7-6.4 %,
``bench/bench_foxglove.py``), and under ``SCHED_IDLE`` it runs only when a CPU
has nothing else to run: under full load the view stalls rather than the loop.
The cost left on the loop's path is one more best-effort reader per topic, sent
to by the publishing thread (docs/PERFORMANCE.md measures it). The relay takes
every sample its readers hold :data:`FORWARD_RATE_HZ` times a second (no wake-up
per message), each logged at the time its reader received it. The server keeps at most
:data:`MESSAGE_BACKLOG` messages per client and drops the oldest: a slow
viewer loses samples, it never slows the loop.
"""

import argparse
import ctypes
import os
import select
import signal
import subprocess
import sys
import time

from ..core.errors import ConfigError
from ..wire.topics import CLOCK_TYPE, JOINT_STATE_TYPE, MULTI_ARRAY_TYPE, relative, SERVO_TOPICS

__all__ = ['FORWARD_RATE_HZ', 'LiveView', 'LiveViewError', 'lowest_priority', 'main',
           'MESSAGE_BACKLOG', 'READER_DEPTH', 'relay', 'RELAY_NICE', 'START_TIMEOUT', 'TOPICS']

#: Messages the server buffers per client before it drops the oldest (2 s of 6 topics at
#: 1 kHz).
MESSAGE_BACKLOG = 12_000
#: How often the relay forwards what its readers hold (Hz): every sample, in batches,
#: so that its process wakes 50 times a second, not once per message (6000 a second).
FORWARD_RATE_HZ = 50.0
#: Each reader's keep-last depth: 5 forwarding periods of a 1-kHz topic.
READER_DEPTH = 100
#: The relay process's nice value where ``SCHED_IDLE`` is refused.
RELAY_NICE = 19
#: Seconds the owner waits for the relay to serve (or to say why it cannot).
START_TIMEOUT = 30.0
#: The topics served: the servo topics but /clock.
TOPICS = {t: kind for t, kind in SERVO_TOPICS.items() if kind != CLOCK_TYPE}
_PR_SET_PDEATHSIG = 1


class LiveViewError(ConfigError):
    """The live view cannot start (the port is taken, ``foxglove-sdk`` is missing)."""


def lowest_priority():
    """Put the calling process under ``SCHED_IDLE`` (or at nice :data:`RELAY_NICE`)."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux, or refused
        os.nice(RELAY_NICE)


def _die_with_parent():
    """In the relay (before exec): SIGTERM when the owner dies, and the lowest priority."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        pass
    lowest_priority()


class LiveView:
    """
    Serve the servo topics to Foxglove over WebSocket from a relay process.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node that asks for the view (its name names the relay node and the
        server; the relay runs in its namespace, on the same ROS domain).
    port : int
        TCP port of the WebSocket server, 1..65535.
    host : str
        Address to listen on (``127.0.0.1``: this machine only).

    Raises
    ------
    LiveViewError
        If the relay cannot serve (the reason it gave, in one line).

    """

    def __init__(self, owner, port, host='127.0.0.1'):
        self.host = host
        self.port = port
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'dob_servo.runtime.live_view', '--owner', owner.get_name(),
             '--namespace', owner.get_namespace(), '--host', host, '--port', str(port)],
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
            preexec_fn=_die_with_parent)
        line = self._first_line()
        if not line.startswith('serving '):
            self.close()
            raise LiveViewError(line or f'foxglove_port {port}: the relay gave no answer in '
                                f'{START_TIMEOUT:.0f} s')

    def _first_line(self):
        end = time.monotonic() + START_TIMEOUT
        while time.monotonic() < end:
            ready, _, _ = select.select([self.process.stdout], [], [], 0.1)
            if ready:
                return self.process.stdout.readline().strip()
            if self.process.poll() is not None:
                return ''
        return ''

    def readers_of(self, topic):
        """Return how many of `topic`'s matched readers are this view's (0 or 1)."""
        return int(topic in TOPICS)

    @property
    def url(self):
        """Return the address a Foxglove app connects to (``ws://host:port``)."""
        return f'ws://{self.host}:{self.port}'

    def close(self):
        """Stop the relay process (idempotent)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()
            self.process.stdout = None


def _start_server(name, host, port):
    """Return ``(foxglove module, server)``; LiveViewError if it cannot serve."""
    try:
        import foxglove
    except ImportError:
        raise LiveViewError('foxglove_port needs the foxglove-sdk package '
                            '(pip install -r requirements.txt)') from None
    try:
        server = foxglove.start_server(name=name, host=host, port=port,
                                       message_backlog_size=MESSAGE_BACKLOG)
    except RuntimeError as error:
        reason = ' '.join(str(error).split())
        raise LiveViewError(f'foxglove_port {port}: cannot serve on {host}:{port} '
                            f'({reason})') from None
    return foxglove, server


def relay(owner, namespace, host, port):
    """Run the relay node until SIGTERM or SIGINT (the relay process's body)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ..bag.typedefs import message_definition
    from .executor import LeanExecutor, poll_subscription, take_messages

    kinds = {JOINT_STATE_TYPE: JointState, MULTI_ARRAY_TYPE: Float64MultiArray}
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=READER_DEPTH,
                     reliability=ReliabilityPolicy.BEST_EFFORT,
                     durability=DurabilityPolicy.VOLATILE)
    foxglove, server = _start_server(f'dob_servo {owner}', host, port)
    rclpy.init(args=['--ros-args', '-r', f'__ns:={namespace}'])
    node = rclpy.create_node(f'{owner}_live_view')
    feeds = []
    for topic, kind in TOPICS.items():
        schema = foxglove.Schema(name=kind, encoding='ros2msg',
                                 data=message_definition(kind).encode())
        channel = foxglove.Channel(node.resolve_topic_name(relative(topic)),
                                   message_encoding='cdr', schema=schema)
        subscription = node.create_subscription(kinds[kind], relative(topic), lambda _: None,
                                                qos, raw=True)
        feeds.append((poll_subscription(subscription), channel))

    def forward():
        for subscription, channel in feeds:
            for data, info in take_messages(subscription, with_info=True):
                channel.log(data, log_time=info['received_timestamp'])

    node.create_timer(1.0 / FORWARD_RATE_HZ, forward)
    executor = LeanExecutor()
    executor.add_node(node)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    signal.signal(signal.SIGINT, lambda *_: rclpy.try_shutdown())
    print(f'serving ws://{host}:{server.port}', flush=True)
    try:
        executor.spin()
    except ExternalShutdownException:
        pass
    finally:
        server.stop()


def main(argv=None):
    """``python -m dob_servo.runtime.live_view``: the relay process a LiveView starts."""
    parser = argparse.ArgumentParser(prog='live_view')
    parser.add_argument('--owner', required=True)
    parser.add_argument('--namespace', default='/')
    parser.add_argument('--host', default='127.0.0.1')
    parser.add_argument('--port', type=int, required=True)
    args = parser.parse_args(argv)
    try:
        relay(args.owner, args.namespace, args.host, args.port)
    except LiveViewError as error:
        print(error, flush=True)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
