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
No data is deleted or overwritten without being asked: the scripts and ``bag recover``.

The scripts run as real processes, and so does ``dob-servo bag recover`` on a
full disk; the other recover cases call its ``main`` in this process. A user's
directory holding ``thesis.txt`` and ``sub/data.csv`` is refused (exit 2) and
left byte-identical; with ``--overwrite`` the tool writes and those files stay.
``bag recover`` writes beside the bag, and a failed recover (an invalid bag, a
destination under a file, a full disk simulated with ``RLIMIT_FSIZE``, which
binds root too) leaves the bag byte-identical and no temporary file behind. The
recorder and the report have their tests in ``test_recorder_ros.py`` and ``test_report.py``.
"""

import contextlib
import io
import os
from pathlib import Path
import resource

from dob_servo.bag.reader import read_metadata
from dob_servo.bag.writer import BagWriter
from dob_servo.cli import main as dob_servo_main
from dob_servo.wire import topics
import pytest
from ros_helpers import BIN, REPO, run_executable, VENV

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
PAPER = REPO / 'scripts' / 'paper.sh'
DOB_SERVO = BIN / 'dob-servo'
#: Messages of the test bag, and a file size limit (bytes) its recovered copy exceeds.
MESSAGES = 3000
FULL_DISK_BYTES = 4096


def user_files(directory):
    """Create a user's directory with ``thesis.txt`` and ``sub/data.csv``; return it."""
    (directory / 'sub').mkdir(parents=True, exist_ok=True)
    (directory / 'thesis.txt').write_text('chapter 1\n', encoding='utf-8')
    (directory / 'sub' / 'data.csv').write_text('t,y\n0,0.5\n', encoding='utf-8')
    return directory


def contents(directory):
    """Return ``{relative path: bytes}`` of every file under `directory`."""
    return {str(p.relative_to(directory)): p.read_bytes()
            for p in sorted(Path(directory).rglob('*')) if p.is_file()}


