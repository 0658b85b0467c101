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
Read rosbag2 MCAP bag directories, and ``dob-servo bag info``.

:class:`BagReader` opens a bag directory (or one ``.mcap`` file), checks it
(MCAP magic, summary, ``metadata.yaml``) and iterates its messages in log-time
order as raw CDR bytes. A split bag (``ros2 bag record --max-bag-size`` or
``--max-bag-duration``: several files listed in ``metadata.yaml``) reads as
one: topics and counts are summed over its files and the messages merged in
log-time order. Every problem is a :class:`BagError` whose one-line message
names the file and the problem.
"""

import argparse
from dataclasses import dataclass, field
import datetime
import heapq
import os
import re
import sys
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

from dob_servo.bag import offered_qos as qos_mod
from dob_servo.bag.errors import BagError
from dob_servo.bag.writer import METADATA_FILE
from mcap.exceptions import McapError
from mcap.reader import make_reader
import yaml

__all__ = ['BagReader', 'BagStatistics', 'check_mcap_file', 'file_order', 'info_main',
           'info_text', 'MCAP_MAGIC', 'metadata_record', 'read_metadata', 'resolve_bag',
           'run_cli', 'TopicInfo']

MCAP_MAGIC = b'\x89MCAP0\r\n'


@dataclass
class TopicInfo:
    """
    One recorded topic.

    Attributes
    ----------
    name : str
        Topic name.
    type : str
        Message type, ``pkg/msg/Type``.
    count : int
        Messages in the bag.
    channel_id : int
        MCAP channel id.
    offered_qos_profiles : list of dict
        Recorded publisher offers (rosbag2 v9 form).
    type_hash : str
        ``RIHS01_...`` or ``''``.
    serialization_format : str
        ``cdr``.

    """

    name: str
    type: str  # noqa: A003 - the rosbag2 field name
    count: int = 0
    channel_id: int = 0
    offered_qos_profiles: list = field(default_factory=list)
    type_hash: str = ''
    serialization_format: str = 'cdr'


@dataclass
class BagStatistics:
    """
    Message statistics of a bag, over all its files.

    Attributes
    ----------
    message_count : int
        Messages.
    message_start_time, message_end_time : int
        First and last log time (ns); 0 for an empty bag.
    chunk_count : int
        MCAP chunks.

    """

    message_count: int = 0
    message_start_time: int = 0
    message_end_time: int = 0
    chunk_count: int = 0


def read_metadata(bag_dir: str) -> dict[str, Any]:
    """
    Read and check ``metadata.yaml`` of a bag directory.

    Parameters
    ----------
    bag_dir : str
        Bag directory.

    Returns
    -------
    dict
        The ``rosbag2_bagfile_information`` mapping.

    Raises
    ------
    BagError
        If the file is missing or not rosbag2 metadata.

    """
    path = os.path.join(bag_dir, METADATA_FILE)
    try:
        with open(path, encoding='utf-8') as stream:
            content = yaml.safe_load(stream)
    except FileNotFoundError:
        raise BagError(f'{path}: no metadata.yaml (not a bag, or an unfinished one: '
                       f'run "dob-servo bag recover {bag_dir}")') from None
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as error:
        raise BagError(f'{path}: cannot read metadata ({_one_line(error)})') from None
    info = content.get('rosbag2_bagfile_information') if isinstance(content, dict) else None
    if not isinstance(info, dict):
        raise BagError(f'{path}: not rosbag2 metadata (no rosbag2_bagfile_information)')
    if info.get('storage_identifier') != 'mcap':
        storage = info.get('storage_identifier')
        raise BagError(f'{path}: storage {storage!r} is not supported (only mcap)')
    return info


def _one_line(error: BaseException) -> str:
    return ' '.join(str(error).split()) or type(error).__name__


def file_order(name: str) -> tuple[str, int, str]:
    """Sort key of a split bag's file names, by index: NAME_2.mcap before NAME_10.mcap."""
    match = re.match(r'^(.*)_(\d+)\.mcap$', name)
    return (match.group(1), int(match.group(2)), name) if match else (name, -1, name)


