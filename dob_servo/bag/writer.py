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
Write rosbag2 (Jazzy, metadata version 9) MCAP bag directories.

A bag is a directory holding ``metadata.yaml`` and one ``<name>_0.mcap`` file,
or, split by size or duration as ``ros2 bag record --max-bag-size/--max-bag-duration``
splits, ``<name>_0.mcap``, ``<name>_1.mcap``, ..., each a complete MCAP file
laid out as rosbag2's MCAP storage plugin writes it: profile ``ros2``, one
``ros2msg`` schema per type with the complete definition text, one ``cdr``
channel per topic with ``offered_qos_profiles`` and ``topic_type_hash``
metadata, chunked and compressed records with message indexes, chunk
indexes and statistics in the summary, and an MCAP Metadata record named
``rosbag2`` holding the serialized bag metadata (written at open, like
``SequentialWriter::open``, and again at close).

Examples
--------
>>> with BagWriter('run1', compression='zstd') as bag:  # doctest: +SKIP
...     cid = bag.add_topic('/servo/command', 'sensor_msgs/msg/JointState')
...     bag.write(cid, 1_000_000, raw_cdr_bytes)

"""

import os
import time
from typing import Any, Iterable, Mapping, Optional, Sequence

from dob_servo import __version__
from dob_servo.bag import offered_qos as qos_mod
from dob_servo.bag import typedefs
from dob_servo.bag import yamlfmt
from dob_servo.bag.errors import BagError, OutputExistsError
from mcap.writer import CompressionType, Writer

__all__ = ['bag_metadata', 'BagWriter', 'COMPRESSIONS', 'LIBRARY', 'mcap_file_name',
           'METADATA_FILE', 'METADATA_TEMP_SUFFIX', 'METADATA_VERSION', 'NS_MAX',
           'prepare_bag_dir', 'PROFILE', 'RECOVERING_SUFFIX', 'refuse_existing_output',
           'remove_bag_files', 'remove_if_present', 'STORAGE_ID', 'write_metadata_yaml']

METADATA_FILE = 'metadata.yaml'
#: Suffix of the temporary file ``metadata.yaml`` is written to before its rename.
METADATA_TEMP_SUFFIX = '.tmp'
#: Suffix of the temporary MCAP file of ``bag recover`` (renamed on success).
RECOVERING_SUFFIX = '.recovering'
METADATA_VERSION = 9
STORAGE_ID = 'mcap'
PROFILE = 'ros2'
LIBRARY = f'dob_servo {__version__} (python mcap writer, rosbag2 jazzy layout)'
#: ``std::chrono::nanoseconds::max()``, rosbag2's start time of an empty bag.
NS_MAX = 9223372036854775807

COMPRESSIONS = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


class _UnbufferedFile:
    """
    A binary file the MCAP writer writes straight to the OS.

    The MCAP writer already gathers each chunk into one ``write``; passing
    the file unbuffered makes every finished chunk reach the file at once, so
    a killed recorder leaves all complete chunks on disk.
    """

    def __init__(self, path: str) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def sync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def mcap_file_name(bag_dir: str, index: int = 0) -> str:
    """
    Return the name of an MCAP file of a bag directory.

    Parameters
    ----------
    bag_dir : str
        Bag directory path.
    index : int
        Position of the file in a split bag, from 0.

    Returns
    -------
    str
        ``<basename>_<index>.mcap``, as rosbag2 names its files.

    """
    base = os.path.basename(os.path.normpath(bag_dir))
    return f'{base}_{index}.mcap'


def bag_metadata(relative_file: str, topics: Sequence[Mapping[str, Any]],
                 compression_format: str = '', ros_distro: str = 'jazzy',
                 custom_data: Optional[Mapping[str, str]] = None,
                 files: Optional[Sequence[Mapping[str, Any]]] = None) -> dict[str, Any]:
    """
    Build rosbag2's ``BagMetadata`` (version 9) as an ordered dict.

    Parameters
    ----------
    relative_file : str
        The MCAP file name inside the bag directory.
    topics : list of dict
        Per topic: ``name``, ``type``, ``serialization_format``,
        ``offered_qos_profiles`` (list of dict), ``type_description_hash``,
        ``message_count``, ``first`` and ``last`` log times (ns, or None).
    compression_format : str
        rosbag2 file/message compression; ``''`` for MCAP chunk compression.
    ros_distro : str
        ROS distribution name.
    custom_data : dict, optional
        Free key-value strings.
    files : list of dict, optional
        The files of a split bag, in order: per file ``path``,
        ``message_count`` and ``first``/``last`` log times (ns, or None);
        `relative_file` is then unused. None: one file holding every message.

    Returns
    -------
    dict
        Keys in rosbag2's order, as ``convert<BagMetadata>::encode`` emits.

    """
    firsts = [t['first'] for t in topics if t.get('first') is not None]
    lasts = [t['last'] for t in topics if t.get('last') is not None]
    start = min(firsts) if firsts else NS_MAX
    duration = (max(lasts) - start) if firsts else 0
    count = sum(t['message_count'] for t in topics)
    if files is None:
        file_entries = [_file_entry(relative_file, start, duration, count)]
    else:
        file_entries = [
            _file_entry(f['path'], f['first'] if f.get('first') is not None else NS_MAX,
                        (f['last'] - f['first']) if f.get('first') is not None else 0,
                        f['message_count']) for f in files]
    entries = []
    for topic in topics:
        entries.append({
            'topic_metadata': {
                'name': topic['name'],
                'type': topic['type'],
                'serialization_format': topic.get('serialization_format', 'cdr'),
                'offered_qos_profiles': list(topic.get('offered_qos_profiles', [])),
                'type_description_hash': topic.get('type_description_hash', ''),
            },
            'message_count': topic['message_count'],
        })
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_ID,
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': count,
        'topics_with_message_count': entries,
        'compression_format': compression_format,
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in file_entries],
        'files': file_entries,
        'custom_data': dict(custom_data or {}),
        'ros_distro': ros_distro,
    }


def _file_entry(path: str, start: int, duration: int, count: int) -> dict[str, Any]:
    return {'path': path, 'starting_time': {'nanoseconds_since_epoch': start},
            'duration': {'nanoseconds': duration}, 'message_count': count}


def write_metadata_yaml(bag_dir: str, metadata: Mapping[str, Any]) -> None:
    """
    Write ``metadata.yaml`` atomically (temporary file, then rename).

    Parameters
    ----------
    bag_dir : str
        Bag directory.
    metadata : dict
        From :func:`bag_metadata`.

    """
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + METADATA_TEMP_SUFFIX
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(yamlfmt.dump({'rosbag2_bagfile_information': metadata}) + '\n')
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        remove_if_present(tmp)
        raise


def remove_if_present(path: str) -> None:
    """
    Remove a file if it exists.

    Parameters
    ----------
    path : str
        The file.

    """
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


def _is_temp_file(name: str) -> bool:
    # Only a writer that died leaves these; they are replaced without asking.
    return name == METADATA_FILE + METADATA_TEMP_SUFFIX or name.endswith(
        '.mcap' + RECOVERING_SUFFIX)


def _is_bag_file(name: str) -> bool:
    # What a bag writer writes, and ``overwrite`` may replace.
    return name == METADATA_FILE or name.endswith('.mcap') or _is_temp_file(name)


def refuse_existing_output(bag_dir: str, overwrite: bool, how_to_allow: str) -> bool:
    """
    Refuse an existing, non-empty output directory unless asked to overwrite.

    Parameters
    ----------
    bag_dir : str
        The output bag directory.
    overwrite : bool
        Allow writing into a directory that holds files.
    how_to_allow : str
        The option that allows it, for the message (e.g. ``--overwrite``).

    Returns
    -------
    bool
        Whether the directory exists.

    Raises
    ------
    OutputExistsError
        If the path is not a directory, or holds anything but the writers'
        temporary files and ``overwrite`` is false.

    """
    if os.path.lexists(bag_dir) and not os.path.isdir(bag_dir):
        raise OutputExistsError(f'{bag_dir}: exists and is not a directory, will not '
                                'replace it')
    if not os.path.isdir(bag_dir):
        return False
    held = sorted(n for n in os.listdir(bag_dir) if not _is_temp_file(n))
    if held and not overwrite:
        raise OutputExistsError(
            f'{bag_dir}: bag directory already exists and is not empty (holds {held[0]}), '
            f'will not overwrite it; {how_to_allow} replaces its bag files and keeps the rest')
    return True


def remove_bag_files(bag_dir: str, keep: Sequence[str] = ()) -> None:
    """
    Remove the bag files of a directory, nothing else.

    Parameters
    ----------
    bag_dir : str
        Bag directory: its ``metadata.yaml``, ``*.mcap`` and temporary files go,
        other files and sub-directories stay.
    keep : sequence of str
        File names not to remove.

    """
    for name in os.listdir(bag_dir):
        path = os.path.join(bag_dir, name)
        if _is_bag_file(name) and name not in keep and not os.path.isdir(path):
            remove_if_present(path)


def prepare_bag_dir(bag_dir: str, overwrite: bool = False) -> None:
    """
    Create a bag directory, or take an existing empty one.

    Parameters
    ----------
    bag_dir : str
        Directory to create.
    overwrite : bool
        Write into an existing directory that holds files: its bag files
        (``metadata.yaml``, ``*.mcap``) are removed, every other file stays.

    Raises
    ------
    BagError
        If the path exists and is not empty and ``overwrite`` is false
        (:class:`OutputExistsError`), or it cannot be created.

    """
    how = 'overwrite (the recorder: -p overwrite:=true)'
    if refuse_existing_output(bag_dir, overwrite, how):
        remove_bag_files(bag_dir)
        return
    try:
        os.makedirs(bag_dir)
    except OSError as error:
        raise BagError(f'{bag_dir}: cannot create bag directory ({error.strerror})') from None


class BagWriter:
    """
    Writer of a rosbag2 MCAP bag directory; use it as a context manager.

    Parameters
    ----------
    path : str
        Bag directory to create.
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunk_size : int
        Uncompressed chunk size (bytes) at which a chunk is closed.
    chunk_period : float
        Age (s, monotonic clock) at which the open chunk is closed whatever
        its size: :meth:`write_many` and :meth:`close_chunk_if_due` close it,
        so a killed writer loses at most about this long of messages; 0
        closes on size only.
    overwrite : bool
        Write into an existing directory that holds files, replacing its bag
        files (:func:`prepare_bag_dir`); false refuses it.
    ros_distro : str, optional
        Stored in the metadata; default ``$ROS_DISTRO`` or ``jazzy``.
    custom_data : dict, optional
        Stored as rosbag2 ``custom_data``.
    create_dir : bool
        Create the bag directory (refusing a non-empty one unless
        ``overwrite``); False writes into an existing directory (recovery).
    temp_suffix : str
        If set, the MCAP file is written as ``<name>_0.mcap<temp_suffix>``
        (a stale one is replaced) and renamed to its final name on close,
        after ``metadata.yaml``; :meth:`discard` removes it (recovery
        replaces a file so).
    file_name : str, optional
        MCAP file name inside the directory; default ``<basename>_0.mcap``.
    max_bag_size : int
        Size (bytes) at which the open file is finished and the next one,
        ``<basename>_<n+1>.mcap``, begun (``ros2 bag record --max-bag-size``);
        0: never split on size.
    max_bag_duration : float
        Log-time span (s) of a file at which the next one is begun
        (``--max-bag-duration``); 0: never split on duration.

    Notes
    -----
    Not thread safe: call it from one thread (the recorder's disk thread).
    A closed chunk is written with one ``write`` to the unbuffered file, so
    it is in the OS page cache, which outlives the process (a SIGKILL loses
    only the open chunk); the file is fsynced once, at :meth:`close`, not
    per chunk (a power loss may lose what the OS has not written back).
    A split bag's files are each finished (summary, fsync) as they close, and
    ``metadata.yaml`` is rewritten then, listing them and the file now open,
    so a SIGKILL loses at most the open chunk of the last file.

    """

    def __init__(self, path: str, compression: str = 'zstd', chunk_size: int = 1024 * 1024,
                 chunk_period: float = 0.0, overwrite: bool = False,
                 ros_distro: Optional[str] = None,
                 custom_data: Optional[Mapping[str, str]] = None, create_dir: bool = True,
                 temp_suffix: str = '', file_name: Optional[str] = None,
                 max_bag_size: int = 0, max_bag_duration: float = 0.0) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f'{path}: unknown compression {compression!r} '
                           '(use one of ' + ', '.join(COMPRESSIONS) + ')')
        if int(chunk_size) <= 0:
            raise BagError(f'{path}: chunk_size must be positive, got {chunk_size}')
        if not float(chunk_period) >= 0.0:
            raise BagError(f'{path}: chunk_period must be >= 0 s, got {chunk_period}')
        if not int(max_bag_size) >= 0:
            raise BagError(f'{path}: max_bag_size must be >= 0 bytes, got {max_bag_size}')
        if not float(max_bag_duration) >= 0.0:
            raise BagError(f'{path}: max_bag_duration must be >= 0 s, got {max_bag_duration}')
        if file_name is not None and (max_bag_size or max_bag_duration):
            raise BagError(f'{path}: a bag written to a named file ({file_name}) is not split')
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(round(float(max_bag_duration) * 1e9))
        self.path = path
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.chunk_period = float(chunk_period)
        #: Monotonic time (s) of the first message of the open chunk; None: no open chunk.
        self._chunk_opened: Optional[float] = None
        self.overwrite = overwrite
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy'
        self.custom_data = dict(custom_data or {})
        self.file_name = file_name or mcap_file_name(path)
        self.create_dir = create_dir
        self.temp_suffix = temp_suffix
        self._stream: Any = None
        self._writer: Any = None
        self._schemas: dict[str, int] = {}
        self._definitions: dict[str, bytes] = {}
        self._topics: dict[str, dict[str, Any]] = {}
        self._by_channel: dict[int, dict[str, Any]] = {}
        self._closed = False
        #: The finished files of a split bag and the open one (its counts as they stand).
        self._files: list[dict[str, Any]] = [self._file_record(self.file_name)]

    # -- life cycle ---------------------------------------------------------
    def open(self) -> 'BagWriter':  # noqa: A003 - named like rosbags' writers
        """
        Create the directory and the MCAP file, and write header and metadata.

        Returns
        -------
        BagWriter
            ``self``.

        """
        if self.create_dir:
            prepare_bag_dir(self.path, self.overwrite)
        self._start_file()
        return self

    @staticmethod
    def _file_record(name: str) -> dict[str, Any]:
        return {'path': name, 'message_count': 0, 'first': None, 'last': None}

    def _start_file(self) -> None:
        """Create the open file (``self.file_name``) and write its header and metadata."""
        target = os.path.join(self.path, self.file_name + self.temp_suffix)
        try:
            if self.temp_suffix:
                remove_if_present(target)
            self._stream = _UnbufferedFile(target)
        except OSError as error:
            raise BagError(f'{target}: cannot create ({error.strerror})') from None
        self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                              compression=COMPRESSIONS[self.compression])
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._write_metadata_record()

    def _keep_unchunked_records(self) -> None:
        """
        Write the schemas and channels to the data section if the open chunk has no message.

        mcap's writer drops a chunk without messages, and with it the schemas and
        channels registered since the last chunk: the summary would then name
        channels the data section lacks (``mcap doctor`` fails a bag with a topic
        that got no message). Identical repeats of these records are valid MCAP.
        """
        writer = self._writer
        chunk = getattr(writer, '_Writer__chunk_builder', None)
        if chunk is None or chunk.num_messages or not chunk.count:
            return
        records = getattr(writer, '_Writer__record_builder')
        for schema in getattr(writer, '_Writer__schemas').values():
            schema.write(records)
        for channel in getattr(writer, '_Writer__channels').values():
            channel.write(records)

    def _finish_file(self) -> None:
        """Write the open file's summary and final metadata record; fsync and close it."""
        try:
            self._keep_unchunked_records()
            self._write_metadata_record()
            self._writer.finish()
            self._stream.sync()
        finally:
            self._stream.close()

    def _rename_temp(self) -> None:
        if self.temp_suffix:
            final = os.path.join(self.path, self.file_name)
            os.replace(final + self.temp_suffix, final)

    def _split_due(self) -> bool:
        current = self._files[-1]
        if self.max_bag_size and self._stream.tell() >= self.max_bag_size:
            return True
        return bool(self.max_bag_duration_ns and current['first'] is not None
                    and current['last'] - current['first'] >= self.max_bag_duration_ns)

    def split(self) -> str:
        """
        Finish the open file and begin the next one, with the same schemas and channels.

        Channel ids stay valid: the next file registers the schemas and
        channels in the same order, and MCAP numbers them from 1 in that order.

        Returns
        -------
        str
            The name of the file now open.

        """
        if self._writer is None or self._closed:
            raise BagError(f'{self.path}: bag is not open')
        self._finish_file()
        self._rename_temp()
        self.file_name = mcap_file_name(self.path, len(self._files))
        self._files.append(self._file_record(self.file_name))
        write_metadata_yaml(self.path, self.metadata())
        self._start_file()
        self._chunk_opened = None
        schema_ids = {}
        for type_name, old_id in self._schemas.items():
            text = self._definitions[type_name]
            schema_ids[type_name] = self._writer.register_schema(type_name, 'ros2msg', text)
            if schema_ids[type_name] != old_id:  # pragma: no cover - mcap numbers in order
                raise BagError(f'{self.path}: schema ids moved across files')
        for record in self._topics.values():
            channel_id = self._writer.register_channel(
                topic=record['name'], message_encoding=record['serialization_format'],
                schema_id=schema_ids[record['type']],
                metadata={'offered_qos_profiles': qos_mod.dump_profiles(
                    record['offered_qos_profiles']),
                    'topic_type_hash': record['type_description_hash']})
            if channel_id != record['channel_id']:  # pragma: no cover - as above
                raise BagError(f'{self.path}: channel ids moved across files')
        return self.file_name

    @property
    def files(self) -> list[str]:
        """
        Return the names of the bag's MCAP files so far, the open one last.

        Returns
        -------
        list of str
            File names inside the bag directory.

        """
        return [f['path'] for f in self._files]

    def __enter__(self) -> 'BagWriter':
        """Open the bag."""
        return self.open()

    def __exit__(self, exc_type: object, exc: object, traceback: object) -> None:
        """Finalise the bag (summary, indexes, metadata.yaml), also on error."""
        self.close()

    @property
    def topics(self) -> dict[str, dict[str, Any]]:
        """
        Topic records, ``{name: dict}`` with counts and first/last log times.

        Returns
        -------
        dict
            Keys ``name``, ``type``, ``channel_id``, ``message_count``...

        """
        return self._topics

    def metadata(self) -> dict[str, Any]:
        """
        Return the bag metadata as it stands.

        Returns
        -------
        dict
            rosbag2 ``BagMetadata`` (version 9).

        """
        return bag_metadata(self.file_name, list(self._topics.values()),
                            ros_distro=self.ros_distro, custom_data=self.custom_data,
                            files=self._files)

    def _write_metadata_record(self) -> None:
        serialized = yamlfmt.dump(self.metadata()) + '\n'
        self._writer.add_metadata('rosbag2', {'serialized_metadata': serialized})

    def close(self) -> None:
        """Write the summary, the final metadata record and ``metadata.yaml``."""
        if self._writer is None or self._closed:
            return
        self._closed = True
        self._finish_file()
        write_metadata_yaml(self.path, self.metadata())
        self._rename_temp()

    def discard(self) -> None:
        """Close the file unfinished and remove it if it is the temporary one."""
        self._closed = True
        if self._stream is not None:
            self._stream.close()
        if self.temp_suffix:
            remove_if_present(os.path.join(self.path, self.file_name + self.temp_suffix))

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """
        Write an MCAP Metadata record (a named string-to-string map).

        rosbag2 reads only its own ``rosbag2`` record and ignores any other, so
        the bag stays rosbag2-compatible.

        Parameters
        ----------
        name : str
            Record name, e.g. ``dob_servo.parameters``; not ``rosbag2``.
        data : dict of str to str
            The record's content.

        Raises
        ------
        BagError
            If the bag is not open, the name is ``rosbag2`` or empty, or a key
            or value is not a string.

        """
        if self._writer is None or self._closed:
            raise BagError(f'{self.path}: bag is not open')
        if not name or name == 'rosbag2':
            raise BagError(f'{self.path}: metadata name {name!r} is reserved or empty')
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise BagError(f'{self.path}: metadata {name!r} must map strings to strings')
        self._writer.add_metadata(name, dict(data))

    # -- topics and messages ------------------------------------------------
    def add_topic(self, name: str, type_name: str,
                  offered_qos_profiles: Sequence[Mapping[str, Any]] = (),
                  type_hash: Optional[str] = None, definition: Optional[str] = None,
                  serialization_format: str = 'cdr') -> int:
        """
        Register a topic (schema once per type, one channel per topic).

        Parameters
        ----------
        name : str
            Topic name, e.g. ``/clock``.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos_profiles : list of dict
            Publishers' offers, from :func:`dob_servo.bag.offered_qos.profile_to_dict`.
        type_hash : str, optional
            ``RIHS01_...``; looked up from the installed type if None.
        definition : str, optional
            Complete ``ros2msg`` text; built from the installed ``.msg`` if None.
        serialization_format : str
            Message encoding, ``cdr``.

        Returns
        -------
        int
            The channel id, for :meth:`write`.

        """
        if name in self._topics:
            return self._topics[name]['channel_id']
        if self._writer is None:
            raise BagError(f'{self.path}: bag is not open')
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definition if definition is not None else \
                typedefs.message_definition(type_name)
            schema_id = self._writer.register_schema(type_name, 'ros2msg', text.encode())
            self._schemas[type_name] = schema_id
            self._definitions[type_name] = text.encode()
        if type_hash is None:
            type_hash = typedefs.type_hash(type_name)
        profiles = list(offered_qos_profiles)
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=serialization_format, schema_id=schema_id,
            metadata={'offered_qos_profiles': qos_mod.dump_profiles(profiles),
                      'topic_type_hash': type_hash})
        record = {
            'name': name, 'type': type_name, 'serialization_format': serialization_format,
            'offered_qos_profiles': profiles, 'type_description_hash': type_hash,
            'message_count': 0, 'first': None, 'last': None, 'channel_id': channel_id,
        }
        self._topics[name] = record
        self._by_channel[channel_id] = record
        return channel_id

    def write(self, channel_id: int, log_time: int, data: bytes, publish_time: int = 0) -> None:
        """
        Append one serialized message.

        Parameters
        ----------
        channel_id : int
            From :meth:`add_topic`.
        log_time : int
            Receive time (ns).
        data : bytes
            CDR bytes, as received.
        publish_time : int
            Source time stamp (ns), 0 if unknown.

        """
        self.write_many(((channel_id, log_time, data, publish_time),))

    def write_many(self, batch: Iterable[tuple[int, int, bytes, int]]) -> None:
        """
        Append many messages; faster than calling :meth:`write` per message.

        Parameters
        ----------
        batch : list of tuple
            ``(channel_id, log_time, data, publish_time)`` in log-time order.

        """
        add = self._writer.add_message
        by_channel = self._by_channel
        written_before = self._stream.tell()
        added = 0
        splits = bool(self.max_bag_size or self.max_bag_duration_ns)
        current = self._files[-1]
        for channel_id, log_time, data, publish_time in batch:
            record = by_channel[channel_id]
            if record['first'] is None:
                record['first'] = log_time
            record['last'] = log_time
            record['message_count'] += 1
            if current['first'] is None:
                current['first'] = log_time
            current['last'] = log_time
            current['message_count'] += 1
            add(channel_id, log_time, data, publish_time)
            added += 1
            if splits and self._split_due():
                self.split()
                add = self._writer.add_message
                current = self._files[-1]
                written_before = self._stream.tell()
        if not added:
            return
        now = time.monotonic()
        if self._chunk_opened is None or self._stream.tell() != written_before:
            # A chunk closed on size within this batch: the open one began in it.
            self._chunk_opened = now
        self.close_chunk_if_due(now)

    def close_chunk_if_due(self, now: Optional[float] = None) -> bool:
        """
        Close the open chunk if it is `chunk_period` old (the file then holds it whole).

        Parameters
        ----------
        now : float, optional
            ``time.monotonic()`` (s), taken if None.

        Returns
        -------
        bool
            Whether a chunk was closed.

        """
        opened = self._chunk_opened
        if opened is None or self.chunk_period <= 0.0 or self._closed:
            return False
        if (time.monotonic() if now is None else now) - opened < self.chunk_period:
            return False
        self._writer.flush()
        self._chunk_opened = None
        return True
