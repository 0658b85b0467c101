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
Split bags: several MCAP files under one ``metadata.yaml``, as rosbag2 writes them.

References are independent of the package's reader: rosbag2's own test bag
``wbag`` (``rosbag2_py/test/resources/mcap/wbag``, 5 files, 6074 messages,
Apache-2.0, copied into ``test/resources/rosbag2/wbag``), its
``metadata.yaml`` counts, the ``mcap`` library's reader per file, and
rosbags' rosbag2 reader.
"""

import json
import os
from pathlib import Path
import shutil

from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import BagReader, check_mcap_file, info_text
from dob_servo.bag.recover import recover_bag
from dob_servo.bag.writer import BagWriter
from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.report import cli as report_cli
from dob_servo.report.synthetic import write_result_bag
from mcap.reader import make_reader
import pytest
import yaml

WBAG = Path(__file__).parent / 'resources' / 'rosbag2' / 'wbag'
STEPS = 3000


def wbag_metadata():
    """Return rosbag2's own metadata.yaml of wbag."""
    with open(WBAG / 'metadata.yaml', encoding='utf-8') as stream:
        return yaml.safe_load(stream)['rosbag2_bagfile_information']


def mcap_messages(paths):
    """Return every message of the files as (topic, log_time, data), read by the mcap library."""
    out = []
    for path in paths:
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages():
                out.append((channel.topic, message.log_time, bytes(message.data)))
    return out


def file_layout(path):
    """Return (offset where the summary begins, the chunks' start offsets) of an MCAP file."""
    from mcap.records import Footer
    from mcap.stream_reader import StreamReader
    with open(path, 'rb') as stream:
        summary = make_reader(stream).get_summary()
    with open(path, 'rb') as stream:
        footer = [r for r in StreamReader(stream).records if isinstance(r, Footer)][0]
    return footer.summary_start, sorted(c.chunk_start_offset for c in summary.chunk_indexes)


def test_wbag_reads_as_one_bag():
    """Counts per topic equal rosbag2's metadata.yaml; messages are those of its 5 files."""
    info = wbag_metadata()
    expected = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
    with BagReader(str(WBAG)) as bag:
        assert len(bag.mcap_paths) == 5, f'files read: {bag.mcap_paths}'
        counts = {name: topic.count for name, topic in bag.topics.items()}
        assert counts == expected, f'topic counts {counts}, metadata.yaml {expected}'
        assert bag.statistics.message_count == info['message_count'] == 6074, \
            f'{bag.statistics.message_count} messages, metadata.yaml says 6074'
        read = [(topic, log_time, bytes(data)) for topic, log_time, data, _ in bag.messages()]
        text = info_text(bag)
    times = [log_time for _, log_time, _ in read]
    assert times == sorted(times), 'messages of a split bag are not in log-time order'
    reference = mcap_messages(WBAG / name for name in info['relative_file_paths'])
    assert sorted(read) == sorted(reference), \
        f'{len(read)} messages read, the mcap library reads {len(reference)} from the files'
    for name in info['relative_file_paths']:
        assert name in text, f'bag info does not list {name}:\n{text}'


def test_wbag_topic_selection_and_its_one_file():
    """A topic subset counts the same; one file alone reads as a bag of its own."""
    with BagReader(str(WBAG)) as bag:
        only = list(bag.messages(['AAA']))
        count = bag.topics['AAA'].count
    assert len(only) == count == 804, f'{len(only)} AAA messages, metadata.yaml 804'
    with BagReader(str(WBAG / 'wbag_0.mcap')) as first:
        assert first.mcap_paths == [str(WBAG / 'wbag_0.mcap')], first.mcap_paths
        assert first.statistics.message_count == len(mcap_messages([WBAG / 'wbag_0.mcap'])), \
            'one file of the split bag does not read as itself'