def write_bag(path, n=MESSAGES, truncate=True):
    """Write a bag of `n` /clock messages in small chunks, optionally cut in half."""
    with BagWriter(str(path), chunk_size=8192) as bag:
        cid = bag.add_topic(topics.CLOCK, topics.CLOCK_TYPE)
        for k in range(n):
            bag.write(cid, 1000 + k, bytes([0, 1, 0, 0]) + k.to_bytes(8, 'little'))
    mcap = path / f'{path.name}_0.mcap'
    if truncate:
        os.truncate(mcap, mcap.stat().st_size // 2)
        (path / 'metadata.yaml').unlink()
    return mcap


def run(exe, *args, timeout=60.0, **env):
    """Run a tool to completion; return (code, stdout, stderr)."""
    return run_executable(exe, [str(a) for a in args], timeout=timeout,
                          DOB_SERVO_VENV=str(VENV), **env)


def run_cli(*args):
    """
    Run ``dob-servo ARGS`` in this process (its ``main``); return (code, stdout, stderr).

    The same code as the executable, without a Python start-up per call; an
    uncaught exception (a traceback) fails the test. The exit-code and
    one-line checks of the real executable are in the full-disk test below.
    """
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = dob_servo_main([str(a) for a in args])
    return code, stdout.getvalue(), stderr.getvalue()


def assert_refused(code, err, path, option='--overwrite'):
    """Exit code 2 and one line on stderr naming the path and how to allow it."""
    lines = err.strip().splitlines()
    assert code == 2, f'exit code {code}, expected 2 (user error): {err}'
    assert len(lines) == 1, f'expected one line on stderr, got {lines}'
    assert str(path) in lines[0] and option in lines[0], f'unclear refusal: {lines[0]}'


def temp_files(directory):
    """Return the recover and metadata temporary files under `directory`."""
    return sorted(str(p) for p in Path(directory).rglob('*')
                  if p.name.endswith(('.recovering', '.tmp')))


# -- run_experiment.sh and paper.sh: refused before any node starts -----------------------

@pytest.mark.parametrize('slash', ['', '/'])
def test_run_experiment_refuses_a_non_empty_out(tmp_path, slash):
    out = user_files(tmp_path / 'thesis')
    before = contents(tmp_path)
    code, _, err = run('bash', RUN_EXPERIMENT, 'step_disturbance', 'pid', f'{out}{slash}')
    assert_refused(code, err, out)
    assert contents(tmp_path) == before, 'a refused run_experiment.sh changed files'
    assert not (tmp_path / 'thesis.log').exists(), 'a refused run wrote its log'


def test_run_experiment_refuses_an_existing_log(tmp_path):
    log = tmp_path / 'run.log'
    log.write_text('the log of an earlier run\n', encoding='utf-8')
    code, _, err = run('bash', RUN_EXPERIMENT, 'step_disturbance', 'pid', tmp_path / 'run')
    assert_refused(code, err, log)
    assert log.read_text(encoding='utf-8') == 'the log of an earlier run\n', 'log overwritten'
    assert not (tmp_path / 'run').exists(), 'a refused run created its bag directory'


def test_run_experiment_refuses_a_file_as_out(tmp_path):
    out = tmp_path / 'notes'
    out.write_text('not a bag\n', encoding='utf-8')
    code, _, err = run('bash', RUN_EXPERIMENT, '--overwrite', 'step_disturbance', 'pid', out)
    assert code == 2 and str(out) in err and 'not a directory' in err, f'{code}: {err}'
    assert out.read_text(encoding='utf-8') == 'not a bag\n', 'a file OUT was changed'


@pytest.mark.parametrize('slash', ['', '/'])
def test_paper_refuses_a_non_empty_out(tmp_path, slash):
    out = user_files(tmp_path / 'paper')
    before = contents(tmp_path)
    code, _, err = run('bash', PAPER, f'{out}{slash}')
    assert_refused(code, err, out)
    assert contents(tmp_path) == before, 'a refused paper.sh changed files'


@pytest.mark.ros
@pytest.mark.slow
def test_run_experiment_overwrite_keeps_user_files(tmp_path):
    out = tmp_path / 'thesis'
    write_bag(out, n=10, truncate=False)  # an earlier bag, to be replaced
    user_files(out)
    user = {k: v for k, v in contents(out).items() if k in ('thesis.txt', 'sub/data.csv')}
    code, stdout, err = run('bash', RUN_EXPERIMENT, '--overwrite', 'step_disturbance', 'pid',
                            f'{out}/', timeout=240.0,
                            DOB_SERVO_PLANT_ARGS='-p duration:=0.3')
    assert code == 0, f'run_experiment.sh --overwrite failed:\n{stdout}\n{err}'
    after = contents(out)
    assert {k: after.get(k) for k in user} == user, '--overwrite changed the user files'
    assert set(after) == {'thesis.txt', 'sub/data.csv', 'metadata.yaml', 'thesis_0.mcap'}, \
        f'unexpected files in the bag directory: {sorted(after)}'
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in read_metadata(str(out))['topics_with_message_count']}
    assert counts.get(topics.CONTROLLER_STATE) == 300, f'not the new run: {counts}'
    assert (tmp_path / 'thesis.log').is_file(), 'the log is not beside the bag'
    assert not (tmp_path / 'thesis.ready').exists(), 'the ready file was left behind'


# -- bag recover ---------------------------------------------------------------------------

@pytest.mark.parametrize('slash', ['', '/'])
def test_recover_writes_beside(tmp_path, slash):
    bag = tmp_path / 'b'
    write_bag(bag)
    before = contents(bag)
    code, stdout, err = run_cli('bag', 'recover', f'{bag}{slash}')
    recovered = tmp_path / 'b.recovered'
    assert code == 0, f'recover failed: {err}'
    assert str(recovered) in stdout, f'the output is not named: {stdout}'
    assert contents(bag) == before, 'recover changed the original bag'
    info = read_metadata(str(recovered))
    count = info['message_count']
    assert 0 < count < MESSAGES, f'{count} messages recovered'
    assert sorted(os.listdir(recovered)) == ['b_0.mcap', 'metadata.yaml'], \
        f'unexpected files: {os.listdir(recovered)}'


