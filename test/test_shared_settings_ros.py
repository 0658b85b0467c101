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
Shared settings and checked designs in real node processes (issue 10, requirements 5, 6).

A controller whose sample_time is not the step of the plant's stamps stops
with exit 2 naming both, whichever node was set apart; with the one
``/**`` value changed for every node the loop runs and equals the simulator.
A design unstable under a model gain error stops the controller at start-up.
"""

from dob_servo.core.config import experiment_files
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

import ros_helpers
from ros_helpers import FIELD, Loop, NodeProcess, PATIENCE
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def paper_args():
    """Return the --params-file arguments of sine_disturbance/pid_dob."""
    return [a for f in experiment_files('sine_disturbance', 'pid_dob')
            for a in ('--params-file', str(f))]


def test_design_unstable_under_gain_error_stops_the_controller():
    """N = 4 / r = 2 at 1 ms: stable with Pn (0.99277), 1.1398 with Pn x 1.25: exit 2."""
    code, out, err = ros_helpers.run_executable(
        ros_helpers.BIN / 'controller', ['--ros-args', *paper_args(), '-p', 'dob.order:=4'],
        timeout=PATIENCE)
    text = out + err
    assert code == 2, f'controller exit {code}, expected 2:\n{text}'
    assert 'Traceback' not in text, f'traceback:\n{text}'
    errors = [line for line in err.splitlines() if '[controller] error:' in line]
    assert len(errors) == 1 and 'spectral radius 1.1398' in errors[0] \
        and 'Pn x 1.25' in errors[0], f'expected one line naming 1.1398 and Pn x 1.25:\n{text}'


def run_until_exit(probe, workdir, extra_args, stopped):
    """Start sine_disturbance/pid_dob with `extra_args`; return `stopped`'s code and logs."""
    loop = Loop(probe, workdir, 'sine_disturbance', 'pid_dob',
                overrides={'plant': {'duration': 1.0, 'peer_timeout': 2.0}},
                extra_args=extra_args)
    # A node of the last test that was stopped by a kill may linger in the graph a while.
    topics = ('/servo/controller_state', '/servo/reference', '/servo/disturbance', '/clock')
    probe.wait_for(lambda: not any(probe.node.count_publishers(t) for t in topics), PATIENCE,
                   'the nodes of the last test to leave the graph')
    try:
        loop.start()
        code = loop.nodes[stopped].wait(PATIENCE)
        loop.stop()
        return code, loop.nodes[stopped].output(), loop.logs()
    finally:
        loop.close()


@pytest.mark.parametrize('node, stopped, words', [
    # The controller reads the plant's /joint_states and the reference node's set-points:
    # either stamps (whichever come first) show its 2 ms apart from their 1 ms.
    ('controller', 'controller', ('controller sample_time 0.002 s', 'stamps advance by 0.001 s')),
    # The plant reads the disturbance node's samples before it steps.
    ('plant', 'plant', ('plant sample_time 0.002 s', 'stamps advance by 0.001 s')),
])
def test_a_sample_time_set_on_one_node_stops_the_run(probe, tmp_path, node, stopped, words):
    """-p sample_time:=0.002 on the controller or on the plant alone: exit 2 naming both."""
    code, out, logs = run_until_exit(probe, tmp_path, {node: ['-p', 'sample_time:=0.002']},
                                     stopped)
    assert code == 2, f'{stopped} exit {code}, expected 2:\n{logs}'
    missing = [w for w in words if w not in out]
    assert not missing and 'Traceback' not in out, f'the error lacks {missing}:\n{out}'


@pytest.mark.parametrize('source, stopped, words', [
    ('disturbance', 'plant', ('plant sample_time 0.001 s', '/servo/disturbance stamps advance '
                              "by 0.002 s (the disturbance node's sample_time)")),
    ('reference', 'controller', ('controller sample_time 0.001 s', '/servo/reference stamps '
                                 "advance by 0.002 s (the reference node's sample_time)")),
])
def test_a_sample_time_set_on_one_source_stops_its_reader(probe, tmp_path, source, stopped,
                                                          words):
    """-p sample_time:=0.002 on a source alone: the node reading its samples exits 2."""
    code, out, logs = run_until_exit(probe, tmp_path, {source: ['-p', 'sample_time:=0.002']},
                                     stopped)
    assert code == 2, f'{stopped} exit {code}, expected 2:\n{logs}'
    missing = [w for w in words if w not in out]
    assert not missing and 'Traceback' not in out, f'the error lacks {missing}:\n{out}'


def test_one_shared_sample_time_changed_for_every_node_runs(probe, tmp_path):
    """/** sample_time 0.002 (a params file after paper.yaml): runs; equals the simulator."""
    loop = Loop(probe, tmp_path, 'sine_disturbance', 'pid_dob',
                overrides={'**': {'sample_time': 0.002}, 'plant': {'duration': 1.0}})
    experiment = loop.experiment()
    assert experiment.plant.sample_time == 0.002 == experiment.controller.sample_time, \
        'the simulator does not read /**'
    try:
        states = loop.run()
        codes = loop.stop()
    finally:
        loop.close()
    assert codes['controller'] == 0, f'controller exit {codes}:\n{loop.logs()}'
    result = simulate(experiment)
    assert states.shape[0] == len(result.t) == 500, f'{states.shape[0]} states, 500 expected'
    np.testing.assert_allclose(states[:, FIELD['t']], result.t, rtol=0, atol=1e-12,
                               err_msg='stamps are not k * 2 ms')
    for name, sim in (('y', result.y), ('u', result.u), ('delta', result.delta)):
        np.testing.assert_allclose(states[:, FIELD[name]], sim, rtol=0, atol=1e-9,
                                   err_msg=f'{name} differs from the simulator at dt = 2 ms')


def test_strict_node_stops_on_an_unknown_name(tmp_path):
    """DOB_SERVO_STRICT=1 in a real process: exit 2 naming the misspelt parameter."""
    path = tmp_path / 'typo.yaml'
    path.write_text('/controller:\n  ros__parameters:\n    kp_typo: 3.0\n', encoding='utf-8')
    code, out, err = ros_helpers.run_executable(
        ros_helpers.BIN / 'controller', ['--ros-args', *paper_args(), '--params-file', str(path)],
        timeout=PATIENCE, DOB_SERVO_STRICT='1')
    assert code == 2 and "'kp_typo'" in err and 'Traceback' not in err, \
        f'strict controller exit {code}:\n{out}{err}'


def test_a_lockstep_controller_stops_when_the_plant_does_not_wait(probe, tmp_path):
    """
    60 joint states sent at once, as a realtime plant ahead of its controller: exit 2.

    Each was sent before the controller's command of the step before it, which a
    lockstep plant cannot do; the controller names the cause and the fix.
    """
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.messages import joint_state, SERVO_QOS
    from dob_servo.wire.topics import JOINT_STATES
    controller = NodeProcess('controller', ros_helpers.BIN / 'controller',
                             [*paper_args(), '-p', 'wait_for_reference:=false'], tmp_path)
    publisher = probe.node.create_publisher(JointState, JOINT_STATES, SERVO_QOS)
    try:
        probe.wait_for(lambda: publisher.get_subscription_count() > 0, PATIENCE,
                       'the controller', [controller])
        for k in range(60):
            publisher.publish(joint_state('servo', k * 1_000_000, position=[0.0],
                                          velocity=[0.0], effort=[0.0]))
        code = controller.wait(PATIENCE)
        out = controller.output()
    finally:
        probe.node.destroy_publisher(publisher)
        controller.close()
    assert code == 2, f'controller exit {code}, expected 2:\n{out}'
    errors = [line for line in out.splitlines() if '[controller] error:' in line]
    assert len(errors) == 1 and 'mode lockstep, but the plant does not wait' in errors[0] \
        and 'set mode:=realtime on the controller too' in errors[0] and 'Traceback' not in out, \
        f'expected one error line naming the cause and the fix:\n{out}'


def test_composed_nodes_of_two_modes_are_refused(tmp_path):
    """The servo with mode realtime on /plant alone (a params file): exit 2 naming both modes."""
    path = tmp_path / 'plant_realtime.yaml'
    path.write_text(yaml.safe_dump({'/plant': {'ros__parameters': {'mode': 'realtime'}}}),
                    encoding='utf-8')
    code, out, err = ros_helpers.run_executable(
        ros_helpers.BIN / 'servo', ['--ros-args', *paper_args(), '--params-file', str(path)],
        timeout=PATIENCE)
    text = out + err
    assert code == 2, f'servo exit {code}, expected 2:\n{text}'
    assert "the plant's mode is realtime and the controller's lockstep" in text \
        and 'Traceback' not in text, f'expected the two modes named:\n{text}'