def resolve_bag(path: str) -> tuple[str, list[str]]:
    """
    Find the bag directory and its MCAP files.

    Parameters
    ----------
    path : str
        A bag directory, or an ``.mcap`` file.

    Returns
    -------
    tuple
        ``(bag_dir, mcap_paths)``: the files in the order of ``metadata.yaml``
        (without one: every ``.mcap`` file of the directory, by index).

    Raises
    ------
    BagError
        If there is no such file, a listed file is missing, or the directory
        holds no MCAP file.

    """
    if not os.path.exists(path):
        raise BagError(f'{path}: no such bag (file or directory not found)')
    if os.path.isfile(path):
        return os.path.dirname(os.path.abspath(path)), [path]
    meta_path = os.path.join(path, METADATA_FILE)
    if os.path.isfile(meta_path):
        info = read_metadata(path)
        files = info.get('relative_file_paths') or []
        if not isinstance(files, list) or not files:
            raise BagError(f'{meta_path}: lists no storage file')
        paths = [os.path.join(path, str(name)) for name in files]
        for mcap_path in paths:
            if not os.path.isfile(mcap_path):
                raise BagError(f'{mcap_path}: listed in metadata.yaml but missing')
        return path, paths
    candidates = sorted((n for n in os.listdir(path) if n.endswith('.mcap')), key=file_order)
    if not candidates:
        raise BagError(f'{path}: not a bag directory (no metadata.yaml, no .mcap file)')
    return path, [os.path.join(path, name) for name in candidates]


def check_mcap_file(mcap_path: str) -> None:
    """
    Check the MCAP magic at both ends of a file.

    Parameters
    ----------
    mcap_path : str
        File to check.

    Raises
    ------
    BagError
        If the file is not MCAP, or is truncated (no footer magic).

    """
    try:
        size = os.path.getsize(mcap_path)
        with open(mcap_path, 'rb') as stream:
            head = stream.read(len(MCAP_MAGIC))
            if size >= 2 * len(MCAP_MAGIC):
                stream.seek(size - len(MCAP_MAGIC))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        raise BagError(f'{mcap_path}: cannot read ({error.strerror})') from None
    if head != MCAP_MAGIC:
        raise BagError(f'{mcap_path}: not an MCAP file (bad magic)')
    if tail != MCAP_MAGIC:
        where = os.path.dirname(mcap_path) or '.'
        raise BagError(f'{mcap_path}: truncated MCAP file (no footer; the recorder was killed?'
                       f' run "dob-servo bag recover {where}")')


