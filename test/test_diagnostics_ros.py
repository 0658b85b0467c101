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
``/diagnostics`` from the plant and the controller, and control_toolbox's names (issue 20).

A lockstep loop runs without end (so both nodes report meanwhile); the probe
reads ``/diagnostics`` as rqt_robot_monitor would (default QoS) and checks each
node's status: its full name, the joint as hardware id, level OK, every key,
plausible values. The controller is started with ``-p p:=12.0``
(control_toolbox's name of kp); ``i`` set at runtime sets ki, bumplessly. The
real ``ros2 topic echo --once /diagnostics`` shows both statuses where the
CLI is installed.
"""

import shutil
import subprocess
import threading

from dob_servo.core.diagnostics import STATUS_KEYS
import numpy as np
import pytest

import ros_helpers

pytestmark = pytest.mark.ros

NODES = ('/plant', '/controller')


class DiagnosticsReader:
    """The probe's reader of /diagnostics: the statuses by node name, in arrival order."""

    def __init__(self, probe):
        from diagnostic_msgs.msg import DiagnosticArray
        self.node = probe.node
        self.lock = threading.Lock()
        self.statuses = {}
        self.sub = self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                                 self.on_array, 10)

    def on_array(self, msg):
        with self.lock:
            for status in msg.status:
                self.statuses.setdefault(status.name, []).append(status)

    def count(self, name):
        """Return how many statuses of `name` arrived."""
        with self.lock:
            return len(self.statuses.get(name, ()))

    def last(self, name):
        """Return the newest status of `name`."""
        with self.lock:
            return self.statuses[name][-1]

    def close(self):
        """Destroy the reader."""
        self.node.destroy_subscription(self.sub)


def values_of(status):
    """Return ``{key: value}`` of a DiagnosticStatus."""
    return {kv.key: kv.value for kv in status.values}


def start_loop(probe, tmp_path, variant, controller_args=()):
    """Start an endless lockstep loop of `variant`; return (loop, diagnostics reader)."""
    reader = DiagnosticsReader(probe)
    loop = ros_helpers.Loop(probe, tmp_path / variant, 'sine_disturbance', variant,
                            overrides={'plant': {'duration': 0.0}},
                            extra_args={'controller': list(controller_args)})
    loop.start()
    # A status of each measured over a whole status period of stepping.
    probe.wait_for(lambda: all(reader.count(n) and values_of(reader.last(n))[
        'measured period (s)'] != 'n/a' for n in NODES), ros_helpers.PATIENCE,
        'a /diagnostics status of /plant and of /controller with a measured period',
        loop.nodes.values())
    return loop, reader


def check_status(status, name, dob_enabled):
    """Check one node's status: name, hardware id, level, keys, plausible values."""
    values = values_of(status)
    assert status.name == name and status.hardware_id == 'servo', (status.name,
                                                                   status.hardware_id)
    assert status.level == b'\x00', f'{name}: level {status.level!r}: {status.message}'
    assert status.message == 'OK', f'{name}: {status.message}'
    assert list(values) == list(STATUS_KEYS), f'{name}: keys {list(values)}'
    assert values['mode'] == 'lockstep' and values['period target (s)'] == '0.001', values
    assert int(values['steps']) > 0, f'{name} reports no step: {values}'
    # Lockstep runs as fast as it can: well under the 1 ms of simulated time per step here.
    period = float(values['measured period (s)'])
    assert 0.0 < period < 0.1, f'{name}: measured period {period} s per step'
    assert values['last fault'] == 'none', values
    if name == '/plant':
        assert values['watchdog zeroings'] == '0' and values['skipped samples'] == '0', values
        assert values['command age p50 (periods)'] == '0' and \
            values['command age p99 (periods)'] == '0', f'lockstep: no command delay, {values}'
        assert values['DOB enabled'] == 'n/a' and values['supervisor state'] == 'n/a', values
    else:
        assert values['DOB enabled'] == ('true' if dob_enabled else 'false'), values
        assert values['supervisor state'] == 'armed', values
        assert values['skipped samples'] == '0' and values['missed periods (%)'] == '0', values
        assert values['watchdog zeroings'] == 'n/a', values


def ros2_or_skip():
    """Return the real ros2 CLI, or skip the test."""
    exe = shutil.which('ros2')
    if exe is None:
        pytest.skip('the real ros2 CLI is not installed (scripts/test.sh installs it from '
                    '../shared/tools/ros-clients where that exists)')
    return exe


