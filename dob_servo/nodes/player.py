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
The ``player`` node: replay a bag's topics, like ``ros2 bag play``.

``ros2 run dob_servo player --ros-args -p bag:=bags/run1 -p topics:=[/servo/disturbance]``

Two modes:

* paced (default): messages go out at their recorded log-time spacing
  divided by ``rate``; with ``clock`` true the player also publishes
  ``/clock`` with each message's log time (``ros2 bag play --clock``).
* ``sync_to_clock``: no wall-time pacing. The player subscribes to the live
  ``/clock`` and publishes every selected message whose header stamp (log
  time for types without a header) is not later than the live clock plus
  ``sync_lookahead``. In a
  lockstep run the plant publishes ``/clock`` t_k and waits for the
  disturbance stamped t_k, so a disturbance recorded in one run is fed into
  a new closed loop step for step, identical to the bit. A plant that
  publishes ``/clock`` only every ``clock_every`` steps needs
  ``sync_lookahead`` >= ``clock_every * sample_time``.

Messages are published as the recorded CDR bytes, on publishers that offer
the recorded QoS (``Rosbag2QoS::adapt_offer_to_recorded_offers``).
"""

import sys
import time

from dob_servo.bag import typedefs
from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import BagReader
from dob_servo.core.param_tables import PLAYER_PARAMETERS
from dob_servo.runtime.declare_params import declare_parameters
from dob_servo.runtime.messages import get_message
from dob_servo.runtime.node import run_node
from dob_servo.runtime.replay_qos import offer_for_recorded
from dob_servo.wire.cdr import decode_clock
from dob_servo.wire.topics import CLOCK
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

__all__ = ['main', 'parse_remaps', 'PlayerNode']


def _has_header(type_name):
    try:
        text = typedefs.message_definition(type_name)
    except BagError:
        return False
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            return line.split()[0] in ('std_msgs/Header', 'Header')
    return False


def parse_remaps(bag_dir, remaps, topics):
    """
    Parse ``from:=to`` remappings of recorded topics.

    Parameters
    ----------
    bag_dir : str
        Bag, for messages.
    remaps : list of str
        ``from:=to`` strings.
    topics : iterable of str
        Topics of the bag.

    Returns
    -------
    dict
        ``{from: to}``.

    Raises
    ------
    BagError
        For a malformed rule or a topic the bag lacks.

    """
    result = {}
    for rule in remaps:
        if not rule:
            continue
        source, sep, target = rule.partition(':=')
        if not sep or not source.startswith('/') or not target.startswith('/'):
            raise BagError(f'{bag_dir}: remap {rule!r} is not of the form /from:=/to')
        if source not in topics:
            raise BagError(f'{bag_dir}: remap of unknown topic {source} (bag topics: '
                           + ', '.join(sorted(topics)) + ')')
        result[source] = target
    return result


class PlayerNode(Node):
    """Replay a bag (see the module docstring for the two modes)."""

    NODE_NAME = 'player'
    PARAMETERS = PLAYER_PARAMETERS

    def __init__(self):
        super().__init__(self.NODE_NAME)
        values = declare_parameters(self, PLAYER_PARAMETERS)
        path = values['bag']
        selected = values['topics']
        remaps = values['remap']
        self.rate = values['rate']
        self.clock = values['clock']
        self.loop = values['loop']
        self.paused = values['start_paused']
        self.wait_count = values['wait_for_subscribers']
        self.sync = values['sync_to_clock']
        lookahead = values['sync_lookahead']
        depth = values['queue_depth']
        self.add_on_set_parameters_callback(self._on_set)
        if not path:
            raise BagError('parameter bag (bag directory) is required')
        if not self.rate > 0.0:
            raise BagError(f'{path}: rate must be > 0, got {self.rate}')
        if not 0.0 <= lookahead < 1e9:
            raise BagError(f'{path}: sync_lookahead must be >= 0 s and finite, got {lookahead}')
        self.sync_lookahead_ns = round(lookahead * 1e9)
        self.bag = BagReader(path).open()
        names = [t for t in selected if t]
        self.bag.require_topics(names)
        self.selection = names or sorted(self.bag.topics)
        if self.clock and not names and CLOCK in self.selection:
            self.selection.remove(CLOCK)  # published from the log time instead
        remap = parse_remaps(path, remaps, self.bag.topics)
        self.publishers_by_topic = {}
        self.header_topics = set()
        for name in self.selection:
            info = self.bag.topics[name]
            try:
                msg_type = get_message(info.type)
            except ValueError as error:
                raise BagError(f'{path}: cannot play {name}: {error}') from None
            offer = offer_for_recorded(info.offered_qos_profiles, depth)
            self.publishers_by_topic[name] = self.create_publisher(
                msg_type, remap.get(name, name), offer)
            if _has_header(info.type):
                self.header_topics.add(name)
        self.clock_pub = None
        if self.clock:
            self.clock_pub = self.create_publisher(Clock, CLOCK, QoSProfile(
                depth=depth, reliability=ReliabilityPolicy.RELIABLE))
        self.live_clock = None
        if self.sync:
            self.create_subscription(Clock, CLOCK, self._on_clock, QoSProfile(
                depth=100, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.done = False
        self.published = 0
        self._iter = None
        self._pending = None
        self._start_wall = None
        self._start_log = None
        self._last_clock = None
        self.get_logger().info(
            f'Playing {len(self.selection)} topics of {path}'
            + (' in sync with /clock' if self.sync else f' at rate {self.rate}'))

    def _on_set(self, params):
        from rcl_interfaces.msg import SetParametersResult
        for param in params:
            if param.name == 'start_paused':
                self.paused = bool(param.value)
        return SetParametersResult(successful=True)

    def _on_clock(self, data):
        self.live_clock = decode_clock(data)

    # -- message source ------------------------------------------------------
    def _next(self):
        if self._pending is None:
            if self._iter is None:
                self._iter = self.bag.messages(self.selection)
            try:
                topic, log_time, data, _ = next(self._iter)
            except StopIteration:
                self._iter = None
                return None
            if topic in self.header_topics:
                stamp = decode_clock(data)  # the Header stamp is the first field
            else:
                stamp = log_time
            self._pending = (topic, log_time, stamp, data)
        return self._pending

    def _ready_to_start(self):
        if self.paused:
            return False
        if self.wait_count > 0:
            # /clock too: a sample sent before its subscriber is matched is lost to it.
            publishers = [*self.publishers_by_topic.values(), self.clock_pub]
            return all(p.get_subscription_count() >= self.wait_count
                       for p in publishers if p is not None)
        return True

    def run_once(self, executor):
        """
        Publish what is due, then spin briefly.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor.

        """
        if self._start_wall is None and not self._ready_to_start():
            executor.spin_once(timeout_sec=0.02)
            return
        if self._start_wall is None:
            self._start_wall = time.monotonic()
        if self.sync:
            self._step_sync(executor)
        else:
            self._step_paced(executor)

    def _publish(self, item):
        topic, log_time, _, data = item
        if self.clock_pub is not None and log_time != self._last_clock:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(log_time, 1_000_000_000)
            self.clock_pub.publish(clock)
            self._last_clock = log_time
        self.publishers_by_topic[topic].publish(data)
        self.published += 1
        self._pending = None

    def _step_sync(self, executor):
        executor.spin_once(timeout_sec=0.01)
        while self.live_clock is not None:
            item = self._next()
            if item is None:
                self.done = True
                return
            if item[2] > self.live_clock + self.sync_lookahead_ns:
                return
            self._publish(item)

    def _step_paced(self, executor):
        deadline = time.monotonic() + 0.01
        while time.monotonic() < deadline:
            item = self._next()
            if item is None:
                if self.loop:
                    self._start_wall, self._start_log = time.monotonic(), None
                    continue
                self.done = True
                return
            if self._start_log is None:
                self._start_log = item[1]
            due = self._start_wall + (item[1] - self._start_log) * 1e-9 / self.rate
            wait = due - time.monotonic()
            if wait > 0:
                if wait > 0.002:
                    break
                time.sleep(wait)
            self._publish(item)
        executor.spin_once(timeout_sec=0.0)

    def on_shutdown(self):
        """Let reliable subscribers receive the last messages, then close the bag."""
        from rclpy.duration import Duration
        for pub in list(self.publishers_by_topic.values()) + [self.clock_pub]:
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=2.0))
        self.bag.close()
        sys.stderr.write(f'[player] published {self.published} messages\n')


def main(args=None):
    """
    Run the player node (console script ``player``).

    Parameters
    ----------
    args : list of str, optional
        ROS arguments (``--ros-args -p bag:=...``).

    Returns
    -------
    int
        Exit code (:mod:`dob_servo.runtime.node`): 0 when the bag has been
        played (or on SIGINT/SIGTERM), 2 for a user error (missing or bad bag,
        unknown topic).

    """
    return run_node(PlayerNode, args)


if __name__ == '__main__':
    sys.exit(main())
