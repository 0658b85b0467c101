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
Several recorded runs in one MCAP file, each under a topic prefix, each timed from its start.

Every message of every run is copied as recorded (the same CDR bytes, schemas
and channel metadata) to the topic ``<prefix><topic>`` (``/pid/joint_states``).
Its original log time becomes its publish time (so the file keeps when each
message was recorded), and its log time becomes the time since its run's
start, by the step it belongs to: the ``header.stamp`` of a JointState, the ``clock`` of a
``/clock`` message, the ``t`` field of a state (``Float64MultiArray``); a
message without a step (``/servo/plant_stats``) keeps its distance to the
run's first stamped message. The run's start is its earliest step time, so
step k of every run lies at the same time in the file, whatever the runs'
wall-clock or simulated time. Viewers then overlay the runs on one time axis.

Each run is read once, in log-time order, and put in the new time's order
within :data:`REORDER_WINDOW_NS`; the runs are merged by the new time, so memory
does not grow with the runs' length. The file is written beside its final name and renamed when
complete.
"""

import heapq
import json
import os
from typing import Any, Iterator, Optional, Sequence

from dob_servo import __version__
from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import BagReader
from dob_servo.bag.writer import COMPRESSIONS, PROFILE, remove_if_present
from dob_servo.wire import cdr, topics
from dob_servo.wire.errors import WireError
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer

__all__ = ['COMBINED_RECORD', 'combine_runs', 'REORDER_WINDOW_NS', 'sample_time_ns']

#: The MCAP Metadata record naming the runs of a combined file: key ``runs``, a JSON
#: list of ``{prefix, source, start_ns, messages}`` (``start_ns``: the run's step time
#: that became 0).
COMBINED_RECORD = 'dob_servo.combined'
_LIBRARY = f'dob_servo {__version__} (combined runs, python mcap writer)'
_STAMPED = (topics.JOINT_STATE_TYPE, topics.CLOCK_TYPE)
#: Messages timed from their run's start: (ns, stream number, data, original log time ns).
_Timed = Iterator[tuple[int, int, bytes, int]]
#: How far (ns of step time) a run's messages may come out of order in its bag: a message
#: is written once every message within this time before it is (the recorder's backlog,
#: under load, is below 1 s).
REORDER_WINDOW_NS = 2_000_000_000


def sample_time_ns(type_name: str, data: bytes) -> Optional[int]:
    """
    Return the step time (ns) a message carries, or None.

    Parameters
    ----------
    type_name : str
        The message type, ``pkg/msg/Type``.
    data : bytes
        Its CDR bytes.

    Returns
    -------
    int or None
        ``header.stamp`` of a JointState, ``clock`` of a Clock, ``t`` (s, as ns)
        of a state labelled with a ``t`` field; None for another type or a
        message that does not decode.

    """
    try:
        if type_name in _STAMPED:
            return cdr.decode_clock(data)
        if type_name == topics.MULTI_ARRAY_TYPE:
            labels, values = cdr.decode_float64_multi_array(data)
            names = labels[0].split(',') if len(labels) == 1 else []
            if 't' in names and len(values) == len(names):
                return int(round(float(values[names.index('t')]) * 1e9))
    except WireError:
        return None
    return None


def _channels(mcap_paths: Sequence[str]) -> dict[str, tuple[Any, Any]]:
    """Return ``{topic: (channel, schema)}`` from the summaries of a bag's files."""
    found: dict[str, tuple[Any, Any]] = {}
    for path in mcap_paths:
        try:
            with open(path, 'rb') as stream:
                summary = make_reader(stream).get_summary()
        except (OSError, McapError, ValueError, EOFError) as error:
            raise BagError(f'{path}: unreadable MCAP ({error})') from None
        if summary is None:
            raise BagError(f'{path}: MCAP file has no summary')
        for channel in summary.channels.values():
            found.setdefault(channel.topic, (channel, summary.schemas.get(channel.schema_id)))
    return found


def _first(path: str, topic: str, type_name: str) -> tuple[Optional[int], int]:
    """Return ``(step time or None, log time)`` of a topic's first message in a bag."""
    with BagReader(path) as bag:
        for _, log_time, data, _ in bag.messages([topic]):
            return sample_time_ns(type_name, data), log_time
    raise BagError(f'{path}: no message on {topic}')  # pragma: no cover - counted above


