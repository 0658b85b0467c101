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
The package against the real ROS 2 clients its users run: ros2cli 0.32.2 and the mcap CLI.

``scripts/test.sh`` installs both from ``../shared/tools/ros-clients`` where the
workplace provides them (CI does); elsewhere these tests skip and say why. The
real ``ros2 param set`` exits 0 even when a set is refused, so its output is read.
"""

import atexit
import re
import shutil
import subprocess
import time

from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.report.synthetic import write_result_bag
import pytest

import ros_helpers

pytestmark = pytest.mark.ros

NO_CLIENTS = ('the real {} CLI is not installed (scripts/test.sh installs it from '
              '../shared/tools/ros-clients where that exists)')


#: The ros2 executable whose daemon is stopped when the test process ends (once).
_DAEMON_CLI = []


def _stop_daemon(exe):
    """Stop the ros2 daemon of the test's domain (``topic echo`` and ``pub`` start one)."""
    subprocess.run([exe, 'daemon', 'stop'], env=ros_helpers.node_env(), capture_output=True,
                   text=True, timeout=60.0, stdin=subprocess.DEVNULL, check=False)


def ros2(*args, timeout=60.0):
    """Run the real ros2 CLI on the test's domain; return (code, stdout, stderr)."""
    return ros2_all([args], timeout=timeout)[0]


def ros2_all(calls, timeout=60.0):
    """
    Run the real ros2 CLI once per argument list of `calls`, all at the same time.

    Returns ``[(code, stdout, stderr)]`` in the order of `calls`; raises
    ``subprocess.TimeoutExpired`` (and kills every call) if they take longer than
    `timeout` seconds together.
    """
    exe = shutil.which('ros2')
    if exe is None:
        pytest.skip(NO_CLIENTS.format('ros2'))
    if not _DAEMON_CLI:
        _DAEMON_CLI.append(exe)
        atexit.register(_stop_daemon, exe)
    procs = [subprocess.Popen([exe, *args], env=ros_helpers.node_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
             for args in calls]
    end = time.monotonic() + timeout
    try:
        results = []
        for proc in procs:
            out, err = proc.communicate(timeout=max(0.0, end - time.monotonic()))
            results.append((proc.returncode, out, err))
        return results
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()


def test_ros2_run_finds_every_executable():
    """``ros2 run dob_servo <node> --help`` finds each node through the ament index."""
    for node in ('plant', 'controller', 'reference', 'disturbance', 'recorder', 'player'):
        code, out, err = ros2('run', 'dob_servo', node, '--help')
        assert code == 0, f'ros2 run dob_servo {node} --help exited {code}:\n{out}{err}'
        assert 'sample_time' in out or 'output' in out or 'topics' in out, \
            f'ros2 run dob_servo {node} --help printed no parameter table:\n{out}'


def started(node, timeout=60.0):
    """Wait for the controller's start-up line, then for the CLI to see the node."""
    end = time.monotonic() + timeout
    while 'PID kp=' not in node.output():
        assert node.poll() is None and time.monotonic() < end, \
            f'the controller did not start in {timeout} s:\n{node.output()}'
        time.sleep(0.1)
    while True:  # ros2 --no-daemon discovers anew each call: on a loaded host it may miss
        code, out, err = ros2('node', 'list', '--no-daemon', '--spin-time', '2')
        if '/controller' in out.split():
            return
        assert time.monotonic() < end, \
            f'ros2 node list never showed /controller in {timeout} s:\n{out}{err}'


def on_the_node(*args, timeout=60.0):
    """
    Run a ``ros2 ... --no-daemon`` call on a node again while it says ``Node not found``.

    Each ``--no-daemon`` call discovers anew, and on a loaded host it may miss the node
    (exit 1, "Node not found"); any other answer, or the `timeout`, ends the retries.
    Returns the last call's (code, stdout, stderr).
    """
    end = time.monotonic() + timeout
    while True:
        code, out, err = ros2(*args)
        if 'Node not found' not in out + err or time.monotonic() > end:
            return code, out, err


def get_kp():
    """Return ``ros2 param get /controller kp`` (discovery given 5 s on a loaded host)."""
    return on_the_node('param', 'get', '--no-daemon', '--spin-time', '5', '/controller', 'kp')


def test_ros2_param_set_and_get_on_a_running_controller(tmp_path):
    """An accepted set reads back; a refused one says why on stderr (and ros2 exits 0)."""
    node = ros_helpers.NodeProcess('controller', ros_helpers.BIN / 'controller', [],
                                   tmp_path)
    try:
        started(node)
        code, out, err = on_the_node('param', 'set', '--no-daemon', '/controller', 'kp', '12.5')
        assert 'Set parameter successful' in out, \
            f'ros2 param set kp 12.5: exit {code}\n{out}{err}\n{node.output()}'
        code, out, err = get_kp()
        assert 'Double value is: 12.5' in out, f'ros2 param get kp: exit {code}\n{out}{err}'
        # An unstable design: refused by the on-set check, with the spectral radius.
        code, out, err = on_the_node('param', 'set', '--no-daemon', '/controller', 'kp',
                                     '5000000000.0')
        assert code == 0, \
            f'ros2 param set exits 0 on a refused set (ros2cli 0.32.2); got {code}:\n{out}{err}'
        assert 'Setting parameter failed' in err and 'spectral radius' in err, \
            f'kp 5e9 V/rad was not refused with its reason:\n{out}{err}'
        code, out, err = get_kp()
        assert 'Double value is: 12.5' in out, \
            f'a refused set changed kp:\n{out}{err}'
        assert node.poll() is None, f'the controller died:\n{node.output()}'
    finally:
        node.stop()
        node.close()


def test_mcap_doctor_accepts_a_bag_with_every_topic(tmp_path):
    """Every file the bag writer makes, one or split, passes the mcap CLI's ``doctor``."""
    mcap = shutil.which('mcap')
    if mcap is None:
        pytest.skip(NO_CLIENTS.format('mcap'))
    result = simulate(paper_experiment('sine_disturbance', 'pid_dob'), steps=2000)
    for compression, split in (('zstd', {}), ('lz4', {}), ('none', {}),
                               ('zstd', {'max_bag_size': 20_000, 'chunk_size': 4096})):
        bag = tmp_path / (compression + ('_split' if split else ''))
        write_result_bag(result, str(bag), compression=compression, **split)
        files = sorted(bag.glob('*.mcap'))
        assert len(files) >= (3 if split else 1), f'MCAP files in {bag}: {files}'
        total = 0
        for path in files:
            proc = subprocess.run([mcap, 'doctor', str(path)], capture_output=True, text=True,
                                  timeout=60)
            assert proc.returncode == 0, \
                f'mcap doctor {path.name} ({compression}):\n{proc.stdout}{proc.stderr}'
            info = subprocess.run([mcap, 'info', str(path)], capture_output=True, text=True,
                                  timeout=60)
            count = re.search(r'^messages:\s+(\d+)', info.stdout, re.M)
            assert count, f'mcap info {path.name}: no message count:\n{info.stdout}{info.stderr}'
            total += int(count.group(1))
        assert total == 2 * 2000, \
            f'{bag.name}: mcap info counts {total} messages, expected a plant and a ' \
            'controller state per step (4000)'