@pytest.fixture(scope='module')
def sine_run():
    """Return the paper's sine-disturbance run with the DOB, 3 s offline."""
    return simulate(paper_experiment('sine_disturbance', 'pid_dob'), steps=STEPS)


#: Chunks small enough that a 3-s run spans several (a file grows a chunk at a time).
CHUNK = 8192


@pytest.mark.parametrize('split', [{'max_bag_size': 40_000}, {'max_bag_duration': 0.7}])
def test_a_split_bag_holds_what_one_file_holds(tmp_path, sine_run, split):
    """Every file is a finished MCAP file, listed in order; together they equal one file."""
    whole, parts = tmp_path / 'whole', tmp_path / 'parts'
    write_result_bag(sine_run, str(whole), compression='none')
    write_result_bag(sine_run, str(parts), compression='none', chunk_size=CHUNK, **split)
    with open(parts / 'metadata.yaml', encoding='utf-8') as stream:
        info = yaml.safe_load(stream)['rosbag2_bagfile_information']
    names = info['relative_file_paths']
    assert len(names) >= 3, f'{split}: expected at least 3 files, got {names}'
    assert names == [f'parts_{i}.mcap' for i in range(len(names))], names
    assert sorted(os.listdir(parts)) == sorted(names + ['metadata.yaml']), os.listdir(parts)
    assert [f['path'] for f in info['files']] == names, info['files']
    assert sum(f['message_count'] for f in info['files']) == info['message_count'] \
        == 2 * STEPS, 'file entries ' + repr(info['files'])
    for name in names:
        check_mcap_file(str(parts / name))  # both magics: each file is finished
        if 'max_bag_size' in split and name != names[-1]:
            # As rosbag2 (its sink's size): the file is split at the first message after
            # the chunks written to it pass the limit, so the last chunk began below it.
            data_end, chunk_starts = file_layout(parts / name)
            assert chunk_starts[-1] < split['max_bag_size'] <= data_end, \
                f'{name}: last chunk at {chunk_starts[-1]}, data ends at {data_end}, ' \
                'limit ' + str(split['max_bag_size'])
    for entry in info['files']:
        if 'max_bag_duration' in split:
            span = entry['duration']['nanoseconds'] * 1e-9
            assert span <= split['max_bag_duration'] + 1e-3, \
                entry['path'] + f': spans {span} s, limit ' + str(split['max_bag_duration'])
    with BagReader(str(whole)) as one, BagReader(str(parts)) as split_bag:
        a = list(one.messages())
        b = list(split_bag.messages())
        assert {n: t.count for n, t in one.topics.items()} == \
            {n: t.count for n, t in split_bag.topics.items()}, 'topic counts differ'
    assert a == b, f'{split}: the split bag reads {len(b)} messages, one file {len(a)}'
    reference = mcap_messages(parts / name for name in names)
    assert len(reference) == 2 * STEPS, f'the mcap library reads {len(reference)} messages'


def test_rosbags_reads_a_split_bag(tmp_path, sine_run):
    """An independent rosbag2 reader (rosbags) takes our split bag as one bag."""
    from rosbags.rosbag2 import Reader
    parts = tmp_path / 'parts'
    write_result_bag(sine_run, str(parts), chunk_size=CHUNK, max_bag_size=40_000)
    files = sorted(parts.glob('*.mcap'))
    assert len(files) >= 3, f'expected a split bag, got {files}'
    with Reader(parts) as reader:
        assert reader.message_count == 2 * STEPS, f'rosbags counts {reader.message_count}'
        count = sum(1 for _ in reader.messages())
    assert count == 2 * STEPS, f'rosbags iterates {count} messages'


