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
Little-endian CDR encoding and decoding of the servo message types, with numpy.

Encodes and decodes ``sensor_msgs/msg/JointState``,
``std_msgs/msg/Float64MultiArray`` and ``rosgraph_msgs/msg/Clock`` without
rclpy: the bytes are those of ``rclpy.serialization.serialize_message``, so
the realtime plant reads its inputs without building message objects and the
report reads bags anywhere. Other types are not needed by the servo; use
``rosbags`` or rclpy for them.

Alignment is relative to the payload (after the 4-byte encapsulation header).
Decoding malformed bytes raises :class:`~dob_servo.wire.errors.WireError`.
"""

import functools
import struct
from typing import Callable, Sequence, TypeVar

from dob_servo.wire.errors import WireError
from dob_servo.wire.topics import CLOCK_TYPE, JOINT_STATE_TYPE, MULTI_ARRAY_TYPE
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['CDR_HEADER', 'decode_clock', 'decode_float64_multi_array', 'decode_joint_state',
           'encode_clock', 'encode_float64_multi_array', 'encode_joint_state']

#: Encapsulation header of little-endian plain CDR (``CDR_LE``), as rmw writes it.
CDR_HEADER = b'\x00\x01\x00\x00'

_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_NS_PER_S = 1_000_000_000

_Decoded = TypeVar('_Decoded')


class _Cursor:
    """Read position in a CDR buffer."""

    __slots__ = ('data', 'pos')

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] not in (0x01, 0x03):
            raise WireError('message is not little-endian CDR')
        self.data = data
        self.pos = 4

    def align(self, size: int) -> None:
        rem = (self.pos - 4) % size
        if rem:
            self.pos += size - rem

    def u32(self) -> int:
        self.align(4)
        (value,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def time(self) -> int:
        self.align(4)
        sec, nanosec = _TIME.unpack_from(self.data, self.pos)
        self.pos += 8
        return sec * _NS_PER_S + nanosec

    def string(self) -> str:
        length = self.u32()
        text = bytes(self.data[self.pos:self.pos + max(length - 1, 0)]).decode('utf-8')
        self.pos += length
        return text

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def float64s(self) -> NDArray[np.float64]:
        count = self.u32()
        if count:
            self.align(8)
        values = np.frombuffer(self.data, dtype='<f8', count=count, offset=self.pos)
        self.pos += 8 * count
        return values


class _Buffer:
    """A CDR buffer being written, the mirror of :class:`_Cursor`."""

    __slots__ = ('data',)

    def __init__(self) -> None:
        self.data = bytearray(CDR_HEADER)

    def align(self, size: int) -> None:
        rem = (len(self.data) - 4) % size
        if rem:
            self.data.extend(b'\x00' * (size - rem))

    def u32(self, value: int) -> None:
        self.align(4)
        self.data += _U32.pack(value)

    def time(self, ns: int) -> None:
        self.align(4)
        self.data += _TIME.pack(*divmod(ns, _NS_PER_S))

    def string(self, text: str) -> None:
        encoded = text.encode('utf-8') + b'\x00'
        self.u32(len(encoded))
        self.data += encoded

    def strings(self, texts: Sequence[str]) -> None:
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def float64s(self, values: ArrayLike) -> None:
        array = np.asarray(values, dtype='<f8').ravel()
        self.u32(array.size)
        if array.size:
            self.align(8)
            self.data += array.tobytes()


def _decoder(type_name: str) -> Callable[[Callable[[bytes], _Decoded]],
                                         Callable[[bytes], _Decoded]]:
    """Make a decoder raise WireError, naming `type_name`, on malformed bytes."""
    def wrap(decode: Callable[[bytes], _Decoded]) -> Callable[[bytes], _Decoded]:
        @functools.wraps(decode)
        def checked(data: bytes) -> _Decoded:
            try:
                return decode(data)
            except (struct.error, ValueError, IndexError) as error:  # UnicodeDecodeError too
                raise WireError(f'malformed {type_name} ({error})') from None
        return checked
    return wrap


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: ArrayLike = (),
                       velocity: ArrayLike = (), effort: ArrayLike = (),
                       frame_id: str = '') -> bytes:
    """
    Encode a ``sensor_msgs/msg/JointState``.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` (ns).
    names : sequence of str
        Joint names.
    position, velocity, effort : array_like, shape (m,)
        Joint values (rad, rad/s, V for the servo's effort).
    frame_id : str
        ``header.frame_id``.

    Returns
    -------
    bytes
        CDR bytes.

    """
    buffer = _Buffer()
    buffer.time(stamp_ns)
    buffer.string(frame_id)
    buffer.strings(names)
    for values in (position, velocity, effort):
        buffer.float64s(values)
    return bytes(buffer.data)


@_decoder(JOINT_STATE_TYPE)
def decode_joint_state(data: bytes) -> tuple[int, list[str], NDArray[np.float64],
                                             NDArray[np.float64], NDArray[np.float64]]:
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

    Raises
    ------
    WireError
        If `data` is not a CDR JointState.

    """
    cur = _Cursor(data)
    stamp = cur.time()
    cur.string()  # frame_id
    names = cur.strings()
    return stamp, names, cur.float64s(), cur.float64s(), cur.float64s()


def encode_float64_multi_array(label: str, values: ArrayLike) -> bytes:
    """
    Encode a ``std_msgs/msg/Float64MultiArray`` with one dimension.

    Parameters
    ----------
    label : str
        ``layout.dim[0].label``.
    values : array_like, shape (n,)
        The data; ``layout.dim[0]`` gets size and stride n, ``data_offset`` 0.

    Returns
    -------
    bytes
        CDR bytes.

    """
    array = np.asarray(values, dtype='<f8').ravel()
    buffer = _Buffer()
    buffer.u32(1)  # one dimension
    buffer.string(label)
    buffer.u32(array.size)  # size
    buffer.u32(array.size)  # stride
    buffer.u32(0)  # data_offset
    buffer.float64s(array)
    return bytes(buffer.data)


@_decoder(MULTI_ARRAY_TYPE)
def decode_float64_multi_array(data: bytes) -> tuple[list[str], NDArray[np.float64]]:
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

    Raises
    ------
    WireError
        If `data` is not a CDR Float64MultiArray.

    """
    cur = _Cursor(data)
    labels = []
    for _ in range(cur.u32()):
        labels.append(cur.string())
        cur.u32()  # size
        cur.u32()  # stride
    cur.u32()  # data_offset
    return labels, cur.float64s()


def encode_clock(ns: int) -> bytes:
    """
    Encode a ``rosgraph_msgs/msg/Clock``.

    Parameters
    ----------
    ns : int
        The clock time (ns).

    Returns
    -------
    bytes
        CDR bytes.

    """
    buffer = _Buffer()
    buffer.time(ns)
    return bytes(buffer.data)


@_decoder(CLOCK_TYPE)
def decode_clock(data: bytes) -> int:
    """
    Decode a ``rosgraph_msgs/msg/Clock`` (or the stamp of a message that starts with a Header).

    Parameters
    ----------
    data : bytes
        CDR bytes.

    Returns
    -------
    int
        The clock time (ns).

    Raises
    ------
    WireError
        If `data` is too short or not CDR.

    """
    return _Cursor(data).time()
