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
The ``recorder`` node: record servo topics into a rosbag2 (Jazzy) MCAP bag.

``ros2 run dob_servo recorder --ros-args -p output:=bags/run1``

Subscribes (``raw=True``, so the CDR bytes are stored exactly as received)
to the selected topics at start-up, before their publishers exist, so the
first step of a run is not lost; subscriptions ask for what every publisher
offers (reliable only if all offer it, as rosbag2), with a deep keep-last
queue. A callback takes every message waiting on its subscription at once
and hands the batch to a disk thread, which sorts by receive time, keeps the
log time non-decreasing and writes chunks. SIGINT/SIGTERM finalise the bag.
Samples the middleware reports lost before the recorder got them (the
subscription's ``message_lost`` event: a publisher's history overwrote them,
a gap in a reliable stream) are counted per topic and warned about when they
happen; the bag is still finalised, and the recorder then exits 1, naming them.
A publisher whose QoS the subscription cannot serve (``ros2 topic pub``'s
volatile default) gets a new subscription that serves every offer; the old
one is kept until the new one has matched every publisher, and a message both
deliver (the same source time, sequence number and bytes) is written once, so
the switch loses nothing of the servo nodes' streams. The log names the
publishers that asked for it.

Parameters: ``RECORDER_PARAMETERS`` in ``dob_servo.core.param_tables``.
Log time: the rmw receive time stamp (wall clock), or the node clock when
``use_sim_time`` is true (sim time; 0 before the first ``/clock``), as
``ros2 bag record`` does.

