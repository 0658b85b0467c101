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
The four nodes as real processes over DDS, checked against the offline simulator.

Every run is lockstep and short (1-2 s of simulated time). The controller
states come from this process's rclpy subscription; the reference values are
``dob_servo.core.simulate.simulate`` on the same params files.
"""

from contextlib import contextmanager
import math
import os
from pathlib import Path
import re
import shutil
import signal
import time

from dob_servo.core.controller import ServoController
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

import ros_helpers
from ros_helpers import FIELD, Loop, NodeProcess, NODES, PATIENCE, Recorder

rclpy = pytest.importorskip('rclpy')

#: Every test runs the servo nodes as processes for seconds.
pytestmark = [pytest.mark.ros, pytest.mark.slow]
TOL = 1e-9
COMPARED = ('t', 'r', 'y', 'u_r', 'delta', 'u', 'dob_enabled')


@pytest.fixture
def loops(tmp_path):
    started = []

    def make(*args, **kwargs):
        loop = Loop(*args, workdir=tmp_path / f'run{len(started)}', **kwargs)
        started.append(loop)
        return loop
    yield make
    for loop in started:
        loop.close()


def sim_columns(result):
    """Return the simulator's columns under the controller-state names."""
    return {'t': result.t, 'r': result.r, 'y': result.y, 'u_r': result.u_r,
            'delta': result.delta, 'u': result.u, 'dob_enabled': result.dob_enabled}


def assert_matches(states, result, what, start=0):
    """Assert the node run equals the simulator in every compared field (from `start`)."""
    n = len(result.t)
    assert states.shape[0] == n, f'{what}: {states.shape[0]} controller states, expected {n}'
    expected_t = np.arange(n) * 1e-3
    np.testing.assert_allclose(states[:, FIELD['t']], expected_t, rtol=0, atol=1e-12,
                               err_msg=f'{what}: stamps are not t_k = k dt, k = 0..{n - 1}')
    sim = sim_columns(result)
    for name in COMPARED:
        got = states[start:, FIELD[name]]
        want = sim[name][start:]
        worst = float(np.max(np.abs(got - want))) if got.size else 0.0
        assert worst <= TOL, (f'{what}: {name} differs from the offline simulator by {worst:.3e} '
                              f'(worst at k={start + int(np.argmax(np.abs(got - want)))})')


def assert_clean_exit(proc, code, what):
    """Assert an exit code of 0 and no traceback in the node's output."""
    out = proc.output()
    assert code == 0, f'{what}: {proc.name} exited with {code}:\n{out}'
    assert 'Traceback' not in out, f'{what}: {proc.name} printed a traceback:\n{out}'


def sine_amplitude(t, y, hz):
    """Return the amplitude of the `hz` component of y(t) (least squares with an offset)."""
    w = 2.0 * math.pi * hz
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


# -- requirement 7 and 8a: the node run is the offline simulation ----------------------------
CASES = [
    # step disturbance moved to 0.5 s so that a 1-s run sees the set-point step and the load step
    ('step_disturbance', 'pid', {'plant': {'duration': 1.0},
                                 'disturbance': {'start_time': 0.5}}),
    ('step_disturbance', 'pid_dob', {'plant': {'duration': 1.0},
                                     'disturbance': {'start_time': 0.5}}),
    ('sine_tracking', 'pid', {'plant': {'duration': 1.0}}),
    ('sine_tracking', 'pid_dob', {'plant': {'duration': 1.0}}),
]


#: Every case as separate processes, the DOB cases also composed (one servo process).
RUNS = [(*case, False) for case in CASES] + [(*case, True) for case in CASES
                                             if case[1] == 'pid_dob']


@pytest.mark.parametrize('experiment,variant,overrides,composed', RUNS,
                         ids=[f'{c[0]}-{c[1]}' + ('-composed' if c[3] else '') for c in RUNS])
def test_lockstep_run_equals_offline_simulator(probe, loops, experiment, variant, overrides,
                                               composed):
    loop = loops(probe, experiment=experiment, variant=variant, overrides=overrides,
                 composed=composed)
    states = loop.run()
    codes = loop.stop()
    for name, code in codes.items():
        assert_clean_exit(loop.nodes[name], code, f'{loop.name} SIGINT after the run')
    if composed:
        # Every message between the four went by direct call: none came late over DDS.
        out = loop.nodes['plant'].output()
        assert "'stale': 0" in out, f'the composed plant saw stale inputs:\n{out}'
    result = simulate(loop.experiment())
    assert np.ptp(result.u) > 0.5, f'{loop.name}: the reference run does not move u'
    assert_matches(states, result, loop.name)


