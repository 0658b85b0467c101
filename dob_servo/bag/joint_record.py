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
One joint's position and input from a bag, for identification.

The position is the joint's entry in the bag's ``sensor_msgs/JointState``
topic (``/joint_states`` by default; a multi-joint message is read by name,
as ros2_control's ``joint_state_broadcaster`` publishes it). The input is
that joint's ``effort`` when the joint states carry it (this package's plant
reports the input it applied there, as ros2_control's mock hardware mirrors
its effort command); otherwise the command topic: a ``JointState`` (its
effort, aligned by header stamp) or a one-element ``Float64MultiArray``
(ros2_control's ``JointGroupEffortController``, aligned by the time it was
recorded), held until the next command.
"""

from dataclasses import dataclass
from typing import Optional

from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import BagReader
from dob_servo.wire.cdr import decode_float64_multi_array, decode_joint_state
from dob_servo.wire.errors import WireError
from dob_servo.wire.topics import JOINT_STATE_TYPE, JOINT_STATES, MULTI_ARRAY_TYPE
import numpy as np
from numpy.typing import NDArray

__all__ = ['JointRecord', 'read_joint_record']

#: An interval this many times the median sample time is a gap.
GAP_FACTOR = 1.5


@dataclass
class JointRecord:
    """
    Evenly sampled position and input of one joint.

    Attributes
    ----------
    t : ndarray
        Time (s) from the first joint state of the bag.
    y : ndarray
        Position (rad).
    u : ndarray
        Input (V or the joint's effort unit), held over each sample.
    dt : float
        Sample time (s): the median interval of the joint states.
    joint : str
        The joint's name ('' for an unnamed single joint).
    input_source : str
        Where u comes from: ``'<topic> effort'`` or the command topic.

    """

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    u: NDArray[np.float64]
    dt: float
    joint: str
    input_source: str


def _joint_states_topic(bag: BagReader, topic: Optional[str]) -> str:
    if topic is not None:
        bag.require_topics([topic])
        return topic
    if JOINT_STATES in bag.topics:
        return JOINT_STATES
    found = [name for name, info in bag.topics.items()
             if info.type == JOINT_STATE_TYPE and name.endswith('joint_states')]
    if len(found) == 1:
        return found[0]
    raise BagError(f'{bag.bag_dir}: no /joint_states topic (JointState topics: '
                   + (', '.join(sorted(found)) or 'none') + '); give --joint-states TOPIC')


def _index(names: list[str], joint: Optional[str], topic: str) -> int:
    if joint:
        if joint not in names:
            raise BagError(f'no joint {joint!r} in {topic} (joints seen: '
                           + (', '.join(names) or 'none') + ')')
        return names.index(joint)
    if len(names) > 1:
        raise BagError(f'{topic} has {len(names)} joints (' + ', '.join(names) + '); '
                       'name one with --joint')
    return 0


def _commands(bag: BagReader, topic: str, joint: Optional[str]
              ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    info = bag.topics.get(topic)
    if info is None:
        known = ', '.join(sorted(bag.topics)) or 'none'
        raise BagError(f'no input signal: the joint states carry no effort and the bag has no '
                       f'command topic {topic} (topics: {known}); give --command-topic')
    stamps, values = [], []
    for _, log_time, data, _ in bag.messages([topic]):
        try:
            if info.type == JOINT_STATE_TYPE:
                stamp, names, _, _, effort = decode_joint_state(data)
                index = _index(list(names), joint, topic) if names else 0
                if index >= effort.size:
                    raise BagError(f'{topic}: a command without effort for the joint')
                stamps.append(stamp)
                values.append(float(effort[index]))
            elif info.type == MULTI_ARRAY_TYPE:
                _, array = decode_float64_multi_array(data)
                if array.size != 1:
                    raise BagError(f'{topic}: a Float64MultiArray command of {array.size} '
                                   'elements; one joint, one element expected')
                stamps.append(log_time)
                values.append(float(array[0]))
            else:
                raise BagError(f'{topic} is {info.type}; a command is a JointState or a '
                               'Float64MultiArray')
        except WireError as error:
            raise BagError(f'{topic}: undecodable message ({error})') from None
    if not stamps:
        raise BagError(f'no input signal: {topic} holds no message')
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind='stable')
    return np.asarray(stamps, dtype=np.int64)[order], np.asarray(values)[order]


def read_joint_record(path: str, joint: Optional[str] = None,
                      command_topic: Optional[str] = None, start: float = 0.0,
                      end: Optional[float] = None,
                      joint_states_topic: Optional[str] = None) -> JointRecord:
    """
    Read one joint's position and input from a bag.

    Parameters
    ----------
    path : str
        Bag directory or ``.mcap`` file (split bags too).
    joint : str, optional
        The joint's name; required when the joint states hold several joints.
    command_topic : str, optional
        The command topic, used when the joint states carry no effort
        (default ``/servo/command``).
    start, end : float
        The window (s from the first joint state) to return; ``end`` None: all.
    joint_states_topic : str, optional
        Default ``/joint_states`` (or the bag's one JointState topic named so).

    Returns
    -------
    JointRecord

    Raises
    ------
    BagError
        No such joint (naming the joints seen), no input signal, or a window
        with gaps (naming their number and the largest).

    """
    with BagReader(path) as bag:
        topic = _joint_states_topic(bag, joint_states_topic)
        stamps, log_times, positions, efforts = [], [], [], []
        index = None
        for _, log_time, data, _ in bag.messages([topic]):
            try:
                stamp, names, position, _, effort = decode_joint_state(data)
            except WireError as error:
                raise BagError(f'{topic}: undecodable message ({error})') from None
            index = _index(list(names), joint, topic)
            if index >= position.size:
                raise BagError(f'{topic}: a message without position for the joint')
            stamps.append(stamp)
            log_times.append(log_time)
            positions.append(float(position[index]))
            efforts.append(float(effort[index]) if index < effort.size else np.nan)
        if not stamps:
            raise BagError(f'{topic} holds no message')
        stamp_ns = np.asarray(stamps, dtype=np.int64)
        order = np.argsort(stamp_ns, kind='stable')
        stamp_ns, y = stamp_ns[order], np.asarray(positions)[order]
        effort = np.asarray(efforts)[order]
        if np.all(np.isfinite(effort)):
            u, source = effort, f'{topic} effort'
        else:
            command = command_topic or '/servo/command'
            cmd_ns, cmd = _commands(bag, command, joint)
            info = bag.topics[command]
            times = stamp_ns if info.type == JOINT_STATE_TYPE else \
                np.asarray(log_times, dtype=np.int64)[order]
            held = np.searchsorted(cmd_ns, times, side='right') - 1
            if np.all(held < 0):
                raise BagError(f'no input signal: every command on {command} came after the '
                               'last joint state')
            u = np.where(held >= 0, cmd[np.clip(held, 0, None)], 0.0)
            source = command
    t = (stamp_ns - stamp_ns[0]) * 1e-9
    keep = (t >= start) & (t <= (np.inf if end is None else end))
    if np.count_nonzero(keep) < 2:
        raise BagError(f'{path}: fewer than 2 joint states between {start} s and {end} s '
                       f'(the record spans {t[-1]:.3f} s)')
    t, y, u = t[keep], y[keep], u[keep]
    intervals = np.diff(t)
    dt = float(np.median(intervals))
    if dt <= 0.0:
        raise BagError(f'{topic}: joint states repeat their stamps (median interval 0)')
    gaps = intervals > GAP_FACTOR * dt
    if np.any(gaps):
        worst = int(np.argmax(intervals))
        missing = int(np.sum(np.round(intervals[gaps] / dt) - 1))
        raise BagError(f'the bag has gaps: {missing} joint states missing in {int(gaps.sum())} '
                       f'gaps (the largest {intervals[worst]:.4g} s at t = {t[worst]:.4g} s); '
                       'fit a window without gaps (--start/--end)')
    return JointRecord(t=t, y=y, u=u, dt=dt, joint=joint or '', input_source=source)