The parameters every servo node runs with (``parameter_nodes``) are asked
for through its ``list_parameters``/``get_parameters`` services as soon as
the node appears, and stored in the bag as the MCAP Metadata record
``dob_servo.parameters`` (:mod:`dob_servo.bag.recorded_params`); a node that does
not answer within ``parameter_timeout``, or never appears, is logged and
recorded as missing. Changes made while the run lasts (``/parameter_events``
of those nodes: changed and deleted parameters, not the declarations at
start-up) are stored at the end as ``dob_servo.parameter_events``, with the
node's stamp and the recorder's log time.
"""

import collections
import datetime
import json
import sys
import threading
import time

from dob_servo.bag import offered_qos as qos_mod
from dob_servo.bag.errors import BagError
from dob_servo.bag.plant_stats import encode_plant_stats, PLANT_STATS_RECORD
from dob_servo.bag.recorded_params import (encode_parameter_events, encode_parameters,
                                           PARAMETER_EVENTS_RECORD, PARAMETERS_RECORD)
from dob_servo.bag.writer import BagWriter, COMPRESSIONS
from dob_servo.core.param_tables import RECORDER_PARAMETERS
from dob_servo.runtime.declare_params import declare_parameters
from dob_servo.runtime.executor import take_messages
from dob_servo.runtime.host_probe import PLANT_STATS_QOS
from dob_servo.runtime.messages import get_message, type_hash_string
from dob_servo.runtime.node import EXIT_FAULT, NodeExit, run_node
from dob_servo.runtime.replay_qos import request_for_offers
from dob_servo.wire.topics import PLANT_STATS, relative, SERVO_TOPICS
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import QoSSubscriptionEventType, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import DurabilityPolicy
from std_msgs.msg import String

__all__ = ['DiskThread', 'IGNORED', 'main', 'ParameterCapture', 'PlantStatsCapture',
           'RecorderNode']

IGNORED = ('/rosout', '/parameter_events')
MESSAGE_LOST = QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST


def _lost_so_far(subscription):
    """
    Return the messages the middleware reported lost on `subscription` so far.

    Read from its ``message_lost`` event handler directly (the status's
    cumulative ``total_count``): at shutdown the executor no longer dispatches
    the last events. rclpy keeps the event handle private; 0 if unavailable.
    """
    lost = 0
    for handler in subscription.event_handlers:
        event = getattr(handler, '_EventHandler__event', None)
        if event is None or handler.event_type != MESSAGE_LOST:
            continue
        with event:
            status = event.take_event()
        if status is not None:
            lost = max(lost, int(status.total_count))
    return lost


class _Topic:
    """A recorded topic: subscription, type, offered QoS and channel (once written)."""

    __slots__ = ('name', 'type', 'subscription', 'offers', 'type_hash', 'channel_id', 'msgs',
                 'largest_take', 'lost', 'retired', 'seen', 'seen_order')

    def __init__(self, name, type_name):
        self.name = name
        self.type = type_name
        self.subscription = None
        self.offers = None
        self.type_hash = ''
        self.channel_id = None
        self.msgs = 0
        #: Most messages one callback found waiting (the recorder's worst lag, in messages).
        self.largest_take = 0
        #: Messages the middleware reported lost (``message_lost`` events).
        self.lost = 0
        #: Subscriptions replaced by a re-subscription, kept until it matched every writer.
        self.retired = []
        #: Keys of the messages written lately, once two subscriptions may deliver one.
        self.seen = None
        self.seen_order = None

    def is_duplicate(self, info, data, limit):
        """Return whether another subscription of this topic delivered this message already."""
        if self.seen is None:
            return False
        key = (info['source_timestamp'], info.get('publication_sequence_number'), bytes(data))
        if key in self.seen:
            return True
        self.seen.add(key)
        self.seen_order.append(key)
        if len(self.seen_order) > limit:
            self.seen.discard(self.seen_order.popleft())
        return False


class DiskThread(threading.Thread):
    """
    Write batches of received messages to a :class:`BagWriter`.

    Parameters
    ----------
    writer : BagWriter
        Open writer.

    """

    def __init__(self, writer):
        super().__init__(name='bag-writer', daemon=True)
        self.writer = writer
        self.queue = collections.deque()
        self.wake = threading.Event()
        self.stopping = False
        self.last_log_time = 0
        self.error = None
        self.written = 0

    def put(self, topic, items):
        """
        Queue messages of one topic.

        Parameters
        ----------
        topic : _Topic
            The topic.
        items : list of tuple
            ``(log_time, data, publish_time)``.

        """
        self.queue.append((topic, items))
        if len(self.queue) > 64:
            self.wake.set()

    def put_metadata(self, name, data):
        """
        Queue an MCAP Metadata record (:meth:`BagWriter.add_metadata`).

        Parameters
        ----------
        name : str
            Record name.
        data : dict of str to str
            Its content.

        """
        self.queue.append((None, (name, data)))
        self.wake.set()

    def run(self):
        """Write until stopped, then write what is left; close chunks on time."""
        while True:
            self.wake.wait(0.02)
            self.wake.clear()
            stopping = self.stopping
            try:
                self._write_pending()
                self.writer.close_chunk_if_due()
            except Exception as error:  # noqa: B902 - reported by the node, not lost
                self.error = error
                return
            if stopping:
                return

    def _write_pending(self):
        batch = []
        queue = self.queue
        while queue:
            topic, items = queue.popleft()
            if topic is None:
                self.writer.add_metadata(*items)
                continue
            if topic.channel_id is None:
                topic.channel_id = self.writer.add_topic(
                    topic.name, topic.type, topic.offers or [], type_hash=topic.type_hash or None)
            cid = topic.channel_id
            batch.extend((t, cid, d, p) for t, d, p in items)
        if not batch:
            return
        batch.sort(key=lambda item: item[0])
        last = self.last_log_time
        rows = []
        for log_time, cid, data, publish_time in batch:
            if log_time < last:
                log_time = last
            last = log_time
            rows.append((cid, log_time, data, publish_time))
        self.last_log_time = last
        self.writer.write_many(rows)
        self.written += len(rows)


class ParameterCapture:
    """
    Ask servo nodes for their parameters, once each, as they appear.

    Each node gets a ``list_parameters`` request (every name), then a
    ``get_parameters`` request for those names; :meth:`poll` (a timer)
    starts them and gives up on a node that has not answered within
    `timeout` of appearing. Nothing blocks: the answers arrive in the
    executor that spins `node`.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder node (its clients, graph and logger).
    names : sequence of str
        Full node names, e.g. ``/controller``.
    timeout : float
        Seconds from a node's appearance to its answer.

    Attributes
    ----------
    nodes : dict
        ``{node: {parameter: value}}`` of the nodes that answered.
    missing : dict
        ``{node: reason}`` of the nodes given up on.

    """

    def __init__(self, node, names, timeout):
        self.node = node
        self.timeout = timeout
        self.waiting = list(dict.fromkeys(names))
        self.nodes = {}
        self.missing = {}
        self._seen = {}
        self._clients = {}
        self._asked = set()
        self._finished = []

    @property
    def done(self):
        """Whether every node answered or was given up on."""
        return not self.waiting

    def poll(self):
        """Ask the nodes that appeared; give up on those past the timeout."""
        self._destroy_finished_clients()
        if not self.waiting:
            return
        present = {(ns.rstrip('/') + '/' + name)
                   for name, ns in self.node.get_node_names_and_namespaces()}
        now = time.monotonic()
        for name in list(self.waiting):
            if name not in self._seen:
                if name not in present:
                    continue
                self._seen[name] = now
                self._clients[name] = (
                    self.node.create_client(ListParameters, f'{name}/list_parameters'),
                    self.node.create_client(GetParameters, f'{name}/get_parameters'))
            if now - self._seen[name] > self.timeout:
                self._give_up(name, f'no answer within {self.timeout:g} s')
                self.node.get_logger().warning(
                    f'parameters of {name}: no answer within {self.timeout:g} s; '
                    'recorded as missing')
                continue
            lister, getter = self._clients[name]
            if name not in self._asked and lister.service_is_ready() and \
                    getter.service_is_ready():
                self._asked.add(name)
                future = lister.call_async(ListParameters.Request())
                future.add_done_callback(lambda f, n=name: self._on_list(n, f))

    def _on_list(self, name, future):
        if name not in self.waiting:
            return
        result = future.result() if future.exception() is None else None
        if result is None:
            self._give_up(name, 'list_parameters failed')
            return
        names = list(result.result.names)
        request = GetParameters.Request(names=names)
        answer = self._clients[name][1].call_async(request)
        answer.add_done_callback(lambda f: self._on_get(name, names, f))

    def _on_get(self, name, names, future):
        if name not in self.waiting:
            return
        result = future.result() if future.exception() is None else None
        if result is None or len(result.values) != len(names):
            self._give_up(name, 'get_parameters failed')
            return
        self.nodes[name] = {parameter: parameter_value_to_python(value)
                            for parameter, value in zip(names, result.values)}
        self.waiting.remove(name)
        self._finished.append(name)
        self.node.get_logger().info(f'parameters of {name}: {len(names)} recorded')

    def _give_up(self, name, reason):
        self.missing[name] = reason
        self.waiting.remove(name)
        self._finished.append(name)

    def _destroy_finished_clients(self):
        # Not in a response callback: the executor may still hold the client there.
        for name in self._finished:
            for client in self._clients.pop(name, ()):
                self.node.destroy_client(client)
        self._finished = []

    def finish(self):
        """
        Give up on every node still waited for; return the record's content.

        Returns
        -------
        dict of str to str
            :func:`dob_servo.bag.recorded_params.encode_parameters` of the result.

        """
        for name in list(self.waiting):
            self._give_up(name, 'no answer before the recording ended' if name in self._seen
                          else 'not in the graph during the recording')
        self._destroy_finished_clients()
        return encode_parameters(self.nodes, self.missing)


class PlantStatsCapture:
    """
    Keep the newest statistics of each kind the realtime plant publishes (latched JSON).

    Stored at the end as the bag's :data:`~dob_servo.bag.plant_stats.PLANT_STATS_RECORD`.

    Parameters
    ----------
    node : rclpy.node.Node
        The recorder node.

    """

    def __init__(self, node):
        self.stats = {}
        self.subscription = node.create_subscription(
            String, relative(PLANT_STATS), self.on_message, PLANT_STATS_QOS)

    def on_message(self, msg):
        """Keep a statistics message by its ``kind`` (one that is not a JSON object is ignored)."""
        try:
            value = json.loads(msg.data)
        except ValueError:
            return
        if isinstance(value, dict):
            self.stats[str(value.pop('kind', 'run'))] = value

    def finish(self):
        """Take what is still queued; return the record's content, or None if none came."""
        for msg in take_messages(self.subscription):
            self.on_message(msg)
        return encode_plant_stats(self.stats) if self.stats else None