@pytest.fixture(scope='module')
def sine_runs(probe, tmp_path_factory):
    """Run sine_disturbance for 2 s with pid and pid_dob; return {variant: (states, sim)}."""
    runs = {}
    for variant in ('pid', 'pid_dob'):
        loop = Loop(probe, tmp_path_factory.mktemp(variant), 'sine_disturbance', variant,
                    overrides={'plant': {'duration': 2.0}})
        try:
            states = loop.run()
            loop.stop()
        finally:
            loop.close()
        runs[variant] = (states, simulate(loop.experiment()))
    return runs


@pytest.mark.parametrize('variant', ['pid', 'pid_dob'])
def test_sine_disturbance_equals_offline_simulator(sine_runs, variant):
    states, result = sine_runs[variant]
    assert_matches(states, result, f'sine_disturbance/{variant}')


def test_dob_attenuates_1hz_disturbance_50x(sine_runs):
    amplitude = {}
    for variant, (states, result) in sine_runs.items():
        last = states[:, FIELD['t']] >= 1.0 - 1e-12  # the last whole period, 1 s .. 2 s
        assert np.count_nonzero(last) == 1000, f'{variant}: {np.count_nonzero(last)} samples'
        t = states[last, FIELD['t']]
        amplitude[variant] = sine_amplitude(t, states[last, FIELD['y']], 1.0)
        sim_amplitude = sine_amplitude(result.t[1000:], result.y[1000:], 1.0)
        assert amplitude[variant] == pytest.approx(sim_amplitude, rel=1e-9), \
            f'{variant}: node amplitude {amplitude[variant]} != simulator {sim_amplitude}'
    ratio = amplitude['pid'] / amplitude['pid_dob']
    assert ratio >= 50.0, (f'DOB attenuates the 1 Hz disturbance only {ratio:.1f}x '
                           f"(pid {amplitude['pid']:.3e} rad, pid_dob {amplitude['pid_dob']:.3e})")


# -- requirement 8b: a runtime dob.enabled change ----------------------------------------------
# Composed (one servo process): the parameter services of /controller in it. The record
# comes from a real recorder process (``ros_helpers.Recorder``): the test's own reader only
# paces the sets, and on a loaded host it fell behind the fast composed loop far enough
# to lose samples of a long run, or to see 300 states of a short one only after its end.
@pytest.mark.parametrize('composed, duration', [(False, 2.0), (True, 8.0)],
                         ids=['separate', 'composed'])
def test_runtime_dob_enable_is_bumpless_and_equals_simulator(probe, loops, composed, duration,
                                                             tmp_path):
    # The plant starts once the recorder reads its state (and, composed, the probe's gate).
    loop = loops(probe, experiment='sine_disturbance', variant='pid',
                 overrides={'plant': {'duration': duration}}, composed=composed,
                 extra_args={'plant': ['-p', f'wait_for_state_subscribers:={1 + composed}']})
    recorder = Recorder(tmp_path)
    try:
        recorder.start(probe)
        loop.start()
        plant = loop.nodes['plant']
        for when, value in ((300, True), (700, False)):
            probe.wait_for(lambda: probe.count() >= when, PATIENCE, f'{when} states', [plant])
            results = probe.set_parameters({'dob.enabled': value})
            assert results[0].successful, f'dob.enabled:={value} rejected: {results[0].reason}'
            assert probe.get_parameters(['dob.enabled']) == {'dob.enabled': value}, \
                'get_parameters does not return the value just set'
        assert plant.wait(PATIENCE) == 0, f'plant failed:\n{loop.logs()}'
        loop.stop()
        assert recorder.stop() == 0, f'recorder failed:\n{recorder.output()}'
    finally:
        recorder.close()
    recorded = recorder.controller_states()
    # Every step: the recorder exits 1 on a message the middleware lost (a writer's
    # history overrun), and its reader's keep-last 10000 holds the whole run. Every
    # recorded state is checked against the simulator, and both switches.
    n = loop.experiment().plant.steps()
    steps = np.rint(recorded[:, FIELD['t']] * 1e3).astype(int)
    assert np.array_equal(steps, np.arange(n)), \
        f'{len(steps)} of {n} states recorded, steps {steps.min()}..{steps.max()}'
    states = recorded
    flag = states[:, FIELD['dob_enabled']]
    flips = [int(k) for k in np.flatnonzero(np.diff(flag) != 0) + 1]
    changes = len(flips)
    assert changes == 2 and flag[0] == 0.0, \
        f'dob_enabled flips at {flips} ({changes} changes in the record), expected two'
    assert flag[flips[0]] == 1.0 and flag[flips[1]] == 0.0, 'flips in the wrong direction'
    assert 300 <= flips[0] < flips[1], f'flip steps {flips}: the first one precedes the set'

    # Bumpless transfer, exactly, wherever the switch lands: beyond its Euler step
    # (ki dt e_k-1) the integral takes over the estimate, +delta_k-1 when the DOB comes on
    # and -delta_k-1 when it goes off, so u_k - u_k-1 is one step of the loop: the change
    # of the rest of u_r plus that of delta. Without it u jumps by delta_k-1 itself (0-3 V;
    # a bound relative to delta failed near the disturbance's zero crossings, where delta
    # is small and its rate, which the switch doubles for a step, largest).
    u, delta, u_r = states[:, FIELD['u']], states[:, FIELD['delta']], states[:, FIELD['u_r']]
    i, error = states[:, FIELD['i']], states[:, FIELD['error']]
    ki_dt = loop.experiment().controller.ki * loop.experiment().plant.sample_time
    for k, sign in zip(flips, (1.0, -1.0)):
        absorbed = i[k] - i[k - 1] - ki_dt * error[k - 1]
        assert abs(absorbed - sign * delta[k - 1]) <= 1e-9, (
            f'switch at k={k}: the integral took over {absorbed:.6e} V, the estimate in use '
            f'was {sign * delta[k - 1]:.6e} V')
        rest = abs(u_r[k] - absorbed - u_r[k - 1]) + abs(delta[k] - delta[k - 1])
        jump = abs(u[k] - u[k - 1])
        assert jump <= rest + 1e-9, (f'bump at k={k}: |u_k - u_k-1| = {jump:.3e} V, one step of '
                                     f'the loop is {rest:.3e} V')

    toggles = {flips[0]: True, flips[1]: False}

    def on_step(k, sim_loop):
        if k in toggles:
            controller = sim_loop.controller
            controller.reconfigure(controller.config.with_changes(dob_enabled=toggles[k]))
    result = simulate(loop.experiment(), on_step=on_step)
    assert len(result.t) == n, f'the simulator ran {len(result.t)} steps, the plant {n}'
    sim = sim_columns(result)
    for name in COMPARED:
        worst = float(np.max(np.abs(states[:, FIELD[name]] - sim[name])))
        assert worst <= TOL, \
            f'dob.enabled toggled at {flips}: {name} differs from the simulator by {worst:.3e}'