def echo_once(exe, name):
    """Return the real ``ros2 topic echo --once /diagnostics`` of `name`'s status."""
    proc = subprocess.run(
        # The type given: no discovery race for it (the daemon-less CLI looks briefly).
        [exe, 'topic', 'echo', '--once', '--no-daemon', '/diagnostics',
         'diagnostic_msgs/msg/DiagnosticArray', '--filter', f"m.status[0].name == '{name}'"],
        env=ros_helpers.node_env(), capture_output=True, text=True, timeout=120,
        stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f'ros2 topic echo: exit {proc.returncode}\n{proc.stderr}'
    return proc.stdout + proc.stderr


def test_diagnostics_of_pid_dob_and_control_toolbox_names(probe, tmp_path):
    loop, reader = start_loop(probe, tmp_path, 'pid_dob', ['-p', 'p:=12.0'])
    try:
        for name in NODES:
            check_status(reader.last(name), name, dob_enabled=True)
        got = probe.get_parameters(['kp', 'p', 'ki', 'i'])
        assert got == {'kp': 12.0, 'p': 12.0, 'ki': 40.0, 'i': 40.0}, \
            f'-p p:=12.0 at start-up: {got}'
        # At runtime: i sets ki (bumplessly, as a set of ki), a conflicting pair is refused.
        result = probe.set_parameters({'i': 30.0})[0]
        assert result.successful, result.reason
        assert probe.get_parameters(['ki', 'i']) == {'ki': 30.0, 'i': 30.0}, 'i sets ki'
        result = probe.set_parameters({'kp': 5.0, 'p': 6.0}, atomically=True)[0]
        assert not result.successful and 'p=6.0 and kp=5.0' in result.reason, result.reason
        assert probe.get_parameters(['kp', 'p']) == {'kp': 12.0, 'p': 12.0}, 'refused: unchanged'
        # A warn threshold at or above its error threshold is refused, naming both.
        result = probe.set_parameters({'diagnostics.watchdog.warn': 2.0}, node='plant')[0]
        assert not result.successful and 'diagnostics.watchdog.warn (2)' in result.reason \
            and 'diagnostics.watchdog.error (1)' in result.reason, result.reason
        # The change applied bumplessly: the I term (stored in volts) moved by at most
        # ki |e| dt per step, the larger ki of the two, across the set too.
        before = probe.count()
        probe.wait_for(lambda: probe.count() > before + 500, ros_helpers.PATIENCE,
                       '500 controller states after the set', loop.nodes.values())
        check_integral_steps(probe.states(), ki=40.0)
        assert all(node.poll() is None for node in loop.nodes.values()), loop.logs()
    finally:
        loop.stop()
        loop.close()
        reader.close()


def check_integral_steps(states, ki, dt=1e-3):
    """Check |I_k+1 - I_k| <= ki |e_k| dt on every pair of consecutive steps."""
    t, i, e = (states[:, ros_helpers.FIELD[k]] for k in ('t', 'i', 'error'))
    consecutive = np.isclose(np.diff(t), dt, rtol=0, atol=1e-9)
    assert consecutive.sum() > 1000, f'only {consecutive.sum()} consecutive steps'
    step = np.abs(np.diff(i))[consecutive]
    bound = ki * np.abs(e[:-1])[consecutive] * dt * (1 + 1e-9) + 1e-12
    worst = int(np.argmax(step - bound))
    assert np.all(step <= bound), \
        f'the I term jumped by {step[worst]:.3g} V at a step allowing {bound[worst]:.3g} V'


def test_ros2_topic_echo_shows_both_statuses(probe, tmp_path):
    exe = ros2_or_skip()
    loop, reader = start_loop(probe, tmp_path, 'pid_dob')
    try:
        for name in NODES:
            out = echo_once(exe, name)
            assert f'name: {name}' in out and 'hardware_id: servo' in out and \
                'key: DOB enabled' in out and 'key: watchdog zeroings' in out and \
                'message: OK' in out, out
    finally:
        loop.stop()
        loop.close()
        reader.close()


def test_diagnostics_of_pid(probe, tmp_path):
    loop, reader = start_loop(probe, tmp_path, 'pid')
    try:
        check_status(reader.last('/controller'), '/controller', dob_enabled=False)
        check_status(reader.last('/plant'), '/plant', dob_enabled=False)
    finally:
        loop.stop()
        loop.close()
        reader.close()