class RecorderNode(Node):
    """
    Record topics into a bag directory.

    Attributes
    ----------
    topics : dict of str to _Topic
        The recorded topics.

    """

    NODE_NAME = 'recorder'
    PARAMETERS = RECORDER_PARAMETERS

    def __init__(self):
        super().__init__(self.NODE_NAME)
        stamp = datetime.datetime.now().strftime('%Y_%m_%d-%H_%M_%S')
        values = declare_parameters(self, RECORDER_PARAMETERS)
        self.output = values['output'] or f'bag_{stamp}'
        selected = values['topics']
        self.compression = values['compression']
        chunk_size = values['chunk_size']
        chunk_period = values['chunk_period']
        overwrite = values['overwrite']
        split = {'max_bag_size': values['max_bag_size'],
                 'max_bag_duration': values['max_bag_duration']}
        storage_id = values['storage_id']
        self.queue_depth = values['queue_depth']
        period = values['discovery_period']
        self.ready_file = values['ready_file']
        self.ready_publishers = values['ready_publishers']
        if storage_id != 'mcap':
            raise BagError(f'{self.output}: storage_id {storage_id!r} not supported (only mcap)')
        if self.compression not in COMPRESSIONS:
            raise BagError(f'{self.output}: unknown compression {self.compression!r} '
                           '(use zstd, lz4 or none)')
        if self.queue_depth < 1 or period <= 0:
            raise BagError(f'{self.output}: queue_depth must be >= 1 and discovery_period > 0')
        names = [t for t in selected if t]
        # The servo topics of the recorder's namespace, as the nodes there name them.
        self.servo_types = {self.resolve_topic_name(relative(name)): type_name
                            for name, type_name in SERVO_TOPICS.items()}
        self.selection = names or list(self.servo_types)
        for name in self.selection:
            if not name.startswith('/'):
                raise BagError(f'{self.output}: topic {name!r} is not an absolute name')
        self.use_sim_time = self.get_parameter('use_sim_time').value
        # Log time (s) of the first message_lost event (run_fault).
        self.first_lost_s = None
        self.writer = BagWriter(self.output, compression=self.compression,
                                chunk_size=chunk_size, chunk_period=chunk_period,
                                overwrite=overwrite, custom_data={'recorder': 'dob_servo'},
                                **split)
        try:
            self.writer.open()
        except OSError as error:  # a full disk: a fault, as later in the recording
            self.writer.discard()
            raise NodeExit(EXIT_FAULT, 'error: ' + self._write_failure(error)) from None
        self.disk = DiskThread(self.writer)
        self.disk.start()
        self.topics = {}
        for name in self.selection:
            if name in self.servo_types:
                self._subscribe(name, self.servo_types[name])
        self._discover()
        # Wall-clock timers: with use_sim_time the node clock stands still until /clock.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = self.create_timer(period, self._discover, clock=steady)
        self.done = False
        self.plant_stats = PlantStatsCapture(self)
        namespace = self.get_namespace().rstrip('/')
        self._start_parameter_capture([n if n.startswith('/') else f'{namespace}/{n}'
                                       for n in values['parameter_nodes'] if n],
                                      values['parameter_timeout'],
                                      steady)
        self.get_logger().info(
            f'Recording {len(self.topics)} of {len(self.selection)} topics to {self.output}')
        if self.ready_file:
            self.ready_timer = self.create_timer(0.02, self._check_ready, clock=steady)

    def _check_ready(self):
        """Create `ready_file` once enough publishers are matched to the subscriptions."""
        matched = sum(topic.subscription.get_publisher_count()
                      for topic in self.topics.values())
        if matched >= self.ready_publishers:
            with open(self.ready_file, 'w', encoding='utf-8') as handle:
                handle.write(f'{matched}\n')
            self.ready_timer.cancel()
            self.get_logger().info(f'ready: {matched} publishers matched')

    # -- the nodes' parameters ---------------------------------------------
    def _start_parameter_capture(self, names, timeout, clock):
        self.parameter_capture = ParameterCapture(self, names, timeout)
        self._parameters_written = False
        self.parameter_timer = self.create_timer(0.05, self._poll_parameters, clock=clock)
        self.parameter_events = []
        watched = set(names)
        node_clock = self.get_clock()

        def on_event(event):
            if event.node not in watched or not (event.changed_parameters
                                                 or event.deleted_parameters):
                return
            changed = {p.name: parameter_value_to_python(p.value)
                       for p in event.changed_parameters}
            deleted = [p.name for p in event.deleted_parameters]
            self.parameter_events.append({
                'log_time_ns': node_clock.now().nanoseconds,
                'stamp_ns': event.stamp.sec * 1_000_000_000 + event.stamp.nanosec,
                'node': event.node, 'changed': changed, 'deleted': deleted})
            self.get_logger().info(f'parameter change on {event.node}: {changed}'
                                   + (f', deleted {deleted}' if deleted else ''))

        if names:
            self.parameter_event_subscription = self.create_subscription(
                ParameterEvent, '/parameter_events', on_event, 1000)

    def _record_parameter_events(self):
        """Store the parameter changes seen during the recording."""
        self.disk.put_metadata(PARAMETER_EVENTS_RECORD,
                               encode_parameter_events(self.parameter_events))

    def _poll_parameters(self):
        self.parameter_capture.poll()
        if self.parameter_capture.done:
            self._record_parameters()

    def _record_parameters(self):
        """Store the parameters captured so far (once), giving up on the rest."""
        if self._parameters_written:
            return
        self._parameters_written = True
        self.parameter_timer.cancel()
        capture = self.parameter_capture
        self.disk.put_metadata(PARAMETERS_RECORD, capture.finish())
        missing = ', '.join(f'{n} ({why})' for n, why in capture.missing.items())
        self.get_logger().info('parameters recorded: ' + (', '.join(capture.nodes) or 'none')
                               + (f'; missing: {missing}' if missing else ''))

    # -- subscriptions -------------------------------------------------------
    def _subscribe(self, name, type_name, topic=None):
        topic = topic or _Topic(name, type_name)
        offers = self._offers(topic)
        try:
            msg_type = get_message(type_name)
        except ValueError as error:
            self.get_logger().warning(f'cannot record {name}: type {type_name} ({error})')
            return
        qos = request_for_offers(offers, self.queue_depth)
        if not offers and name in self.servo_types:
            # No publisher yet: ask for what every dob_servo publisher offers
            # (reliable, transient-local), so samples sent before discovery
            # completes are still delivered from the publisher's history.
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        clock = self.get_clock()
        put = self.disk.put
        sim = self.use_sim_time
        own = []  # this subscription, once made: a topic may have two for a while
        # Duplicates can be a whole queue behind: keep twice its depth of keys.
        limit = 2 * self.queue_depth

        def on_message(data, info):
            stamp = clock.now().nanoseconds if sim else None
            items = []
            handle = own[0].handle
            while True:
                if not topic.is_duplicate(info, data, limit):
                    items.append((stamp if sim else info['received_timestamp'], data,
                                  info['source_timestamp']))
                taken = handle.take_message(msg_type, True)
                if taken is None:
                    break
                data, info = taken
            if not items:
                return
            if topic.offers is None:
                self._offers(topic)
            topic.msgs += len(items)
            if len(items) > topic.largest_take:
                topic.largest_take = len(items)
            put(topic, items)

        def on_lost(info):
            if self.first_lost_s is None:
                self.first_lost_s = clock.now().nanoseconds / 1e9
            if not topic.lost:
                self.get_logger().warning(
                    f'{name}: the middleware reports {info.total_count} messages '
                    'lost before the recorder got them; the bag will lack them')
            topic.lost = max(topic.lost, info.total_count)

        topic.subscription = self.create_subscription(
            msg_type, name, on_message, qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost))
        own.append(topic.subscription)
        self.topics[name] = topic

    def _offers(self, topic):
        """Record the publishers' offers of a topic (once some publisher is known)."""
        endpoints = self.get_publishers_info_by_topic(topic.name)
        if not endpoints:
            return []
        topic.offers = [qos_mod.profile_to_dict(e.qos_profile) for e in endpoints]
        hashes = {type_hash_string(e) for e in endpoints} - {''}
        if len(hashes) == 1:
            topic.type_hash = hashes.pop()
        return topic.offers

    def _discover(self):
        for name, types in self.get_topic_names_and_types():
            if name in self.topics or name in IGNORED or name not in self.selection:
                continue
            if len(types) != 1:
                self.get_logger().warning(f'not recording {name}: several types {types}')
                continue
            self._subscribe(name, types[0])
            self.get_logger().info(f'Subscribed to topic {name} ({types[0]})')
        for topic in list(self.topics.values()):
            if topic.offers is None:
                self._offers(topic)
            self._retire(topic)
            self._adapt(topic)

    def _retire(self, topic, force=False):
        """Drain and destroy the replaced subscriptions once the new one matched every writer."""
        if not topic.retired:
            return
        writers = len(self.get_publishers_info_by_topic(topic.name))
        if not force and topic.subscription.get_publisher_count() < writers:
            return
        for old in topic.retired:
            topic.lost += _lost_so_far(old)
            self._take_all(old)
            self.destroy_subscription(old)
        topic.retired = []

    def _take_all(self, subscription):
        """Take what waits on `subscription` through its callback (which takes the rest)."""
        handle = subscription.handle
        with handle:
            taken = handle.take_message(subscription.msg_type, True)
        if taken is not None:
            subscription.callback(*taken)

    def _adapt(self, topic):
        """
        Re-subscribe a topic whose publishers cannot serve the current request.

        The servo topics are first requested transient-local (before any
        publisher is known); a volatile or best-effort publisher would never
        match that, so, as rosbag2 adapts its request to the offers, the
        subscription is made again with what every publisher can serve.
        """
        endpoints = self.get_publishers_info_by_topic(topic.name)
        if not endpoints or topic.subscription.get_publisher_count() >= len(endpoints):
            return  # every publisher is matched: nothing to adapt
        offers = [qos_mod.profile_to_dict(e.qos_profile) for e in endpoints]
        wanted = request_for_offers(offers, self.queue_depth)
        current = topic.subscription.qos_profile
        if (current.durability == wanted.durability
                and current.reliability == wanted.reliability):
            return
        if (current.durability == DurabilityPolicy.VOLATILE
                and current.reliability == wanted.reliability):
            return  # a volatile request is served by every durability
        # The new subscription first, the old one kept until the new one matched every
        # writer: destroying it first lost 3 of 6000 commands to a `ros2 topic pub`.
        topic.retired.append(topic.subscription)
        if topic.seen is None:
            topic.seen, topic.seen_order = set(), collections.deque()
        self._subscribe(topic.name, topic.type, topic)
        asking = sorted({
            f'{e.node_name} ({e.qos_profile.reliability.name.lower()}, '
            f'{e.qos_profile.durability.name.lower()})' for e in endpoints
            if e.qos_profile.durability != current.durability
            or e.qos_profile.reliability != current.reliability})
        self.get_logger().info(
            f'{topic.name}: re-subscribed for the publishers\' QoS '
            f'({wanted.reliability.name.lower()}, {wanted.durability.name.lower()}), asked '
            f"for by {', '.join(asking) or 'a publisher'}; every message is recorded once")

    # -- loop and end --------------------------------------------------------
    def run_once(self, executor):
        """
        Spin once; stop with a runtime fault on a disk error.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor.

        """
        executor.spin_once(timeout_sec=0.05)
        if self.disk.error is not None:
            raise NodeExit(EXIT_FAULT, 'error: ' + self._write_failure(self.disk.error))

    def _write_failure(self, error):
        """Return the one-line message of a bag that could not be written."""
        reason = error.strerror if isinstance(error, OSError) and error.strerror else \
            ' '.join(str(error).split()) or type(error).__name__
        return (f'{self.output}: cannot write bag ({reason}); recording stopped, the chunks '
                f'written so far are kept: dob-servo bag recover {self.output}')

    def drain(self, quiet=0.05, limit=2.0):
        """
        Take every message still queued in the subscriptions.

        Parameters
        ----------
        quiet : float
            Stop after this long without a new message (s).
        limit : float
            Stop after this long in any case (s).

        """
        start = last = time.monotonic()
        while time.monotonic() - last < quiet and time.monotonic() - start < limit:
            for topic in list(self.topics.values()):
                before = topic.msgs
                for subscription in (topic.subscription, *topic.retired):
                    self._take_all(subscription)
                if topic.msgs != before:
                    last = time.monotonic()
        for topic in self.topics.values():
            self._retire(topic, force=True)
            topic.lost = max(topic.lost, _lost_so_far(topic.subscription))

    def on_shutdown(self):
        """
        Take what is left, finalise the bag (summary, indexes, metadata.yaml).

        After a write error (a full disk) the file is closed as it is, for
        ``bag recover``: the error was reported already, or a
        :class:`BagError` reports it here (a fault, exit 1).
        """
        if self.writer is None:
            return
        failed = self.disk.error is not None
        try:
            if not failed:
                self.drain()
        finally:
            self._record_parameters()
            self._record_parameter_events()
            plant_stats = self.plant_stats.finish()
            if plant_stats is not None:
                self.disk.put_metadata(PLANT_STATS_RECORD, plant_stats)
            self.disk.stopping = True
            self.disk.wake.set()
            self.disk.join()
            writer, self.writer = self.writer, None
            error = self.disk.error
            if error is None:
                try:
                    self._finalise(writer)
                except OSError as close_error:
                    error = close_error
            if error is not None:
                writer.discard()
                if failed:
                    return  # reported by run_once
                raise BagError(self._write_failure(error))
        lag = max(self.topics.values(), key=lambda t: t.largest_take, default=None)
        backlog = f'; largest backlog {lag.largest_take} messages ({lag.name}, keep-last ' \
            f'{self.queue_depth})' if lag is not None else ''
        sys.stderr.write(f'[recorder] finalised {self.output}: {self.disk.written} messages'
                         f'{backlog}\n')
        lost = {t.name: t.lost for t in self.topics.values() if t.lost}
        if lost:
            raise BagError(f'{self.output}: the middleware lost {sum(lost.values())} messages '
                           f'before the recorder got them ({lost}); the bag is finalised '
                           'without them')

    def run_fault(self):
        """Return (t of the first loss in s, what) if the middleware lost messages, else None."""
        lost = {t.name: t.lost for t in self.topics.values() if t.lost}
        if not lost:
            return None
        return (self.first_lost_s or 0.0,
                f'the middleware lost {sum(lost.values())} messages before the recorder got '
                f'them ({lost})')

    def _finalise(self, writer):
        for topic in self.topics.values():
            if topic.channel_id is None:
                if topic.offers is None:
                    self._offers(topic)
                writer.add_topic(topic.name, topic.type, topic.offers or [],
                                 type_hash=topic.type_hash or None)
        writer.close()


def main(args=None):
    """
    Run the recorder node (console script ``recorder``).

    Parameters
    ----------
    args : list of str, optional
        ROS arguments (``--ros-args -p output:=...``).

    Returns
    -------
    int
        Exit code (:mod:`dob_servo.runtime.node`): 0 after SIGINT/SIGTERM with
        the bag finalised, 2 for a user error (e.g. the bag exists), 1 if the
        bag cannot be written.

    """
    return run_node(RecorderNode, args)


if __name__ == '__main__':
    sys.exit(main())