# -- requirement 8c: rejected parameters ---------------------------------------------------------
REJECTED = [
    ({'dob.tau': -1.0}, False, ('dob.tau', '-1.0')),
    ({'kp': math.nan}, False, ('kp', 'nan')),
    ({'u_min': 60.0}, False, ('u_min', '60.0', '50.0')),
    ({'u_min': 2.0, 'u_max': 1.0}, True, ('u_min', '2.0', '1.0')),
    ({'dob.relative_degree': 1}, False, ('r=1', 'relative degree 2')),
    ({'dob.relative_degree': 3}, False, ('3',)),
    # Valid alone, unstable sampled (core.stability: radius 1.1521 with Pn, no delay).
    ({'dob.tau': 0.0005, 'dob.order': 3}, True, ('spectral radius 1.1521', 'N=3', 'tau=0.0005')),
    # Stable with Pn alone (0.99277), 1.1398 with Pn x 1.25 (dob.check_gain_margin).
    ({'dob.order': 4}, False, ('spectral radius 1.1398', 'Pn x 1.25', 'N=4')),
]


def test_rejected_parameters_change_nothing(probe, loops):
    loop = loops(probe, experiment='sine_disturbance', variant='pid_dob',
                 overrides={'plant': {'duration': 3.0}, 'controller': {'u_max': 50.0}}).start()
    plant = loop.nodes['plant']
    names = ['dob.tau', 'kp', 'u_min', 'u_max', 'dob.relative_degree', 'dob.order']
    probe.wait_for(lambda: probe.count() >= 200, PATIENCE, '200 states', [plant])
    before = probe.get_parameters(names)
    assert before['u_max'] == 50.0 and before['dob.tau'] == 0.001, f'start values {before}'
    for values, atomically, words in REJECTED:
        results = probe.set_parameters(values, atomically=atomically)
        for result in results:
            assert not result.successful, f'{values} accepted, expected a rejection'
            reason = result.reason.lower()
            missing = [w for w in words if w.lower() not in reason]
            assert not missing, f'{values}: reason {result.reason!r} does not name {missing}'
        after = probe.get_parameters(names)
        assert after == before, f'{values} rejected but the values changed: {after}'
    sets_done_at = probe.count()
    assert plant.wait(PATIENCE) == 0, f'plant failed:\n{loop.logs()}'
    states = loop.finish()
    codes = loop.stop()
    assert_clean_exit(loop.nodes['controller'], codes['controller'], 'after rejections')
    steps = len(states)
    assert sets_done_at < steps - 100, \
        f'the sets ended at step {sets_done_at} of {steps}, too late to check the run'
    assert_matches(states, simulate(loop.experiment()), 'run with rejected parameter sets')