@pytest.mark.slow
def test_report_on_a_split_bag_equals_the_report_unsplit(tmp_path):
    """``report`` of the same two runs, split and unsplit, gives the same report.json."""
    outputs = {}
    for label, split in (('one', {}), ('split', {'max_bag_size': 20_000, 'chunk_size': CHUNK})):
        runs = tmp_path / label
        for variant in ('pid', 'pid_dob'):
            result = simulate(paper_experiment('sine_disturbance', variant), steps=STEPS)
            write_result_bag(result, str(runs / variant), **split)
        out = tmp_path / f'report_{label}'
        code = report_cli.main([str(runs / 'pid'), str(runs / 'pid_dob'), '--out', str(out)])
        assert code == 0, f'report on the {label} bags exited {code}'
        outputs[label] = json.loads((out / 'report.json').read_text(encoding='utf-8'))
    assert len(os.listdir(tmp_path / 'split' / 'pid')) > 2, 'the split bag has one file'

    def strip(value):
        # Paths and timings name the run's own files; everything else must agree.
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items()
                    if k not in ('bag', 'path', 'paths', 'command', 'elapsed', 'elapsed_s',
                                 'out', 'generated')}
        if isinstance(value, list):
            return [strip(v) for v in value]
        if isinstance(value, str):
            return value.replace(str(tmp_path / 'split'), 'RUNS').replace(
                str(tmp_path / 'one'), 'RUNS')
        return value

    assert strip(outputs['split']) == strip(outputs['one']), \
        'the report of the split bags differs from the unsplit one'


def test_recover_a_split_bag_whose_last_file_was_cut(tmp_path, sine_run):
    """Finished files are reindexed, the cut one rewritten; one metadata.yaml lists them."""
    parts = tmp_path / 'parts'
    # Three files of about 1 s, each of many chunks.
    write_result_bag(sine_run, str(parts), compression='none', chunk_size=CHUNK,
                     max_bag_duration=1.0)
    with BagReader(str(parts)) as bag:
        names = [os.path.basename(p) for p in bag.mcap_paths]
        per_file = []
        for path in bag.mcap_paths:
            with BagReader(path) as one:
                per_file.append(one.statistics.message_count)
    last = parts / names[-1]
    _, chunk_starts = file_layout(last)
    assert len(names) >= 2 and len(chunk_starts) >= 3, f'files {names}, chunks {chunk_starts}'
    data = last.read_bytes()
    # A SIGKILL inside the last chunk: no summary, no footer, that chunk cut.
    last.write_bytes(data[:chunk_starts[-1] + 100])
    os.remove(parts / 'metadata.yaml')
    with pytest.raises(BagError, match='truncated'):
        BagReader(str(parts)).open()
    result = recover_bag(str(parts))
    out = Path(result['output'])
    assert result['files'] == names and result['rewritten'], result
    with BagReader(str(out)) as bag:
        assert [os.path.basename(p) for p in bag.mcap_paths] == names, bag.mcap_paths
        kept = bag.statistics.message_count
    whole_files = sum(per_file[:-1])
    assert whole_files < kept < whole_files + per_file[-1], \
        f'recovered {kept} messages; the finished files hold {whole_files}, ' \
        f'the cut one held {per_file[-1]}'
    assert kept == result['messages'], f'{kept} read back, recover reported {result}'


def test_bad_split_settings_and_missing_files_are_named(tmp_path, sine_run):
    """A negative limit, and a listed file that is gone, are one-line errors."""
    with pytest.raises(BagError, match='max_bag_size must be >= 0'):
        BagWriter(str(tmp_path / 'x'), max_bag_size=-1)
    with pytest.raises(BagError, match='max_bag_duration must be >= 0'):
        BagWriter(str(tmp_path / 'x'), max_bag_duration=-0.5)
    parts = tmp_path / 'parts'
    write_result_bag(sine_run, str(parts), chunk_size=CHUNK, max_bag_size=40_000)
    gone = sorted(parts.glob('*_1.mcap'))[0]
    shutil.move(str(gone), str(tmp_path / 'elsewhere.mcap'))
    with pytest.raises(BagError, match=f'{gone.name}: listed in metadata.yaml but missing'):
        BagReader(str(parts))
