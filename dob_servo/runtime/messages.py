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
Message helpers of the nodes: the servo QoS, stamps, JointState, message types.

Also what the recorder and player need to know about a message type on the
graph: its Python class (:func:`get_message`) and its type hash
(:func:`type_hash_string`).
"""

from array import array
import importlib
import math

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..core.plausibility import joint_entry

__all__ = ['control_path_qos', 'first_value', 'get_message', 'joint_state',
           'JOINT_STATES_QOS', 'NEWEST_QOS', 'ns_to_stamp', 'queue_qos', 'REALTIME_QUEUE_QOS',
           'SERVO_QOS', 'stamp_to_ns', 'type_hash_string', 'writer_qos']


def _reliable_transient_local(depth):
    """Return the reliable, transient-local, keep-last `depth` profile of the servo topics."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: QoS of every servo topic: reliable, and transient-local with a deep history
#: so a subscriber (the recorder) that matches a little late, or is starved for a
#: while, still gets every sample: 10000, 2 s of the composed lockstep loop (with
#: 1000, a recorder beside two CPU hogs lost 24-507 samples of 8000 there).
SERVO_QOS = _reliable_transient_local(10000)


def _reliable_volatile(depth):
    """Return the reliable, volatile, keep-last `depth` profile of the realtime readers."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: QoS of the realtime control path's readers (the controller's /joint_states, the
#: plant's /servo/command): keep-last 1, so a reader that fell behind takes the newest
#: sample, never a backlog. Volatile, as ros2_control's default QoS (reliable, volatile,
#: keep last 10): a transient-local reader matches no volatile writer (a
#: joint_state_broadcaster, a forward command controller, ``ros2 topic pub``), while a
#: volatile one matches every writer. A SERVO_QOS publisher keeps its deep history for
#: the other readers (the recorder) and never blocks on this one: a keep-last writer does
#: not wait for acknowledgements, and this reader acknowledges what it drops.
NEWEST_QOS = _reliable_volatile(1)

#: QoS of the realtime readers that take every sample (the plant's /servo/disturbance,
#: the controller's /servo/reference) and of the realtime writers (the plant's and the
#: controller's): volatile for the same reason, and deep. A volatile writer replays no
#: history: ``ros2 topic echo`` with its default QoS (keep last 5, durability taken from
#: the writers) reports "A message was lost" for each sample of a deep transient-local
#: history it cannot hold. Its deep history still serves a starved reader (the recorder)
#: everything it has not acknowledged; depth is no matching policy, so a keep-last-10
#: reader matches it. Lockstep keeps SERVO_QOS: each step waits for the one before, and a
#: reader matched a little late (the recorder, a peer) still gets the first samples.
REALTIME_QUEUE_QOS = _reliable_volatile(10000)

#: The plant's /joint_states keep the last 1000 (1 s at 1 kHz), not 10000: a realtime
#: controller restarted into a running loop gets that history through its transient-local
#: keep-last 1 reader, and with 10 s of it answered joint states from before its start.
JOINT_STATES_QOS = _reliable_transient_local(1000)


def control_path_qos(mode):
    """Return the QoS of a control-path reader in `mode`: every sample, or the newest."""
    return NEWEST_QOS if mode == 'realtime' else SERVO_QOS


def queue_qos(mode):
    """Return the QoS of a reader of every sample in `mode` (a signal source's topic)."""
    return REALTIME_QUEUE_QOS if mode == 'realtime' else SERVO_QOS


def writer_qos(mode, lockstep=SERVO_QOS):
    """Return the QoS of a servo writer in `mode`: `lockstep`'s, or volatile in realtime."""
    return REALTIME_QUEUE_QOS if mode == 'realtime' else lockstep


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns, stamp):
    """Fill `stamp` (builtin_interfaces/Time) from integer nanoseconds and return it."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def joint_state(joint, ns, position=(), velocity=(), effort=()):
    """Return a JointState for one joint stamped `ns`."""
    msg = JointState()
    ns_to_stamp(ns, msg.header.stamp)
    msg.name = [joint]
    # array('d') takes the setters' fast path (no per-element checks).
    msg.position = array('d', position)
    msg.velocity = array('d', velocity)
    msg.effort = array('d', effort)
    return msg


def first_value(msg, field, joint, limit=math.inf):
    """
    Return ``msg.<field>`` of `joint` as a float, or None with why it is rejected.

    The checks of :func:`dob_servo.core.plausibility.joint_entry`: one joint, one
    entry, finite, ``|value| <= limit`` (the field's unit).

    Returns
    -------
    tuple
        ``(value, '', '')`` or ``(None, kind, reason)``, `kind` one of
        :data:`~dob_servo.core.plausibility.REJECTION_KINDS`.

    """
    return joint_entry(msg.name, getattr(msg, field), field, joint, limit)


def get_message(type_name):
    """
    Import the Python class of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    type
        The rosidl message class.

    Raises
    ------
    ValueError
        If the type cannot be imported.

    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'message type name not understood: {type_name!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as error:
        raise ValueError(f'message type {type_name} is not installed ({error})') from None


def type_hash_string(endpoint):
    """
    Return an endpoint's type hash as ``RIHS01_<hex>``, or ``''``.

    Parameters
    ----------
    endpoint : rclpy.topic_endpoint_info.TopicEndpointInfo
        A publisher's endpoint info.

    Returns
    -------
    str
        The stringified hash (as ``rosidl_stringify_type_hash``).

    """
    type_hash = getattr(endpoint, 'topic_type_hash', None)
    if type_hash is None or getattr(type_hash, 'version', 0) != 1:
        return ''
    return 'RIHS01_' + bytes(type_hash.value).hex()