# -- requirement 8d: signals, and ros2 run's executables ------------------------------------------
def test_ros2_run_finds_every_executable():
    from importlib.metadata import distribution

    from ament_index_python.packages import get_package_prefix
    os.environ.setdefault('AMENT_PREFIX_PATH', str(ros_helpers.VENV))
    prefix = Path(get_package_prefix('dob_servo'))
    assert prefix.resolve() == ros_helpers.VENV.resolve(), \
        f'ament index prefix of dob_servo is {prefix}, expected {ros_helpers.VENV}'
    scripts = {ep.name for ep in distribution('dob_servo').entry_points
               if ep.group == 'console_scripts'}
    executables = NODES + ('servo', 'recorder', 'player')
    assert set(executables) <= scripts, f'console scripts {sorted(scripts)} lack a node'
    for name in executables:
        path = prefix / 'lib' / 'dob_servo' / name
        assert path.is_file() and os.access(path, os.X_OK), \
            f'ros2 run dob_servo {name}: {path} is missing or not executable'


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_ends_every_node_cleanly(probe, loops, signum):
    # Started from <prefix>/lib/dob_servo/<exe>, the path `ros2 run dob_servo <exe>` runs.
    loop = loops(probe, experiment='sine_disturbance', variant='pid_dob',
                 overrides={'plant': {'duration': 0.0}}, exe_dir=ros_helpers.ROS2_RUN_DIR)
    loop.start()
    probe.wait_for(lambda: probe.count() >= 200, PATIENCE, '200 states', loop.nodes.values())
    codes = loop.stop(signum)
    for name in NODES:
        assert_clean_exit(loop.nodes[name], codes[name], signal.Signals(signum).name)


# -- requirement 8e: a dead peer ------------------------------------------------------------------
def test_dead_controller_stops_plant_with_one_line_error(probe, loops):
    # peer_timeout is set to 1 s once the loop runs (ros2 param set plant peer_timeout 1.0):
    # given at start-up (-p peer_timeout:=1.0) the plant can time out on step 0 while the
    # disturbance node's step-0 sample is still being delivered after discovery.
    timeout = 1.0
    loop = loops(probe, experiment='sine_disturbance', variant='pid_dob',
                 overrides={'plant': {'duration': 0.0}}).start()
    plant = loop.nodes['plant']
    probe.wait_for(lambda: probe.count() >= 200, PATIENCE, '200 states', loop.nodes.values())
    result = probe.set_parameters({'peer_timeout': timeout}, node='plant')[0]
    assert result.successful, f'peer_timeout:={timeout} rejected: {result.reason}'
    probe.wait_for(lambda: probe.count() >= 300, PATIENCE, '300 states', loop.nodes.values())
    loop.nodes['controller'].kill()
    killed = time.monotonic()
    code = plant.wait(PATIENCE)
    elapsed = time.monotonic() - killed
    out = plant.output()
    assert code not in (0, None), f'plant exited with {code} after its controller died:\n{out}'
    assert elapsed >= 0.8 * timeout, \
        f'plant stopped {elapsed:.2f} s after the kill, peer_timeout is {timeout} s'
    errors = [line for line in out.splitlines() if 'error: no command' in line]
    assert len(errors) == 1, f'expected one "error: no command" line:\n{out}'
    # How long the plant itself saw no command when it stopped (its own clock: the
    # exit and the teardown after it take longer on a loaded host, the detection not).
    silent = re.search(r'within ([0-9.]+) s', errors[0])
    assert silent, f'the error does not say how long the plant waited: {errors[0]}'
    assert float(silent.group(1)) <= timeout + 1.5, \
        f'plant waited {silent.group(1)} s for a command, peer_timeout is {timeout} s'
    assert 'Traceback' not in out, f'plant printed a traceback:\n{out}'
    codes = loop.stop()
    for name in ('reference', 'disturbance'):
        assert_clean_exit(loop.nodes[name], codes[name], 'after the dead-peer stop')


def test_source_lead_shorter_than_clock_every_stops_plant_with_a_hint(probe, loops):
    """/clock every 10 steps with a disturbance 1 step ahead stalls at step 2: a clear error."""
    loop = loops(probe, experiment='sine_disturbance', variant='pid_dob', extra_args={
        'disturbance': ['-p', 'lookahead_steps:=1'], 'plant': ['-p', 'peer_timeout:=1.0']})
    assert loop.experiment().plant.duration > 0
    loop.start()
    plant = loop.nodes['plant']
    code = plant.wait(PATIENCE)
    out = plant.output()
    assert code == 3, f'plant exit {code}, expected 3 (a silent peer):\n{out}'
    errors = [line for line in out.splitlines() if 'error: no disturbance for step 2 ' in line]
    assert len(errors) == 1 and 'lookahead_steps >= 10' in errors[0], \
        f'expected one error naming step 2 and the lookahead rule:\n{out}'
    assert 'Traceback' not in out, f'plant printed a traceback:\n{out}'
    loop.stop()


