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
Recover (reindex) a bag whose recorder was killed: ``dob-servo bag recover``.

A recorder killed with SIGKILL leaves an MCAP file without summary and
footer, and no ``metadata.yaml``. Every chunk it completed is on disk. This
module reads the file record by record up to the last complete (and CRC
valid) chunk, writes a new, finalised MCAP file with those messages (same
schemas, channels with their metadata, compression) in place of the old
one, and writes ``metadata.yaml``. A complete MCAP file is only reindexed:
``metadata.yaml`` is rebuilt from it, the file is not touched.
"""

import argparse
import os
import shutil
from typing import Any, Optional, Sequence

from dob_servo.bag import qos as qos_mod
from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import MCAP_MAGIC, run_cli
from dob_servo.bag.writer import bag_metadata, BagWriter, METADATA_FILE, write_metadata_yaml
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
import yaml

__all__ = ['main', 'recover_bag', 'scan_mcap']


def _find_mcap(bag_dir: str) -> tuple[str, str]:
    if os.path.isfile(bag_dir) and bag_dir.endswith('.mcap'):
        return os.path.dirname(os.path.abspath(bag_dir)), os.path.basename(bag_dir)
    if not os.path.isdir(bag_dir):
        raise BagError(f'{bag_dir}: no such bag directory')
    names = sorted(n for n in os.listdir(bag_dir) if n.endswith('.mcap'))
    if not names:
        raise BagError(f'{bag_dir}: no .mcap file to recover')
    if len(names) > 1:
        listed = ', '.join(names)
        raise BagError(f'{bag_dir}: several .mcap files ({listed}); '
                       'only one-file bags are supported')
    return bag_dir, names[0]


class _Scan:
    """Everything readable in an MCAP file, in file order."""

    def __init__(self) -> None:
        self.header: Optional[Header] = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: list[tuple[int, int, bytes, int]] = []
        self.rosbag2: dict[str, Any] = {}
        self.compression = ''
        self.complete = False
        self.problem = ''


def scan_mcap(path: str) -> '_Scan':
    """
    Read an MCAP file up to its last complete, valid record.

    Parameters
    ----------
    path : str
        The MCAP file.

    Returns
    -------
    _Scan
        Header, schemas, channels, messages ``(channel_id, log_time, data,
        publish_time)``, the last ``rosbag2`` metadata, chunk compression,
        whether the file ended with a footer, and why reading stopped.

    Raises
    ------
    BagError
        If the file is not MCAP at all.

    """
    scan = _Scan()
    try:
        with open(path, 'rb') as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f'{path}: not an MCAP file (bad magic)')
            stream.seek(0)
            reader = StreamReader(stream, validate_crcs=True, emit_chunks=True)
            for record in reader.records:
                if isinstance(record, Chunk):
                    scan.compression = record.compression
                    for inner in breakup_chunk(record, validate_crc=True):
                        _take(scan, inner)
                    continue
                if isinstance(record, (DataEnd, Footer)):
                    scan.complete = isinstance(record, Footer) or scan.complete
                    if isinstance(record, Footer):
                        break
                    continue
                _take(scan, record)
    except BagError:
        raise
    except OSError as error:
        raise BagError(f'{path}: cannot read ({error.strerror})') from None
    except Exception as error:  # noqa: B902 - any parse failure ends the readable part
        scan.problem = ' '.join(str(error).split()) or type(error).__name__
    return scan


def _take(scan: '_Scan', record: Any) -> None:
    if isinstance(record, Header):
        scan.header = record
    elif isinstance(record, Schema):
        scan.schemas[record.id] = record
    elif isinstance(record, Channel):
        scan.channels[record.id] = record
    elif isinstance(record, Message):
        scan.messages.append((record.channel_id, record.log_time, record.data,
                              record.publish_time))
    elif isinstance(record, Metadata) and record.name == 'rosbag2':
        try:
            loaded = yaml.safe_load(record.metadata.get('serialized_metadata', '')) or {}
        except yaml.YAMLError:
            loaded = {}
        if isinstance(loaded, dict):
            scan.rosbag2 = loaded


def _topic_records(scan: '_Scan') -> dict[int, dict[str, Any]]:
    topics: dict[int, dict[str, Any]] = {}
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        topics[channel.id] = {
            'name': channel.topic, 'type': schema.name if schema else '',
            'serialization_format': channel.message_encoding,
            'offered_qos_profiles': qos_mod.load_profiles(
                channel.metadata.get('offered_qos_profiles')),
            'type_description_hash': channel.metadata.get('topic_type_hash', ''),
            'message_count': 0, 'first': None, 'last': None,
        }
    for channel_id, log_time, _, _ in scan.messages:
        record = topics.get(channel_id)
        if record is None:
            continue
        if record['first'] is None:
            record['first'] = log_time
        record['first'] = min(record['first'], log_time)
        record['last'] = log_time if record['last'] is None else max(record['last'], log_time)
        record['message_count'] += 1
    return topics


def recover_bag(bag_dir: str, keep_original: bool = False,
                chunk_size: int = 1024 * 1024) -> dict[str, Any]:
    """
    Restore a finalised MCAP file and ``metadata.yaml`` in a bag directory.

    Parameters
    ----------
    bag_dir : str
        The bag directory (or its ``.mcap`` file).
    keep_original : bool
        Keep a rewritten file as ``<name>.mcap.truncated``.
    chunk_size : int
        Chunk size (bytes) of a rewritten file.

    Returns
    -------
    dict
        ``messages``, ``topics`` ({name: count}), ``rewritten`` (bool),
        ``problem`` (why reading stopped, '' if complete) and ``mcap`` path.

    Raises
    ------
    BagError
        If there is no MCAP file, or nothing in it can be read.

    """
    bag_dir, name = _find_mcap(bag_dir)
    path = os.path.join(bag_dir, name)
    scan = scan_mcap(path)
    if scan.header is None:
        reason = scan.problem or 'empty file'
        raise BagError(f'{path}: no readable MCAP header ({reason})')
    if scan.header.profile not in ('ros2', ''):
        raise BagError(f'{path}: MCAP profile {scan.header.profile!r} is not ros2')
    previous = scan.rosbag2
    ros_distro = previous.get('ros_distro') or 'jazzy'
    custom = previous.get('custom_data') or {}
    topics = _topic_records(scan)
    if scan.complete:
        meta = bag_metadata(name, list(topics.values()), ros_distro=ros_distro,
                            custom_data=custom)
        write_metadata_yaml(bag_dir, meta)
        rewritten = False
    else:
        if keep_original:
            shutil.copy2(path, path + '.truncated')
        compression = {'zstd': 'zstd', 'lz4': 'lz4'}.get(scan.compression, 'none')
        meta_path = os.path.join(bag_dir, METADATA_FILE)
        if os.path.exists(meta_path):
            os.remove(meta_path)
        writer = BagWriter(bag_dir, compression=compression, chunk_size=chunk_size,
                           ros_distro=ros_distro, custom_data=custom, create_dir=False,
                           temp_suffix='.recovering', file_name=name)
        with writer:
            for channel_id in sorted(topics):
                topic = topics[channel_id]
                schema = scan.schemas.get(scan.channels[channel_id].schema_id)
                new_id = writer.add_topic(
                    topic['name'], topic['type'], topic['offered_qos_profiles'],
                    type_hash=topic['type_description_hash'],
                    definition=bytes(schema.data).decode('utf-8') if schema else '',
                    serialization_format=topic['serialization_format'])
                topic['new_id'] = new_id
            writer.write_many(
                (topics[c]['new_id'], t, d, p) for c, t, d, p in scan.messages if c in topics)
        rewritten = True
    return {
        'mcap': path, 'rewritten': rewritten, 'problem': scan.problem,
        'messages': sum(t['message_count'] for t in topics.values()),
        'topics': {t['name']: t['message_count'] for t in topics.values()},
    }


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``dob-servo bag recover BAG``: restore a bag after its recorder was killed.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (without the program name); ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 on success, 1 if the bag cannot be recovered, 2 for bad arguments.

    """
    import sys
    prog = 'dob-servo bag recover'
    parser = argparse.ArgumentParser(
        prog=prog, description='Finalise a bag whose recorder was killed and rebuild its '
        'metadata.yaml (a complete MCAP file is only reindexed).')
    parser.add_argument('bag', help='bag directory')
    parser.add_argument('--keep-original', action='store_true',
                        help='keep a rewritten MCAP file as <name>.mcap.truncated')

    def action(args: Optional[Sequence[str]]) -> int:
        options = parser.parse_args(args)
        result = recover_bag(options.bag, keep_original=options.keep_original)
        how = 'rewrote' if result['rewritten'] else 'reindexed'
        problem, path = result['problem'], result['mcap']
        detail = f' (read stopped at: {problem})' if problem else ''
        print(f'{prog}: {how} {path}: ' + str(result['messages']) + ' messages on '
              + str(len(result['topics'])) + f' topics{detail}')
        return 0

    return run_cli(prog, sys.argv[1:] if argv is None else argv, action)
