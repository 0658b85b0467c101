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
Ctrl-C and stop signals end every process a script started, the plant included (issue 19 req 3).

Each script runs on a real pseudo-terminal, as the session leader in its own
session, so that it is the terminal's foreground process group. ^C is the
byte 0x03 written to the terminal: the line discipline turns it into SIGINT to
that group, as a terminal does. SIGINT or SIGTERM to the script's PID alone is
the other way a user (or a supervisor such as systemd) stops it. Afterwards
no process of any node the script started is left (their process groups are
empty), the plant never ran to its end, and the bag is finalised (its MCAP
file carries a summary and the closing magic, metadata.yaml is written).
"""

import os
from pathlib import Path
import pty
import re
import select
import signal
import threading
import time

from dob_servo.bag.reader import check_mcap_file
from mcap.reader import make_reader
import pytest

from ros_helpers import node_env, PATIENCE, REPO

#: Every test runs the servo nodes as processes for seconds.
pytestmark = [pytest.mark.ros, pytest.mark.slow]
#: Simulated seconds of the plant's run, far more than any test waits (lockstep: minutes).
LONG_DURATION = 3600.0
#: Exit codes of a script stopped by SIGINT and by SIGTERM (128 + the signal's number).
SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
STARTED = re.compile(r'started (\w+), pid (\d+)')


class PtyScript:
    """A script run on a pseudo-terminal, session leader of its own session."""

    def __init__(self, args, env):
        self.pid, self.master = pty.fork()
        if self.pid == 0:  # the child: exec at once (no Python work after a fork)
            os.execve('/bin/bash', ['bash', *args], env)
        self.output = b''
        self.code = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        while True:
            ready, _, _ = select.select([self.master], [], [], 0.1)
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 4096)
            except OSError:  # EIO: the terminal's last user has gone
                return
            if not chunk:
                return
            self.output += chunk

    def control_c(self):
        """Type ^C on the terminal: SIGINT to its foreground process group."""
        os.write(self.master, b'\x03')

    def wait(self, timeout):
        """Return the exit code; fail if the script has not ended within `timeout` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.code = os.waitstatus_to_exitcode(status)
                self._reader.join(timeout=5.0)
                return self.code
            time.sleep(0.05)
        os.killpg(self.pid, signal.SIGKILL)
        raise AssertionError(f'script did not end within {timeout} s of the stop:\n{self.text()}')

    def text(self):
        """Return what the script wrote on its terminal."""
        return self.output.decode('utf-8', 'replace')

    def close(self):
        """Kill the script's session if it still runs, close the terminal."""
        if self.code is None:
            try:
                os.killpg(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
        os.close(self.master)


def long_params(tmp_path):
    """Write a params file that makes the plant run for LONG_DURATION s."""
    path = tmp_path / 'long.yaml'
    path.write_text(f'/plant:\n  ros__parameters:\n    duration: {LONG_DURATION}\n')
    return path


def started_nodes(log):
    """Return {name: pid} of the nodes the script's log says it started."""
    text = log.read_text(encoding='utf-8', errors='replace') if log.exists() else ''
    return {name: int(pid) for name, pid in STARTED.findall(text)}


def wait_for_plant_running(log, script, wanted):
    """Wait until `log` names the plant (or servo), the loop started and ran for a while."""
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline:
        nodes = started_nodes(log)
        if wanted in nodes and 'peers matched; starting' in log.read_text(errors='replace'):
            time.sleep(2.0)  # the loop steps for a while: a stop mid-run, not at start-up
            return nodes
        assert script.code is None and os.waitpid(script.pid, os.WNOHANG) == (0, 0), \
            f'the script ended before the {wanted} started:\n{script.text()}'
        time.sleep(0.1)
    raise AssertionError(f'no {wanted} started within {PATIENCE} s:\n{script.text()}')


def group_alive(pid):
    """Return whether any process of the process group `pid` is still running."""
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return False
    return True


def assert_stopped_and_finalised(nodes, bag, log, script):
    """Every started node's group is gone, the plant did not finish, the bag is finalised."""
    text = log.read_text(encoding='utf-8', errors='replace')
    alive = {name: pid for name, pid in nodes.items() if group_alive(pid)}
    assert not alive, f'processes left running after the stop: {alive}\n{script.text()}\n{text}'
    assert '[plant] done:' not in text, f'the plant ran to its end, it was not stopped:\n{text}'
    mcaps = sorted(bag.glob('*.mcap'))
    assert (bag / 'metadata.yaml').is_file() and len(mcaps) == 1, \
        f'bag {bag} not finalised (metadata.yaml, one .mcap): {os.listdir(bag)}\n{text}'
    check_mcap_file(str(mcaps[0]))  # raises on a missing closing magic
    with open(mcaps[0], 'rb') as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None, \
        f'{mcaps[0]} has no summary section (not finalised)'
    assert summary.statistics.message_count > 0, \
        f'{mcaps[0]} holds no message: {summary.statistics}'


def stop(script, how):
    """Stop `script`: ^C on its terminal, or a signal to its PID alone."""
    if how == 'ctrl-c':
        script.control_c()
        return signal.SIGINT
    signum = getattr(signal, how)
    os.kill(script.pid, signum)
    return signum


@pytest.mark.parametrize('mode, how', [('lockstep', 'ctrl-c'), ('realtime', 'ctrl-c'),
                                       ('lockstep', 'SIGINT'), ('realtime', 'SIGTERM')])
def test_run_experiment_stops_every_node(tmp_path, mode, how):
    """scripts/run_experiment.sh: ^C or a signal to its PID stops every node, plant included."""
    bag = tmp_path / 'run'
    log = Path(f'{bag}.log')
    script = PtyScript([str(REPO / 'scripts' / 'run_experiment.sh'), '--params-file',
                        str(long_params(tmp_path)), 'step_disturbance', 'pid', str(bag), mode],
                       node_env())
    try:
        nodes = wait_for_plant_running(log, script, 'plant')
        signum = stop(script, how)
        code = script.wait(PATIENCE)
        assert code == SIGNAL_EXIT[signum], \
            f'exit code {code}, wanted {SIGNAL_EXIT[signum]} after {how}:\n{script.text()}'
        assert set(nodes) == {'recorder', 'controller', 'reference', 'disturbance', 'plant'}, \
            f'the log names other nodes than the five of a run: {nodes}'
        assert_stopped_and_finalised(nodes, bag, log, script)
        assert f'bag {bag} finalised' in script.text(), \
            f'the script did not say that the bag is finalised:\n{script.text()}'
    finally:
        script.close()


@pytest.mark.parametrize('form, how', [('', 'ctrl-c'), ('--composed', 'SIGTERM')])
def test_paper_stops_the_run_under_way(tmp_path, form, how):
    """scripts/paper.sh: ^C or SIGTERM stops the run under way; no further run, no report."""
    out = tmp_path / 'paper'
    bag = out / 'step_disturbance' / 'pid'
    log = Path(f'{bag}.log')
    args = [str(REPO / 'scripts' / 'paper.sh'), '--params-file', str(long_params(tmp_path))]
    script = PtyScript(args + ([form] if form else []) + [str(out)], node_env())
    try:
        nodes = wait_for_plant_running(log, script, 'servo' if form else 'plant')
        signum = stop(script, how)
        code = script.wait(PATIENCE)
        assert code == SIGNAL_EXIT[signum], \
            f'exit code {code}, wanted {SIGNAL_EXIT[signum]} after {how}:\n{script.text()}'
        assert_stopped_and_finalised(nodes, bag, log, script)
        later = [p.name for p in (out / 'step_disturbance').iterdir() if p.name != bag.name
                 and not p.name.startswith('pid.')]
        report = (out / 'report.md').exists()
        assert not later and not report, \
            f'paper.sh went on after the stop: {later}, report written: {report}'
    finally:
        script.close()