def _reordered(items: _Timed, window: int) -> _Timed:
    """
    Yield `items` by their time, each once none within `window` (ns) of it can come before it.

    A message more than `window` older than one already seen keeps its place
    (the output stays complete, a little out of order there).
    """
    heap: list[tuple[int, int, int, bytes, int]] = []
    newest = None
    for order, (time_ns, number, data, log_time) in enumerate(items):
        heapq.heappush(heap, (time_ns, order, number, data, log_time))
        newest = time_ns if newest is None else max(newest, time_ns)
        while heap[0][0] < newest - window:
            done = heapq.heappop(heap)
            yield done[0], done[2], done[3], done[4]
    while heap:
        done = heapq.heappop(heap)
        yield done[0], done[2], done[3], done[4]


def _run_stream(prefix: str, path: str, first_number: int
                ) -> tuple[_Timed, dict[int, tuple[str, Any, Any]], dict[str, Any]]:
    """
    Read a run as one stream timed from its start.

    Returns
    -------
    tuple
        ``(stream, topics, record)``: the timed stream ``(ns, number, data)`` in
        time order, ``{number: (output topic, channel, schema)}``, and the run's
        entry of :data:`COMBINED_RECORD`.

    """
    with BagReader(path) as bag:
        infos = {name: info for name, info in bag.topics.items() if info.count}
        mcap_paths = list(bag.mcap_paths)
        log_start = bag.start_time
    channels = _channels(mcap_paths)
    firsts = [_first(path, name, info.type) for name, info in infos.items()
              if info.type in _STAMPED or info.type == topics.MULTI_ARRAY_TYPE]
    stamped = [(stamp, log_time) for stamp, log_time in firsts if stamp is not None]
    if stamped:
        start = min(stamp for stamp, _ in stamped)
        stamp, log_time = min(stamped, key=lambda item: item[1])
        offset = log_time - stamp  # log time minus step time, at the first stamped message
    else:
        start, offset = log_start, 0
    numbers = {name: number for number, name in enumerate(sorted(infos), first_number)}
    outputs = {numbers[name]: (prefix + name, *channels[name]) for name in infos}
    types = {name: info.type for name, info in infos.items()}

    def timed() -> _Timed:
        with BagReader(path) as bag:
            for name, log_time, data, _ in bag.messages():
                stamp = sample_time_ns(types[name], data)
                step = log_time - offset if stamp is None else stamp
                yield max(step - start, 0), numbers[name], data, log_time

    record = {'prefix': prefix, 'source': os.path.abspath(path), 'start_ns': start,
              'messages': sum(info.count for info in infos.values())}
    return _reordered(timed(), REORDER_WINDOW_NS), outputs, record


def combine_runs(runs: Sequence[tuple[str, str]], path: str, compression: str = 'zstd'
                 ) -> dict[str, int]:
    """
    Write the runs into one MCAP file, each under its prefix, timed from its start.

    Parameters
    ----------
    runs : sequence of (str, str)
        ``(topic prefix, bag)``: a prefix such as ``/pid`` (a ROS namespace) and a
        bag directory or ``.mcap`` file (split bags too).
    path : str
        The MCAP file to write (replaced if it exists: the caller decides).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.

    Returns
    -------
    dict
        Messages written per output topic.

    Raises
    ------
    BagError
        If a bag cannot be read or the file cannot be written.

    """
    streams: list[_Timed] = []
    outputs: dict[int, tuple[str, Any, Any]] = {}
    records: list[dict[str, Any]] = []
    for prefix, bag in runs:
        timed, named, record = _run_stream(prefix, bag, len(outputs))
        streams.append(timed)
        outputs.update(named)
        records.append(record)
    temporary = path + '.partial'
    counts: dict[str, int] = {}
    try:
        with open(temporary, 'wb') as output:
            writer = Writer(output, compression=COMPRESSIONS[compression])
            writer.start(profile=PROFILE, library=_LIBRARY)
            schema_ids: dict[tuple[str, bytes], int] = {}
            channel_ids: dict[int, int] = {}
            for time_ns, number, data, log_time in heapq.merge(*streams):
                channel_id = channel_ids.get(number)
                if channel_id is None:
                    topic, channel, schema = outputs[number]
                    key = (schema.name, schema.data)
                    if key not in schema_ids:
                        schema_ids[key] = writer.register_schema(schema.name, schema.encoding,
                                                                 schema.data)
                    channel_id = channel_ids[number] = writer.register_channel(
                        topic, channel.message_encoding, schema_ids[key],
                        dict(channel.metadata))
                    counts[topic] = 0
                writer.add_message(channel_id, time_ns, data, log_time)
                counts[outputs[number][0]] += 1
            writer.add_metadata(COMBINED_RECORD, {'runs': json.dumps(records)})
            writer.finish()
        os.replace(temporary, path)
    except OSError as error:
        remove_if_present(temporary)
        raise BagError(f'{error.filename or path}: cannot write ({error.strerror})') from None
    except BaseException:
        remove_if_present(temporary)
        raise
    return counts