def test_realtime_plant_applies_each_disturbance_at_its_stamp_and_zeroes_stale_command(
        probe, tmp_path):
    """
    Realtime: d stamped ahead waits for its step; u is held, then zeroed after the timeout.

    Also: bad commands are counted, never applied; realtime_cpu pins every plant thread.
    """
    import json
    from dob_servo.wire.topics import COMMAND, DISTURBANCE, PLANT_STATE, PLANT_STATE_FIELDS
    from dob_servo.runtime.messages import joint_state, SERVO_QOS
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    stats = tmp_path / 'stats.json'
    timeout = 0.05
    cpu = max(os.sched_getaffinity(0))
    plant = NodeProcess('plant', ros_helpers.BIN / 'plant', sine_disturbance_args([
        '-p', 'mode:=realtime', '-p', 'duration:=1.0', '-p', f'command_timeout:={timeout}',
        '-p', 'wait_for_subscribers:=0', '-p', 'wait_for_clock_subscribers:=0',
        '-p', 'wait_for_state_subscribers:=1', '-p', f'stats_file:={stats}',
        '-p', f'realtime_cpu:={cpu}']), tmp_path)
    node = probe.node
    rows = []
    cmd_pub = node.create_publisher(JointState, COMMAND, SERVO_QOS)
    dist_pub = node.create_publisher(JointState, DISTURBANCE, SERVO_QOS)
    try:
        probe.wait_for(lambda: cmd_pub.get_subscription_count() > 0
                       and dist_pub.get_subscription_count() > 0, PATIENCE, 'the plant', [plant])
        for stamp_ms, d in ((200, 1.0), (300, -1.0)):  # sent now, due later
            dist_pub.publish(joint_state('servo', stamp_ms * 1_000_000, effort=[d]))
        sub = node.create_subscription(Float64MultiArray, PLANT_STATE,
                                       lambda m: rows.append(list(m.data)),
                                       ros_helpers.deep_servo_qos())
        probe.wait_for(lambda: len(rows) >= 50, PATIENCE, '50 realtime steps', [plant])
        affinity = thread_cpus(plant.pid)
        # The realtime plant reads the newest command (keep-last 1): each one is published
        # once the plant has stepped a few times since the last, so none replaces another.
        for command in (joint_state('servo', 0, effort=[float('nan')]),  # counted, not applied
                        joint_state('other_joint', 0, effort=[5.0]),
                        b'\x00\x01\x00\x00\x07\x00',  # truncated CDR, published raw
                        joint_state('servo', 0, effort=[2.0])):
            seen = len(rows)
            probe.wait_for(lambda: len(rows) >= seen + 5, PATIENCE, '5 more realtime steps',
                           [plant])
            cmd_pub.publish(command)
        code = plant.wait(PATIENCE)
        out = plant.output()
        node.destroy_subscription(sub)
    finally:
        node.destroy_publisher(cmd_pub)
        node.destroy_publisher(dist_pub)
        plant.close()
    assert code == 0, f'plant exit {code}:\n{out}'
    data = np.array(rows)
    t, u, d = (data[:, PLANT_STATE_FIELDS.index(name)] for name in ('t', 'u', 'disturbance'))
    expected_d = np.where(t < 0.2 - 1e-9, 0.0, np.where(t < 0.3 - 1e-9, 1.0, -1.0))
    np.testing.assert_array_equal(d, expected_d, err_msg='d must apply from the step of its stamp')
    held = np.flatnonzero(u == 2.0)
    assert held.size > 0, 'the command was never applied'
    assert np.all(np.diff(held) == 1) and np.all(u[held[-1] + 1:] == 0.0), \
        f'u must be 2.0 for one stretch, then 0: {u.tolist()}'
    assert held.size <= round(timeout / 1e-3) + 5, \
        f'u held for {held.size} steps; command_timeout is {timeout} s'
    assert np.all(np.isin(u, (0.0, 2.0))), f'a bad command reached the plant: {u.tolist()}'
    plant_stats = json.loads(stats.read_text())
    faults = plant_stats['faults']
    assert faults['watchdog'] > 0, f'the watchdog never zeroed the command: {faults}'
    assert plant_stats['cpu_affinity'] == f'pinned to CPU {cpu}', plant_stats['cpu_affinity']
    assert set(affinity.values()) == {str(cpu)}, f'threads not all on CPU {cpu}: {affinity}'
    assert faults['bad_command'] == 3, \
        f'expected the NaN, the wrong joint and the truncated bytes counted: {faults}'


