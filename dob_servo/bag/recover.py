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
valid) chunk and writes a new, finalised MCAP file with those messages (same
schemas, channels with their metadata, compression) and ``metadata.yaml``.
A complete MCAP file is only reindexed: copied as it is, with a rebuilt
``metadata.yaml``. A split bag is recovered file by file (each complete
one reindexed, a truncated one rewritten), under one ``metadata.yaml``
that lists them all.

The output goes beside the bag (``BAG.recovered/``) unless ``in_place``;
a non-empty output is refused unless ``overwrite``. Files are written under
temporary names (``*.recovering``, ``metadata.yaml.tmp``) and renamed once
complete, so a failure (a full disk) leaves the bag as it was and no
temporary file behind; a stale temporary file of a crashed run is replaced.
"""

import argparse
import os
import shutil
from typing import Any, Optional, Sequence

from dob_servo.bag import offered_qos as qos_mod
from dob_servo.bag.errors import BagError, OutputExistsError
from dob_servo.bag.reader import file_order, MCAP_MAGIC, run_cli
from dob_servo.bag.writer import bag_metadata, BagWriter, METADATA_FILE, RECOVERING_SUFFIX
from dob_servo.bag.writer import refuse_existing_output, remove_bag_files, remove_if_present
from dob_servo.bag.writer import write_metadata_yaml
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
import yaml

__all__ = ['default_output', 'main', 'recover_bag', 'scan_mcap']


def _find_mcaps(bag_dir: str) -> tuple[str, list[str]]:
    if os.path.isfile(bag_dir) and bag_dir.endswith('.mcap'):
        return os.path.dirname(os.path.abspath(bag_dir)), [os.path.basename(bag_dir)]
    if not os.path.isdir(bag_dir):
        raise BagError(f'{bag_dir}: no such bag directory')
    names = sorted((n for n in os.listdir(bag_dir) if n.endswith('.mcap')), key=file_order)
    if not names:
        raise BagError(f'{bag_dir}: no .mcap file to recover')
    return bag_dir, names


class _Scan:
    """Everything readable in an MCAP file, in file order."""

    def __init__(self) -> None:
        self.header: Optional[Header] = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: list[tuple[int, int, bytes, int]] = []
        self.rosbag2: dict[str, Any] = {}
        #: Other Metadata records (``dob_servo.parameters``...), copied to the recovered file.
        self.metadata: list[tuple[str, dict[str, str]]] = []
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
    elif isinstance(record, Metadata):
        scan.metadata.append((record.name, dict(record.metadata)))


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


def default_output(bag: str) -> str:
    """
    Return where ``bag recover`` writes by default: beside the original.

    Parameters
    ----------
    bag : str
        The bag directory, or its ``.mcap`` file.

    Returns
    -------
    str
        ``BAG.recovered`` for a directory, ``NAME.recovered`` beside a file
        ``NAME.mcap``.

    """
    path = os.path.normpath(bag)
    if os.path.isfile(path) and path.endswith('.mcap'):
        path = path[:-len('.mcap')]
    return path + '.recovered'


def _destination(bag_dir: str, output: Optional[str], in_place: bool,
                 overwrite: bool) -> str:
    if in_place:
        if output is not None:
            raise OutputExistsError('give either an output directory or --in-place, not both')
        return bag_dir
    if output is None:
        raise OutputExistsError('no output directory given')  # recover_bag always gives one
    if os.path.exists(output) and os.path.samefile(output, bag_dir):
        raise OutputExistsError(f'{output}: is the bag itself; --in-place replaces its file')
    refuse_existing_output(output, overwrite, '--overwrite')
    return output


def _write_recovered(scan: Any, topics: dict[int, dict[str, Any]], dest: str, name: str,
                     ros_distro: str, custom: Any, chunk_size: int) -> None:
    compression = {'zstd': 'zstd', 'lz4': 'lz4'}.get(scan.compression, 'none')
    writer = BagWriter(dest, compression=compression, chunk_size=chunk_size,
                       ros_distro=ros_distro, custom_data=custom, create_dir=False,
                       temp_suffix=RECOVERING_SUFFIX, file_name=name)
    try:
        writer.open()  # on a full disk even the header may fail: the file goes too
        for channel_id in sorted(topics):
            topic = topics[channel_id]
            schema = scan.schemas.get(scan.channels[channel_id].schema_id)
            new_id = writer.add_topic(
                topic['name'], topic['type'], topic['offered_qos_profiles'],
                type_hash=topic['type_description_hash'],
                definition=bytes(schema.data).decode('utf-8') if schema else '',
                serialization_format=topic['serialization_format'])
            topic['new_id'] = new_id
        for record_name, content in scan.metadata:
            writer.add_metadata(record_name, content)
        writer.write_many(
            (topics[c]['new_id'], t, d, p) for c, t, d, p in scan.messages if c in topics)
        writer.close()
    except BaseException:
        writer.discard()
        raise


def _copy_complete(path: str, dest: str, name: str, meta: dict[str, Any]) -> None:
    temp = os.path.join(dest, name + RECOVERING_SUFFIX)
    try:
        remove_if_present(temp)
        shutil.copyfile(path, temp)
        write_metadata_yaml(dest, meta)
        os.replace(temp, os.path.join(dest, name))
    except BaseException:
        remove_if_present(temp)
        raise


def _keep_copy(path: str, overwrite: bool) -> None:
    kept = path + '.truncated'
    if os.path.lexists(kept) and not overwrite:
        raise OutputExistsError(f'{kept}: exists, will not overwrite it; --overwrite '
                                'replaces it')
    temp = kept + RECOVERING_SUFFIX
    try:
        shutil.copy2(path, temp)
        os.replace(temp, kept)
    except BaseException:
        remove_if_present(temp)
        raise


def recover_bag(bag_dir: str, output: Optional[str] = None, in_place: bool = False,
                overwrite: bool = False, keep_original: bool = False,
                chunk_size: int = 1024 * 1024) -> dict[str, Any]:
    """
    Write a finalised MCAP file and ``metadata.yaml`` from a bag's readable part.

    Every file is written under a temporary name and renamed only once it is
    complete; on any failure the temporary file is removed and the original
    bag is left as it was.

    Parameters
    ----------
    bag_dir : str
        The bag directory (or its ``.mcap`` file).
    output : str, optional
        The bag directory to write; default :func:`default_output` (beside
        the original). Refused if it holds files, unless ``overwrite``.
    in_place : bool
        Replace the file (and ``metadata.yaml``) in the bag directory itself.
    overwrite : bool
        Write into a non-empty ``output``: its ``metadata.yaml`` and ``*.mcap``
        are replaced, other files stay.
    keep_original : bool
        With ``in_place``, keep a rewritten file as ``<name>.mcap.truncated``.
    chunk_size : int
        Chunk size (bytes) of a rewritten file.

    Returns
    -------
    dict
        ``messages``, ``topics`` ({name: count}), ``rewritten`` (bool),
        ``problem`` (why reading stopped, '' if complete), ``mcap`` (the file
        read) and ``output`` (the bag directory written).

    Raises
    ------
    OutputExistsError
        If the output holds files and neither ``overwrite`` nor ``in_place``.
    BagError
        If there is no MCAP file, nothing in it can be read, or the output
        cannot be written.

    """
    given = bag_dir
    bag_dir, names = _find_mcaps(given)
    if output is None and not in_place:
        output = default_output(given)
    dest = _destination(bag_dir, output, in_place, overwrite)
    scans = []
    for name in names:
        path = os.path.join(bag_dir, name)
        scan = scan_mcap(path)
        if scan.header is None:
            reason = scan.problem or 'empty file'
            raise BagError(f'{path}: no readable MCAP header ({reason})')
        if scan.header.profile not in ('ros2', ''):
            raise BagError(f'{path}: MCAP profile {scan.header.profile!r} is not ros2')
        scans.append((name, scan, _topic_records(scan)))
    previous = scans[-1][1].rosbag2 or scans[0][1].rosbag2
    ros_distro = previous.get('ros_distro') or 'jazzy'
    custom = previous.get('custom_data') or {}
    topics, files = _bag_records(scans)
    meta = bag_metadata(names[0], topics, ros_distro=ros_distro, custom_data=custom,
                        files=files)
    created = not os.path.isdir(dest)
    try:
        if created:
            os.makedirs(dest)
        for name, scan, file_topics in scans:
            path = os.path.join(bag_dir, name)
            if scan.complete and not in_place:
                _copy_complete(path, dest, name, meta)
            elif not scan.complete:
                if in_place and keep_original:
                    _keep_copy(path, overwrite)
                _write_recovered(scan, file_topics, dest, name, ros_distro, custom, chunk_size)
        write_metadata_yaml(dest, meta)
    except BaseException as error:
        if created and os.path.isdir(dest) and not os.listdir(dest):
            os.rmdir(dest)
        if isinstance(error, OSError):
            where = error.filename or dest
            raise BagError(f'{where}: cannot write ({error.strerror}); {bag_dir} is unchanged') \
                from None
        raise
    if not in_place:
        remove_bag_files(dest, keep=(*names, METADATA_FILE))
    problems = [f'{name}: {scan.problem}' for name, scan, _ in scans if scan.problem]
    return {
        'mcap': os.path.join(bag_dir, names[0]) if len(names) == 1 else bag_dir,
        'files': list(names), 'output': dest,
        'rewritten': any(not scan.complete for _, scan, _ in scans),
        'problem': problems[0] if len(scans) == 1 and problems else '; '.join(problems),
        'messages': sum(t['message_count'] for t in topics),
        'topics': {t['name']: t['message_count'] for t in topics},
    }


def _bag_records(scans: list[tuple[str, '_Scan', dict[int, dict[str, Any]]]]
                 ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Return the bag's topic records (summed over its files) and its file records."""
    topics: dict[str, dict[str, Any]] = {}
    files = []
    for name, _, file_topics in scans:
        counted = [t for t in file_topics.values() if t['message_count']]
        files.append({
            'path': name, 'message_count': sum(t['message_count'] for t in counted),
            'first': min((t['first'] for t in counted), default=None),
            'last': max((t['last'] for t in counted), default=None)})
        for topic in file_topics.values():
            known = topics.get(topic['name'])
            if known is None:
                topics[topic['name']] = {k: v for k, v in topic.items() if k != 'new_id'}
                continue
            known['message_count'] += topic['message_count']
            if topic['first'] is not None:
                known['first'] = topic['first'] if known['first'] is None else min(
                    known['first'], topic['first'])
                known['last'] = topic['last'] if known['last'] is None else max(
                    known['last'], topic['last'])
    return list(topics.values()), files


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
        0 on success, 1 if the bag cannot be recovered, 2 for bad arguments
        or an existing output that is not to be overwritten.

    """
    import sys
    prog = 'dob-servo bag recover'
    parser = argparse.ArgumentParser(
        prog=prog, description='Write a finalised copy of a bag whose recorder was killed, '
        'from every complete chunk, with a new metadata.yaml (a complete MCAP file is only '
        'reindexed). By default the copy goes beside the bag, to BAG.recovered/; the bag '
        'itself is never changed unless --in-place. Files are written under temporary names '
        'and renamed on success, so a failure leaves the bag as it was.')
    parser.add_argument('bag', help='bag directory (or its .mcap file)')
    parser.add_argument('-o', '--output', metavar='DIR',
                        help='bag directory to write (default: BAG.recovered beside BAG)')
    parser.add_argument('--overwrite', action='store_true',
                        help='write into an output directory that holds files: replace its '
                        'metadata.yaml and .mcap files, keep the others')
    parser.add_argument('--in-place', action='store_true',
                        help='replace the MCAP file and metadata.yaml in BAG itself')
    parser.add_argument('--keep-original', action='store_true',
                        help='with --in-place: keep a rewritten MCAP file as '
                        '<name>.mcap.truncated')

    def action(args: Optional[Sequence[str]]) -> int:
        options = parser.parse_args(args)
        try:
            result = recover_bag(options.bag, output=options.output,
                                 in_place=options.in_place, overwrite=options.overwrite,
                                 keep_original=options.keep_original)
        except OutputExistsError as error:
            print(f'{prog}: error: {error}', file=sys.stderr)
            return 2
        how = 'rewrote' if result['rewritten'] else 'reindexed'
        problem, path, output = result['problem'], result['mcap'], result['output']
        detail = f' (read stopped at: {problem})' if problem else ''
        print(f'{prog}: {how} {path} into {output}: ' + str(result['messages'])
              + ' messages on ' + str(len(result['topics'])) + f' topics{detail}')
        return 0

    return run_cli(prog, sys.argv[1:] if argv is None else argv, action)
