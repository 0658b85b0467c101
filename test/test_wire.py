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
The wire layer: CDR encoders and decoders against each other and against rclpy and rosbags.

rclpy's ``serialize_message``/``deserialize_message`` on real message objects
and rosbags' ``serialize_cdr``/``deserialize_cdr`` are the independent
references; no ROS process is started.
"""

from dob_servo.core.errors import DobServoError
from dob_servo.wire import cdr, topics
from dob_servo.wire.errors import WireError
import numpy as np
import pytest

pytest.importorskip('rclpy')
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

#: Joint states with names and arrays of several lengths, so every alignment case occurs.
JOINT_CASES = [
    (0, [], [], [], [], ''),
    (1_500_000_001, ['axis'], [0.25], [-1.0], [3.5], 'base'),
    (-2_000_000_000, ['a', 'bc', 'def'], [1.0, 2.0, 3.0], [], [1e-300, -0.0, 7.0], 'xy'),
    (12_345, ['ü'], [], [np.pi], [], ''),
]
#: Labels and data of one-dimensional Float64MultiArrays.
ARRAY_CASES = [
    ('', []),
    ('a', [1.0]),
    ('a,bc,d', [0.0, -1.5, 3.25, 1e-300]),
    (','.join(topics.CONTROLLER_STATE_FIELDS), list(np.linspace(-1.0, 1.0, 12))),
]
CLOCK_CASES = [0, 1, 999_999_999, 1_000_000_000, 8_000_000_001, -1]


def joint_message(stamp_ns, names, position, velocity, effort, frame_id):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = list(position), list(velocity), list(effort)
    return msg


def array_message(label, values):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(values), stride=len(values))]
    msg.data = list(values)
    return msg


def clock_message(ns):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
    return msg


@pytest.mark.parametrize('case', JOINT_CASES, ids=lambda c: f'{len(c[1])} joints')
def test_joint_state_against_rclpy(case):
    stamp, names, position, velocity, effort, frame_id = case
    msg = joint_message(*case)
    decoded = cdr.decode_joint_state(serialize_message(msg))
    assert decoded[0] == stamp, f'stamp {decoded[0]} != {stamp}'
    assert decoded[1] == names, f'names {decoded[1]} != {names}'
    for got, expected, name in zip(decoded[2:], (position, velocity, effort),
                                   ('position', 'velocity', 'effort')):
        np.testing.assert_array_equal(got, expected, err_msg=f'{name} from rclpy bytes')
    back = deserialize_message(cdr.encode_joint_state(stamp, names, position, velocity,
                                                      effort, frame_id), JointState)
    assert back == msg, f'rclpy decodes our bytes as {back}, expected {msg}'


@pytest.mark.parametrize('case', ARRAY_CASES, ids=lambda c: f'{len(c[1])} values')
def test_float64_multi_array_against_rclpy(case):
    label, values = case
    msg = array_message(label, values)
    labels, data = cdr.decode_float64_multi_array(serialize_message(msg))
    assert labels == [label], f'labels {labels} != {[label]}'
    np.testing.assert_array_equal(data, values, err_msg='data from rclpy bytes')
    back = deserialize_message(cdr.encode_float64_multi_array(label, values), Float64MultiArray)
    assert back == msg, f'rclpy decodes our bytes as {back}, expected {msg}'


@pytest.mark.parametrize('ns', CLOCK_CASES)
def test_clock_against_rclpy(ns):
    msg = clock_message(ns)
    assert cdr.decode_clock(serialize_message(msg)) == ns, 'clock from rclpy bytes'
    back = deserialize_message(cdr.encode_clock(ns), Clock)
    assert back == msg, f'rclpy decodes our bytes as {back}, expected {msg}'


def test_encoders_against_rosbags():
    """The rosbags package (an independent pure-Python CDR implementation) reads our bytes."""
    from rosbags.typesys import get_typestore, Stores
    store = get_typestore(Stores.ROS2_JAZZY)
    for label, values in ARRAY_CASES:
        msg = store.deserialize_cdr(cdr.encode_float64_multi_array(label, values),
                                    topics.MULTI_ARRAY_TYPE)
        assert list(msg.data) == values, f'rosbags decoded {list(msg.data)}'
        assert msg.layout.dim[0].label == label, f'label {msg.layout.dim[0].label!r}'
        assert (msg.layout.dim[0].size, msg.layout.dim[0].stride) == (len(values),) * 2, \
            f'size/stride {msg.layout.dim[0].size}, {msg.layout.dim[0].stride}'
    for stamp, names, position, velocity, effort, frame_id in JOINT_CASES:
        msg = store.deserialize_cdr(cdr.encode_joint_state(
            stamp, names, position, velocity, effort, frame_id), topics.JOINT_STATE_TYPE)
        got = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert (got, msg.header.frame_id, list(msg.name)) == (stamp, frame_id, names), \
            f'rosbags decoded {msg.header}, {msg.name}'
        assert list(msg.effort) == effort, f'rosbags effort {list(msg.effort)}'
    msg = store.deserialize_cdr(cdr.encode_clock(1_500_000_002), topics.CLOCK_TYPE)
    assert (msg.clock.sec, msg.clock.nanosec) == (1, 500_000_002), f'rosbags clock {msg.clock}'


def test_round_trip():
    """Each decoder inverts its encoder."""
    for case in JOINT_CASES:
        stamp, names, *arrays, frame_id = case
        decoded = cdr.decode_joint_state(cdr.encode_joint_state(*case))
        assert decoded[:2] == (stamp, names), f'{decoded[:2]} != {(stamp, names)}'
        for got, expected in zip(decoded[2:], arrays):
            np.testing.assert_array_equal(got, expected, err_msg=f'round trip of {case}')
    for label, values in ARRAY_CASES:
        labels, data = cdr.decode_float64_multi_array(
            cdr.encode_float64_multi_array(label, values))
        assert labels == [label], f'labels {labels}'
        np.testing.assert_array_equal(data, values, err_msg=f'round trip of {label!r}')
    for ns in CLOCK_CASES:
        assert cdr.decode_clock(cdr.encode_clock(ns)) == ns, f'round trip of clock {ns}'


def bytes_with_invalid_utf8():
    data = bytearray(cdr.encode_joint_state(5, ['ab'], [1.0]))
    data[data.index(b'ab')] = 0xff
    return bytes(data)


GOOD_JOINT_STATE = cdr.encode_joint_state(5, ['axis'], [1.0], [2.0], [])
#: Bytes that are not a JointState, by what is wrong with them.
MALFORMED_JOINT_STATES = {
    'empty': b'',
    'big-endian header': b'\x00\x00\x00\x00' + GOOD_JOINT_STATE[4:],
    'header only': cdr.CDR_HEADER,
    'truncated': GOOD_JOINT_STATE[:-12],
    'invalid utf-8 name': bytes_with_invalid_utf8(),
    'huge array count': GOOD_JOINT_STATE[:-4] + b'\xff\xff\xff\x7f',
}


def test_wire_error_is_a_package_error():
    assert issubclass(WireError, DobServoError), 'WireError is not a DobServoError'
    assert issubclass(WireError, ValueError), 'WireError is not a ValueError'


@pytest.mark.parametrize('what', list(MALFORMED_JOINT_STATES))
def test_malformed_joint_state_raises_wire_error(what):
    with pytest.raises(WireError, match='JointState'):
        cdr.decode_joint_state(MALFORMED_JOINT_STATES[what])


def test_malformed_array_and_clock_raise_wire_error():
    with pytest.raises(WireError, match='Float64MultiArray'):
        cdr.decode_float64_multi_array(cdr.encode_float64_multi_array('a', [1.0, 2.0])[:-1])
    with pytest.raises(WireError, match='Clock'):
        cdr.decode_clock(cdr.CDR_HEADER + b'\x00\x00')