# -- requirement 8f: bad input --------------------------------------------------------------------
MALFORMED = '/controller:\n  ros__parameters:\n    kp: [1.0, 2.0\n    ki: 3.0\n'


def test_malformed_params_file_gives_one_line_error(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(MALFORMED, encoding='utf-8')
    for name in NODES:
        code, out, err = ros_helpers.run_executable(ros_helpers.BIN / name,
                                                    ['--ros-args', '--params-file', str(bad)])
        text = out + err
        assert code not in (0, None), f'{name} accepted a malformed params file:\n{text}'
        assert 'Traceback' not in text, f'{name} printed a traceback:\n{text}'
        assert f'[{name}] error:' in err and str(bad) in err, \
            f'{name}: no one-line error naming the file:\n{text}'


def test_run_experiment_rejects_malformed_experiment_file(tmp_path):
    # A copy of the script beside a config tree whose experiment file is malformed.
    (tmp_path / 'scripts').mkdir()
    for script in ('run_experiment.sh', 'domain.sh'):
        shutil.copy(ros_helpers.REPO / 'scripts' / script, tmp_path / 'scripts')
    shutil.copytree(ros_helpers.REPO / 'config', tmp_path / 'config')
    (tmp_path / 'config' / 'experiments' / 'broken.yaml').write_text(MALFORMED, encoding='utf-8')
    code, out, err = ros_helpers.run_executable(
        'bash', [str(tmp_path / 'scripts' / 'run_experiment.sh'), 'broken', 'pid_dob',
                 str(tmp_path / 'out' / 'run')],
        timeout=60.0, DOB_SERVO_VENV=str(ros_helpers.VENV), DOB_SERVO_RECORD='0')
    assert code == 2, f'run_experiment.sh exited {code} on a malformed file:\n{out}{err}'
    assert 'Traceback' not in out + err, f'traceback:\n{out}{err}'
    assert 'error' in err and 'broken.yaml' in err, f'unclear error:\n{err}'
    # Refused before any node ran: nothing of the run is left behind.
    leftovers = sorted(p.name for p in (tmp_path / 'out').glob('run*'))
    assert leftovers == [], f'a refused run left {leftovers}'


@contextmanager
def wired(probe, process, publish, subscribe, callback):
    """
    Connect the probe to a node process: yield a publisher once both links match.

    ``publish`` and ``subscribe`` are ``(type, topic)``; ``callback`` gets each
    message the node sends. Everything is torn down (the process closed) on exit.
    """
    from dob_servo.runtime.messages import SERVO_QOS
    node = probe.node
    pub = node.create_publisher(*publish, SERVO_QOS)
    sub = node.create_subscription(*subscribe, callback, SERVO_QOS)
    try:
        probe.wait_for(lambda: pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0,
                       PATIENCE, f'the {process.name} node', [process])
        yield pub
    finally:
        node.destroy_publisher(pub)
        node.destroy_subscription(sub)
        process.close()


def thread_cpus(pid):
    """Return ``{thread id: Cpus_allowed_list}`` of every thread of process `pid`."""
    cpus = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        for line in (task / 'status').read_text(encoding='ascii').splitlines():
            if line.startswith('Cpus_allowed_list:'):
                cpus[task.name] = line.split(':', 1)[1].strip()
    return cpus


def sine_disturbance_args(extra=()):
    """Return the ROS arguments of a node of sine_disturbance/pid_dob, then `extra`."""
    from dob_servo.core.config import experiment_files
    files = [str(p) for p in experiment_files('sine_disturbance', 'pid_dob')]
    return [a for f in files for a in ('--params-file', f)] + list(extra)


@contextmanager
def clock_driven_disturbance(probe, tmp_path, lead, on_message):
    """
    Run a disturbance node `lead` steps ahead, driven by the probe's /clock.

    Yields ``(source, clock_step)``: ``clock_step(k)`` publishes /clock t_k and
    waits for the value of step k + lead. `on_message` gets each disturbance;
    the start-up steps 0..lead have arrived when the block starts.
    """
    from dob_servo.wire.topics import DISTURBANCE
    from dob_servo.runtime.messages import ns_to_stamp, stamp_to_ns
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    source = NodeProcess('disturbance', ros_helpers.BIN / 'disturbance', sine_disturbance_args(
        ['-p', f'lookahead_steps:={lead}']), tmp_path)
    seen = set()

    def on_disturbance(msg):
        seen.add(stamp_to_ns(msg.header.stamp))
        on_message(msg)

    with wired(probe, source, (Clock, '/clock'), (JointState, DISTURBANCE),
               on_disturbance) as pub:

        def clock_step(k):
            clock = Clock()
            ns_to_stamp(k * 1_000_000, clock.clock)
            pub.publish(clock)
            probe.wait_for(lambda: (k + lead) * 1_000_000 in seen, PATIENCE,
                           f'the value of step {k + lead}', [source])

        probe.wait_for(lambda: len(seen) >= lead + 1, PATIENCE, f'the start-up steps 0..{lead}',
                       [source])
        yield source, clock_step


def test_bad_joint_states_are_counted_and_last_command_held(probe, tmp_path):
    from dob_servo.core.config import paper_experiment
    from dob_servo.wire.topics import COMMAND, JOINT_STATES
    from dob_servo.runtime.messages import joint_state
    from sensor_msgs.msg import JointState

    controller = NodeProcess('controller', ros_helpers.BIN / 'controller',
                             sine_disturbance_args(['-p', 'wait_for_reference:=false']),
                             tmp_path)
    commands = []
    with wired(probe, controller, (JointState, JOINT_STATES), (JointState, COMMAND),
               commands.append) as pub:
        sent = [('servo', 0.1), ('servo', 0.2), ('wrong_joint', 0.3), ('servo', math.nan),
                ('servo', 0.4)]
        for k, (joint, y) in enumerate(sent):
            pub.publish(joint_state(joint, k * 1_000_000, position=[y]))
            probe.wait_for(lambda: len(commands) > k, PATIENCE, f'the command of state {k}',
                           [controller])
        assert controller.poll() is None, f'controller died:\n{controller.output()}'
        code = controller.stop(signal.SIGINT)
        out = controller.output()
    offline = ServoController(paper_experiment('sine_disturbance', 'pid_dob').controller)
    u0 = offline.step(0.0, 0.1).u
    u1 = offline.step(0.0, 0.2).u
    # The bad states did not step the controller; at the next good one it resumes from
    # the present state, bumplessly (ServoController.resume_at): the held command again.
    expected = [u0, u1, u1, u1, u1]
    got = [m.effort[0] for m in commands]
    stamps = [m.header.stamp.nanosec for m in commands]
    assert stamps == [k * 1_000_000 for k in range(5)], f'command stamps {stamps}'
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOL,
                               err_msg='commands for good, good, wrong-joint, NaN, good (resumed) '
                                       'states')
    assert code == 0 and 'Traceback' not in out, f'controller exit {code}:\n{out}'
    assert "'bad_joint_state': 2" in out, f'bad joint states not counted:\n{out}'