def test_recover_refuses_a_non_empty_output(tmp_path):
    bag = tmp_path / 'b'
    write_bag(bag)
    out = user_files(tmp_path / 'b.recovered')
    before = contents(tmp_path)
    code, _, err = run_cli('bag', 'recover', bag)
    assert_refused(code, err, out)
    assert contents(tmp_path) == before, 'a refused recover changed files'
    code, _, err = run_cli('bag', 'recover', bag, '--overwrite')
    assert code == 0, f'recover --overwrite failed: {err}'
    after = contents(tmp_path)
    changed = [k for k, v in before.items() if after.get(k) != v]
    assert changed == [], f'recover --overwrite changed {changed}'
    assert (out / 'metadata.yaml').is_file() and (out / 'b_0.mcap').is_file(), \
        f'no bag written: {sorted(after)}'


def test_failed_recover_of_an_invalid_bag(tmp_path):
    bag = tmp_path / 'b'
    bag.mkdir()
    (bag / 'b_0.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\x00' * 40)
    before = contents(tmp_path)
    code, _, err = run_cli('bag', 'recover', bag)
    assert code == 1 and 'b_0.mcap' in err and 'Traceback' not in err, f'{code}: {err}'
    assert contents(tmp_path) == before, 'a failed recover changed files'
    assert not (tmp_path / 'b.recovered').exists(), 'a failed recover left its output'


def test_failed_recover_under_a_file(tmp_path):
    bag = tmp_path / 'b'
    write_bag(bag)
    (tmp_path / 'plain').write_text('a file, not a directory\n', encoding='utf-8')
    before = contents(tmp_path)
    code, _, err = run_cli('bag', 'recover', bag, '-o', tmp_path / 'plain' / 'out')
    assert code == 1 and 'cannot write' in err and 'Traceback' not in err, f'{code}: {err}'
    assert contents(tmp_path) == before, 'a failed recover changed files'


def full_disk():
    """Let the child write at most FULL_DISK_BYTES per file (EFBIG beyond, as ENOSPC)."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (FULL_DISK_BYTES, FULL_DISK_BYTES))


@pytest.mark.parametrize('mode', [[], ['--in-place'], ['--in-place', '--keep-original']])
@pytest.mark.parametrize('truncate', [True, False])
def test_recover_on_a_full_disk_then_retry(tmp_path, mode, truncate):
    import subprocess
    from ros_helpers import node_env
    bag = tmp_path / 'b'
    write_bag(bag, truncate=truncate)
    before = contents(tmp_path)
    argv = [str(DOB_SERVO), 'bag', 'recover', str(bag), *mode]
    done = subprocess.run(argv, env=node_env(PYTHONDONTWRITEBYTECODE='1'), text=True,
                          capture_output=True, preexec_fn=full_disk, timeout=60)
    if not truncate and mode:  # in place, a complete file gets only a new metadata.yaml
        assert done.returncode == 0, f'reindex failed: {done.stderr}'
        return
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1, f'exit code {done.returncode} on a full disk: {done.stderr}'
    assert len(lines) == 1 and 'unchanged' in lines[0], f'unclear error: {lines}'
    assert contents(tmp_path) == before, 'a failed recover changed files'
    assert temp_files(tmp_path) == [], f'temporary files left: {temp_files(tmp_path)}'
    assert not (tmp_path / 'b.recovered').exists(), 'a failed recover left its output'
    code, _, err = run_cli('bag', 'recover', bag, *mode)
    assert code == 0, f'the retry with space failed: {err}'
    assert temp_files(tmp_path) == [], f'temporary files left: {temp_files(tmp_path)}'


def test_recover_replaces_a_stale_temporary_file(tmp_path):
    bag = tmp_path / 'b'
    write_bag(bag)
    stale = bag / 'b_0.mcap.recovering'
    stale.write_bytes(b'')  # left by a recover that died
    code, _, err = run_cli('bag', 'recover', bag, '--in-place')
    assert code == 0, f'recover over a stale temporary file failed: {err}'
    assert not stale.exists(), 'the stale temporary file is still there'
    assert 0 < read_metadata(str(bag))['message_count'] < MESSAGES, 'nothing recovered in place'
