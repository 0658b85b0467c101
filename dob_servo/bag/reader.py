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
order as raw CDR bytes. Every problem is a :class:`BagError` whose one-line
message names the file and the problem.
"""

import argparse
from dataclasses import dataclass, field
import datetime
import os
import sys
from typing import Any, Callable, Iterable, Iterator, Optional, Sequence

from dob_servo.bag import offered_qos as qos_mod
from dob_servo.bag.errors import BagError
from dob_servo.bag.writer import METADATA_FILE
from mcap.exceptions import McapError
from mcap.reader import make_reader
import yaml

__all__ = ['BagReader', 'check_mcap_file', 'info_main', 'info_text', 'MCAP_MAGIC',
           'metadata_record', 'read_metadata', 'resolve_bag', 'run_cli', 'TopicInfo']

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


def resolve_bag(path: str) -> tuple[str, str]:
    """
    Find the bag directory and its MCAP file.

    Parameters
    ----------
    path : str
        A bag directory, or an ``.mcap`` file.

    Returns
    -------
    tuple of str
        ``(bag_dir, mcap_path)``.

    Raises
    ------
    BagError
        If there is no such file, or no MCAP file in the directory.

    """
    if not os.path.exists(path):
        raise BagError(f'{path}: no such bag (file or directory not found)')
    if os.path.isfile(path):
        return os.path.dirname(os.path.abspath(path)), path
    meta_path = os.path.join(path, METADATA_FILE)
    if os.path.isfile(meta_path):
        info = read_metadata(path)
        files = info.get('relative_file_paths') or []
        if len(files) != 1:
            raise BagError(f'{meta_path}: expected one storage file, found {len(files)}')
        mcap_path = os.path.join(path, files[0])
        if not os.path.isfile(mcap_path):
            raise BagError(f'{mcap_path}: listed in metadata.yaml but missing')
        return path, mcap_path
    candidates = sorted(n for n in os.listdir(path) if n.endswith('.mcap'))
    if not candidates:
        raise BagError(f'{path}: not a bag directory (no metadata.yaml, no .mcap file)')
    return path, os.path.join(path, candidates[0])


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
    Reader of a rosbag2 MCAP bag; use it as a context manager.

    Parameters
    ----------
    path : str
        Bag directory (with ``metadata.yaml``) or one ``.mcap`` file.

    Attributes
    ----------
    bag_dir : str
        The bag directory.
    mcap_path : str
        Its MCAP file.
    metadata : dict
        ``metadata.yaml`` content (from the MCAP ``rosbag2`` record if the
        directory has none).
    topics : dict
        ``{name: TopicInfo}`` from the MCAP summary.

    """

    def __init__(self, path: str) -> None:
        self.path = path
        self.bag_dir, self.mcap_path = resolve_bag(path)
        self.metadata: dict[str, Any] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.statistics: Any = None
        self._stream: Any = None
        self._reader: Any = None

    def open(self) -> 'BagReader':  # noqa: A003 - named like rosbags' readers
        """
        Open the MCAP file and read its summary.

        Returns
        -------
        BagReader
            ``self``.

        """
        check_mcap_file(self.mcap_path)
        self._stream = open(self.mcap_path, 'rb')
        try:
            self._reader = make_reader(self._stream)
            header = self._reader.get_header()
            summary = self._reader.get_summary()
        except (McapError, ValueError, KeyError, EOFError, OSError) as error:
            self.close()
            raise BagError(f'{self.mcap_path}: unreadable MCAP ({_one_line(error)})') from None
        if summary is None or summary.statistics is None:
            self.close()
            raise BagError(f'{self.mcap_path}: MCAP file has no summary/statistics')
        if header.profile != 'ros2':
            self.close()
            raise BagError(f'{self.mcap_path}: MCAP profile is {header.profile!r}, not ros2')
        self.statistics = summary.statistics
        counts = summary.statistics.channel_message_counts
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            self.topics[channel.topic] = TopicInfo(
                name=channel.topic, type=schema.name if schema else '',
                count=counts.get(channel.id, 0), channel_id=channel.id,
                offered_qos_profiles=qos_mod.load_profiles(
                    channel.metadata.get('offered_qos_profiles')),
                type_hash=channel.metadata.get('topic_type_hash', ''),
                serialization_format=channel.message_encoding)
        if os.path.isfile(os.path.join(self.bag_dir, METADATA_FILE)):
            self.metadata = read_metadata(self.bag_dir)
        else:
            self.metadata = self._embedded_metadata()
        return self

    def _embedded_metadata(self) -> dict[str, Any]:
        found: dict[str, Any] = {}
        try:
            for record in self._reader.iter_metadata():
                if record.name == 'rosbag2' and 'serialized_metadata' in record.metadata:
                    found = yaml.safe_load(record.metadata['serialized_metadata']) or {}
        except (McapError, ValueError, yaml.YAMLError):
            return {}
        return found if isinstance(found, dict) else {}

    def metadata_record(self, name: str) -> Optional[dict[str, str]]:
        """
        Return the last MCAP Metadata record named `name`.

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
        if self._reader is None:
            raise BagError(f'{self.mcap_path}: bag is not open')
        found = None
        try:
            for record in self._reader.iter_metadata():
                if record.name == name:
                    found = dict(record.metadata)
        except (McapError, ValueError, KeyError, EOFError) as error:
            raise BagError(f'{self.mcap_path}: unreadable metadata records '
                           f'({_one_line(error)})') from None
        return found

    def __enter__(self) -> 'BagReader':
        """Open the bag."""
        return self.open()

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        """Close the file."""
        self.close()

    def close(self) -> None:
        """Close the MCAP file."""
        if self._stream is not None:
            self._stream.close()
            self._stream = None
            self._reader = None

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
        if self._reader is None:
            raise BagError(f'{self.mcap_path}: bag is not open')
        selected = None
        if topics is not None:
            selected = list(topics)
            self.require_topics(selected)
        try:
            for _, channel, message in self._reader.iter_messages(
                    topics=selected, log_time_order=True):
                yield channel.topic, message.log_time, message.data, message.publish_time
        except (McapError, ValueError, KeyError, EOFError) as error:
            raise BagError(f'{self.mcap_path}: corrupt MCAP data ({_one_line(error)})') from None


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
    size = sum(os.path.getsize(os.path.join(bag.bag_dir, n)) for n in os.listdir(bag.bag_dir)
               if os.path.isfile(os.path.join(bag.bag_dir, n)))
    stats = bag.statistics
    duration = (stats.message_end_time - stats.message_start_time) if stats.message_count else 0
    lines = [
        f'Files:             {os.path.basename(bag.mcap_path)}',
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