def test_controller_realtime_priority_from_first_joint_state(probe, tmp_path):
    """realtime_priority: ordinary scheduling until the first joint state, then SCHED_FIFO."""
    from dob_servo.wire.topics import COMMAND, JOINT_STATES
    from dob_servo.runtime.messages import joint_state
    from sensor_msgs.msg import JointState

    controller = NodeProcess('controller', ros_helpers.BIN / 'controller', sine_disturbance_args(
        ['-p', 'wait_for_reference:=false', '-p', 'realtime_priority:=60']), tmp_path)
    commands = []
    with wired(probe, controller, (JointState, JOINT_STATES), (JointState, COMMAND),
               commands.append) as pub:
        before = os.sched_getscheduler(controller.pid)
        pub.publish(joint_state('servo', 0, position=[0.1]))
        probe.wait_for(lambda: commands, PATIENCE, 'the command of state 0', [controller])
        after = os.sched_getscheduler(controller.pid)  # the main (executor) thread
        code = controller.stop(signal.SIGINT)
        out = controller.output()
    assert before == os.SCHED_OTHER, f'policy {before} before the first joint state'
    permitted = os.geteuid() == 0
    assert after == (os.SCHED_FIFO if permitted else os.SCHED_OTHER), \
        f'policy {after} after the first joint state (root: {permitted})\n{out}'
    expected = 'SCHED_FIFO 60' if permitted else 'SCHED_OTHER (SCHED_FIFO not permitted)'
    assert f'executor thread: {expected}' in out, f'the policy was not logged:\n{out}'
    assert code == 0 and 'Traceback' not in out, f'controller exit {code}:\n{out}'


def test_clock_triggered_source_fills_skipped_steps(probe, tmp_path):
    """Under use_sim_time the source answers /clock t_k with every step through k + lead."""
    from dob_servo.runtime.messages import stamp_to_ns

    lead = 3
    got = {}
    with clock_driven_disturbance(
            probe, tmp_path, lead,
            lambda m: got.setdefault(stamp_to_ns(m.header.stamp), []).append(m.effort[0])
            ) as (source, clock_step):
        for k in (1, 2, 7, 8):  # the clock skips 3..6, as a decimated or lost /clock does
            clock_step(k)
        time.sleep(0.2)
        code = source.stop(signal.SIGINT)
        out = source.output()
    stamps = sorted(got)
    last = 8 + lead
    assert stamps == [k * 1_000_000 for k in range(last + 1)], f'published steps {stamps}'
    assert all(len(v) == 1 for v in got.values()), f'a step published twice: {got}'
    expected = [3.0 * math.sin(2.0 * math.pi * k * 1e-3) for k in range(last + 1)]
    np.testing.assert_allclose([got[s][0] for s in stamps], expected, rtol=0, atol=1e-12,
                               err_msg='d(t_k) = 3 sin(2 pi t_k) of sine_disturbance')
    assert code == 0 and 'Traceback' not in out, f'disturbance exit {code}:\n{out}'
    assert 'trigger: clock' in out, f'the node did not report its trigger:\n{out}'


