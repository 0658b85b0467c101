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
Minimal little-endian CDR decoding of the servo message types, with numpy.

Decodes the bytes of ``sensor_msgs/msg/JointState``,
``std_msgs/msg/Float64MultiArray`` and ``rosgraph_msgs/msg/Clock`` without
rclpy, so the report can read bags anywhere. Other types are not needed by
the servo series; read them with ``rosbags`` or rclpy.
"""

import struct

from dob_servo.bag.errors import BagError
import numpy as np

_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')


class _Cursor:
    """Read position in a CDR buffer (alignment relative to the payload start)."""

    __slots__ = ('data', 'pos')

    def __init__(self, data):
        if len(data) < 4 or data[1] not in (0x01, 0x03):
            raise BagError('message is not little-endian CDR')
        self.data = data
        self.pos = 4

    def align(self, size):
        rem = (self.pos - 4) % size
        if rem:
            self.pos += size - rem

    def u32(self):
        self.align(4)
        (value,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def time(self):
        self.align(4)
        sec, nanosec = _TIME.unpack_from(self.data, self.pos)
        self.pos += 8
        return sec * 1_000_000_000 + nanosec

    def string(self):
        length = self.u32()
        text = bytes(self.data[self.pos:self.pos + max(length - 1, 0)]).decode('utf-8')
        self.pos += length
        return text

    def strings(self):
        return [self.string() for _ in range(self.u32())]

    def float64s(self):
        count = self.u32()
        if count:
            self.align(8)
        values = np.frombuffer(self.data, dtype='<f8', count=count, offset=self.pos)
        self.pos += 8 * count
        return values


def decode_joint_state(data):
    """
    Decode a ``sensor_msgs/msg/JointState``.

    Parameters
    ----------
    data : bytes
        CDR bytes.

    Returns
    -------
    tuple
        ``(stamp_ns, names, position, velocity, effort)``; arrays float64.

    """
    cur = _Cursor(data)
    stamp = cur.time()
    cur.string()  # frame_id
    names = cur.strings()
    return stamp, names, cur.float64s(), cur.float64s(), cur.float64s()


def decode_float64_multi_array(data):
    """
    Decode a ``std_msgs/msg/Float64MultiArray``.

    Parameters
    ----------
    data : bytes
        CDR bytes.

    Returns
    -------
    tuple
        ``(labels, values)``: the ``layout.dim[*].label`` strings and the
        float64 data array.

    """
    cur = _Cursor(data)
    labels = []
    for _ in range(cur.u32()):
        labels.append(cur.string())
        cur.u32()  # size
        cur.u32()  # stride
    cur.u32()  # data_offset
    return labels, cur.float64s()


def decode_clock(data):
    """
    Decode a ``rosgraph_msgs/msg/Clock``.

    Parameters
    ----------
    data : bytes
        CDR bytes.

    Returns
    -------
    int
        The clock time (ns).

    """
    return _Cursor(data).time()