class BagReader:
    """
    Reader of a rosbag2 MCAP bag, one file or split; use it as a context manager.

    Parameters
    ----------
    path : str
        Bag directory (with ``metadata.yaml``) or one ``.mcap`` file.

    Attributes
    ----------
    bag_dir : str
        The bag directory.
    mcap_paths : list of str
        Its MCAP files, in order.
    metadata : dict
        ``metadata.yaml`` content (from the MCAP ``rosbag2`` record if the
        directory has none).
    topics : dict
        ``{name: TopicInfo}`` from the MCAP summaries, counts summed over files.
    statistics : BagStatistics
        Over all files.

    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.bag_dir, self.mcap_paths = resolve_bag(path)
        self.metadata: dict[str, Any] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.statistics = BagStatistics()
        self._streams: list[Any] = []
        self._readers: list[Any] = []

    @property
    def mcap_path(self) -> str:
        """
        Return the first MCAP file (the only one of an unsplit bag).

        Returns
        -------
        str
            Its path.

        """
        return self.mcap_paths[0]

    def open(self) -> 'BagReader':  # noqa: A003 - named like rosbags' readers
        """
        Open the MCAP files and read their summaries.

        Returns
        -------
        BagReader
            ``self``.

        """
        for mcap_path in self.mcap_paths:
            check_mcap_file(mcap_path)
        try:
            for mcap_path in self.mcap_paths:
                self._open_file(mcap_path)
        except BagError:
            self.close()
            raise
        if os.path.isfile(os.path.join(self.bag_dir, METADATA_FILE)):
            self.metadata = read_metadata(self.bag_dir)
        else:
            self.metadata = self._embedded_metadata()
        return self

    def _open_file(self, mcap_path: str) -> None:
        stream = open(mcap_path, 'rb')
        self._streams.append(stream)
        try:
            reader = make_reader(stream)
            header = reader.get_header()
            summary = reader.get_summary()
        except (McapError, ValueError, KeyError, EOFError, OSError) as error:
            raise BagError(f'{mcap_path}: unreadable MCAP ({_one_line(error)})') from None
        if summary is None or summary.statistics is None:
            raise BagError(f'{mcap_path}: MCAP file has no summary/statistics')
        if header.profile != 'ros2':
            raise BagError(f'{mcap_path}: MCAP profile is {header.profile!r}, not ros2')
        self._readers.append(reader)
        stats = summary.statistics
        total = self.statistics
        if stats.message_count:
            first = not total.message_count
            total.message_start_time = stats.message_start_time if first else min(
                total.message_start_time, stats.message_start_time)
            total.message_end_time = max(total.message_end_time, stats.message_end_time)
        total.message_count += stats.message_count
        total.chunk_count += stats.chunk_count
        counts = stats.channel_message_counts
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            type_name = schema.name if schema else ''
            known = self.topics.get(channel.topic)
            if known is None:
                self.topics[channel.topic] = TopicInfo(
                    name=channel.topic, type=type_name, count=counts.get(channel.id, 0),
                    channel_id=channel.id,
                    offered_qos_profiles=qos_mod.load_profiles(
                        channel.metadata.get('offered_qos_profiles')),
                    type_hash=channel.metadata.get('topic_type_hash', ''),
                    serialization_format=channel.message_encoding)
            elif known.type != type_name:
                raise BagError(f'{mcap_path}: topic {channel.topic} is {type_name}, but '
                               f'{known.type} in {os.path.basename(self.mcap_paths[0])}')
            else:
                known.count += counts.get(channel.id, 0)

    def _embedded_metadata(self) -> dict[str, Any]:
        found: dict[str, Any] = {}
        try:
            for reader in self._readers:
                for record in reader.iter_metadata():
                    if record.name == 'rosbag2' and 'serialized_metadata' in record.metadata:
                        found = yaml.safe_load(record.metadata['serialized_metadata']) or {}
        except (McapError, ValueError, yaml.YAMLError):
            return {}
        return found if isinstance(found, dict) else {}

    def metadata_record(self, name: str) -> Optional[dict[str, str]]:
        """
        Return the last MCAP Metadata record named `name` (of the last file that has one).

        Parameters
        ----------
        name : str
            Record name, e.g. ``dob_servo.parameters``.

        Returns
        -------
        dict of str to str or None
            Its content; None if the bag has no such record.

        Raises
        ------
        BagError
            If the bag is not open or its metadata records are unreadable.

        """
        if not self._readers:
            raise BagError(f'{self.mcap_path}: bag is not open')
        found = None
        for mcap_path, reader in zip(self.mcap_paths, self._readers):
            try:
                for record in reader.iter_metadata():
                    if record.name == name:
                        found = dict(record.metadata)
            except (McapError, ValueError, KeyError, EOFError) as error:
                raise BagError(f'{mcap_path}: unreadable metadata records '
                               f'({_one_line(error)})') from None
        return found

    def __enter__(self) -> 'BagReader':
        """Open the bag."""
        return self.open()

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        """Close the file."""
        self.close()

    def close(self) -> None:
        """Close the MCAP files."""
        for stream in self._streams:
            stream.close()
        self._streams = []
        self._readers = []

    @property
    def start_time(self) -> int:
        """
        First log time (ns).

        Returns
        -------
        int
            ``message_start_time`` of the MCAP statistics.

        """
        return self.statistics.message_start_time

    def require_topics(self, names: Iterable[str]) -> None:
        """
        Check that topics are in the bag.

        Parameters
        ----------
        names : iterable of str
            Topic names.

        Raises
        ------
        BagError
            Naming the bag and the first missing topic.

        """
        for name in names:
            if name not in self.topics:
                known = ', '.join(sorted(self.topics)) or 'none'
                raise BagError(f'{self.bag_dir}: bag has no topic {name} (topics: {known})')

    def messages(self, topics: Optional[Iterable[str]] = None
                 ) -> Iterator[tuple[str, int, bytes, int]]:
        """
        Iterate over messages in log-time order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (each must be in the bag); all if None.

        Yields
        ------
        tuple
            ``(topic, log_time_ns, data, publish_time_ns)``; ``data`` is the
            raw CDR bytes.

        Raises
        ------
        BagError
            For an unknown topic or a corrupt chunk.

        """
        if not self._readers:
            raise BagError(f'{self.mcap_path}: bag is not open')
        selected = None
        if topics is not None:
            selected = list(topics)
            self.require_topics(selected)
        streams = [self._file_messages(path, reader, selected)
                   for path, reader in zip(self.mcap_paths, self._readers)]
        if len(streams) == 1:
            yield from streams[0]
        else:
            # Stable: equal log times keep the files' order.
            yield from heapq.merge(*streams, key=lambda message: message[1])

    @staticmethod
    def _file_messages(mcap_path: str, reader: Any, selected: Optional[list[str]]
                       ) -> Iterator[tuple[str, int, bytes, int]]:
        try:
            for _, channel, message in reader.iter_messages(topics=selected,
                                                            log_time_order=True):
                yield channel.topic, message.log_time, message.data, message.publish_time
        except (McapError, ValueError, KeyError, EOFError) as error:
            raise BagError(f'{mcap_path}: corrupt MCAP data ({_one_line(error)})') from None


def metadata_record(bag: str, name: str) -> Optional[dict[str, str]]:
    """
    Return the last MCAP Metadata record named `name` of a bag.

    Parameters
    ----------
    bag : str
        Bag directory or ``.mcap`` file.
    name : str
        Record name.

    Returns
    -------
    dict of str to str or None
        Its content; None if the bag has no such record.

    """
    with BagReader(bag) as reader:
        return reader.metadata_record(name)


def _format_stamp(ns: int) -> str:
    stamp = datetime.datetime.fromtimestamp(ns // 1_000_000_000)
    return f'{stamp:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}.' \
        f'{ns % 1_000_000_000:09d})'


def _format_size(size: float) -> str:
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if size < 1024 or unit == 'GiB':
            return f'{size:.1f} {unit}' if unit != 'B' else f'{size} B'
        size /= 1024.0
    return f'{size} B'  # pragma: no cover


def info_text(bag: 'BagReader') -> str:
    """
    Format a ``ros2 bag info``-like summary.

    Parameters
    ----------
    bag : BagReader
        An open reader.

    Returns
    -------
    str
        The summary text.

    """
    size = sum(os.path.getsize(path) for path in bag.mcap_paths)
    stats = bag.statistics
    duration = (stats.message_end_time - stats.message_start_time) if stats.message_count else 0
    names = [os.path.basename(path) for path in bag.mcap_paths]
    lines = [
        f'Files:             {names[0]}',
        *(f'                   {name}' for name in names[1:]),
        f'Bag size:          {_format_size(size)}',
        'Storage id:        mcap',
        'ROS Distro:        ' + str(bag.metadata.get('ros_distro', '')),
        f'Duration:          {duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s',
    ]
    if stats.message_count:
        lines.append(f'Start:             {_format_stamp(stats.message_start_time)}')
        lines.append(f'End:               {_format_stamp(stats.message_end_time)}')
    lines.append(f'Messages:          {stats.message_count}')
    lines.append(f'Chunks:            {stats.chunk_count}')
    prefix = 'Topic information: '
    for topic in sorted(bag.topics.values(), key=lambda t: t.name):
        lines.append(f'{prefix}Topic: {topic.name} | Type: {topic.type} | Count: {topic.count}'
                     f' | Serialization Format: {topic.serialization_format}')
        prefix = ' ' * len(prefix)
    return '\n'.join(lines)


def run_cli(prog: str, argv: Optional[Sequence[str]],
            action: Callable[[Optional[Sequence[str]]], int]) -> int:
    """
    Run a bag command: user errors become one line on stderr and exit code 1.

    Parameters
    ----------
    prog : str
        Program name for messages.
    argv : list of str
        Arguments (without the program name).
    action : callable
        ``action(argv) -> int``; may raise :class:`BagError`.

    Returns
    -------
    int
        Exit code.

    """
    try:
        return action(argv)
    except BagError as error:
        print(f'{prog}: error: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def info_main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Print a ``ros2 bag info``-like summary of a bag (``dob-servo bag info BAG``).

    Parameters
    ----------
    argv : list of str, optional
        Arguments; ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 on success, 1 for a bad bag, 2 for bad arguments.

    """
    prog = 'dob-servo bag info'
    parser = argparse.ArgumentParser(prog=prog, description='Summarise a rosbag2 MCAP bag.')
    parser.add_argument('bag', help='bag directory or .mcap file')

    def action(args: Optional[Sequence[str]]) -> int:
        options = parser.parse_args(args)
        with BagReader(options.bag) as bag:
            print(info_text(bag))
        return 0

    return run_cli(prog, sys.argv[1:] if argv is None else argv, action)