def test_source_amplitude_and_frequency_change_at_next_unpublished_step(probe, tmp_path):
    """ros2 param set on the disturbance: new amplitude, then new frequency without a jump."""
    from dob_servo.runtime.messages import stamp_to_ns

    got = {}
    with clock_driven_disturbance(
            probe, tmp_path, 3,
            lambda m: got.setdefault(stamp_to_ns(m.header.stamp), m.effort[0])
            ) as (source, clock_step):
        clock_step(1)  # published through step 4
        for values in ({'amplitude': 5.0}, {'frequency_hz': 2.0}):
            result = probe.set_parameters(values, node='disturbance')[0]
            assert result.successful, f'{values} rejected: {result.reason}'
            clock_step(2 if 'amplitude' in values else 3)
        rejected = probe.set_parameters({'frequency_hz': -1.0}, node='disturbance')[0]
        clock_step(4)
        code = source.stop(signal.SIGINT)
        out = source.output()
    assert not rejected.successful, 'a negative frequency must be refused'
    t = np.arange(8) * 1e-3
    expected = 3.0 * np.sin(2 * np.pi * t)  # steps 0..4: before the change
    expected[5] = 5.0 * np.sin(2 * np.pi * t[5])  # the first step not yet published
    # Steps 6, 7: 2 Hz from the phase the 1 Hz wave had at t_6 (no jump; the refused
    # frequency changes nothing).
    expected[6:] = 5.0 * np.sin(2 * np.pi * t[6] + 2 * np.pi * 2.0 * (t[6:] - t[6]))
    np.testing.assert_allclose([got[k * 1_000_000] for k in range(8)], expected, rtol=0,
                               atol=1e-12, err_msg='d before and after the runtime changes')
    assert code == 0 and 'Traceback' not in out, f'disturbance exit {code}:\n{out}'


def test_joint_state_triggered_source_answers_each_state(probe, tmp_path):
    """Trigger joint_states: state k brings the steps through k + lead; going back restarts."""
    from dob_servo.wire.topics import DISTURBANCE, JOINT_STATES
    from dob_servo.runtime.messages import joint_state
    from sensor_msgs.msg import JointState

    source = NodeProcess('disturbance', ros_helpers.BIN / 'disturbance', sine_disturbance_args(
        ['-p', 'trigger:=joint_states', '-p', 'lookahead_steps:=2']), tmp_path)
    got = []
    with wired(probe, source, (JointState, JOINT_STATES), (JointState, DISTURBANCE),
               got.append) as pub:
        probe.wait_for(lambda: len(got) >= 3, PATIENCE, 'the start-up steps 0..2', [source])
        for k, joint in ((0, 'servo'), (1, 'wrong_joint'), (2, 'servo')):
            pub.publish(joint_state(joint, k * 1_000_000, position=[0.0]))
        probe.wait_for(lambda: len(got) >= 5, PATIENCE, 'steps 3 and 4', [source])
        pub.publish(joint_state('servo', 0, position=[0.0]))  # a new run from t = 0
        probe.wait_for(lambda: len(got) >= 8, PATIENCE, 'steps 0..2 of the new run', [source])
        time.sleep(0.2)
        code = source.stop(signal.SIGINT)
        out = source.output()
    stamps = [m.header.stamp.nanosec // 1_000_000 for m in got]
    assert stamps == [0, 1, 2, 3, 4, 0, 1, 2], f'published steps {stamps}'
    assert code == 0, f'disturbance exit {code}:\n{out}'
    assert "'bad_joint_state': 1" in out, f'the wrong joint was not counted:\n{out}'


def test_clock_trigger_without_sim_time_is_a_user_error(tmp_path):
    """A clock trigger with use_sim_time false: exit 2 and one clear line, no traceback."""
    source = NodeProcess('reference', ros_helpers.BIN / 'reference', sine_disturbance_args(
        ['-p', 'use_sim_time:=false', '-p', 'trigger:=clock']), tmp_path)
    try:
        code = source.wait(PATIENCE)
        out = source.output()
    finally:
        source.close()
    assert code == 2, f'exit code {code}:\n{out}'
    assert "trigger 'clock' needs use_sim_time true" in out and 'Traceback' not in out, \
        f'unclear error:\n{out}'
