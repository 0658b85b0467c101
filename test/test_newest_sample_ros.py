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
The controller answers the newest joint state in realtime, every one in lockstep (issue 11 req 1).

Once the controller has answered joint state 0, the probe publishes states 1
to BACKLOG - 1 (1-ms stamps) in one burst, faster than a controller step. In
realtime (keep-last 1) the controller answers fewer than all, in stamp order,
ends with the newest, and its closing summary counts every one it skipped. In
lockstep, sent one at a time as a lockstep plant sends them, it answers them
all, in order, and skips none.
"""

import ast
import re

from dob_servo.core.config import experiment_files
from dob_servo.core.sample_alignment import MAX_CATCH_UP_STEPS
from dob_servo.wire.topics import JOINT_STATES
import numpy as np
import pytest

import ros_helpers
from ros_helpers import FIELD, NodeProcess, PATIENCE

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
BACKLOG = 500


def answer_backlog(probe, tmp_path, mode, paced=False):
    """
    Publish the backlog to the controller in `mode`; return (answered steps, faults).

    `paced`: each joint state only once the one before it was answered, as a
    lockstep plant sends them (a lockstep controller refuses a burst: exit 2,
    ``test_shared_settings_ros``).
    """
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.messages import joint_state, SERVO_QOS
    pub = probe.node.create_publisher(JointState, JOINT_STATES, SERVO_QOS)
    files = [a for f in experiment_files('sine_disturbance', 'pid_dob')
             for a in ('--params-file', str(f))]
    controller = NodeProcess('controller', ros_helpers.BIN / 'controller',
                             [*files, '-p', f'mode:={mode}', '-p', 'wait_for_reference:=false'],
                             tmp_path)

    def answered(k):
        return lambda: any(abs(row[FIELD['t']] - k / 1e3) < 1e-9 for row in probe.rows)
    probe.reset()  # the module's probe holds the states of the tests before
    try:
        # In realtime the controller's reader and writer are volatile (ros2_control's QoS):
        # a sample sent before they match is not delivered, so wait for both matches.
        probe.wait_for(lambda: pub.get_subscription_count() > 0
                       and probe.sub.get_publisher_count() > 0, PATIENCE,
                       "the controller's /joint_states reader and state writer", (controller,))
        pub.publish(joint_state('servo', 0, [0.0], [0.0], [0.0]))
        probe.wait_for(answered(0), PATIENCE, 'the answer to joint state 0', (controller,))
        for k in range(1, BACKLOG):
            if paced:
                probe.wait_for(answered(k - 1), PATIENCE, f'the answer to joint state {k - 1}',
                               (controller,))
            pub.publish(joint_state('servo', k * 1_000_000, [0.0], [0.0], [0.0]))
        probe.wait_for(answered(BACKLOG - 1), PATIENCE,
                       f'the answer to joint state {BACKLOG - 1}', (controller,))
        code = controller.stop()
        text = controller.output()
    finally:
        controller.close()
        probe.node.destroy_publisher(pub)
    assert code == 0, f'controller exit {code}:\n{text}'
    found = re.search(r'\[controller\] (\d+) steps; faults (\{[^}]*\})', text)
    assert found, f'no closing summary:\n{text}'
    steps = np.rint(np.array([row[FIELD['t']] for row in probe.rows]) * 1e3).astype(int)
    return steps, int(found.group(1)), ast.literal_eval(found.group(2))


def test_realtime_answers_the_newest_joint_state_and_counts_the_skipped(probe, tmp_path):
    steps, core_steps, faults = answer_backlog(probe, tmp_path, 'realtime')
    assert np.all(np.diff(steps) > 0), f'answered out of order or twice: {steps[:20]}...'
    assert steps[-1] == BACKLOG - 1, f'the last answer is to step {steps[-1]}'
    assert steps.size < BACKLOG, \
        f'all {BACKLOG} joint states of the backlog answered: they were queued'
    skipped = int(np.sum(np.diff(steps) - 1))
    counted = faults['skipped_joint_states']
    assert counted == skipped, f'skip count {counted}, the gaps of the stamps say {skipped}'
    assert skipped > 0, 'no joint state skipped'
    # The core steps once per answered state and once per skipped one before it (y
    # interpolated), at most MAX_CATCH_UP_STEPS per gap: its filters keep their sample time.
    gaps = np.diff(steps) - 1
    expected = steps.size + int(np.minimum(gaps, MAX_CATCH_UP_STEPS).sum())
    assert core_steps == expected, \
        (f'the core ran {core_steps} steps; {steps.size} answered and '
         f'{int(gaps.sum())} skipped (at most {MAX_CATCH_UP_STEPS} a gap) give '
         f'{expected}')


def test_lockstep_answers_every_joint_state(probe, tmp_path):
    """Joint states sent as a lockstep plant sends them: every one answered, in order."""
    steps, core_steps, faults = answer_backlog(probe, tmp_path, 'lockstep', paced=True)
    assert core_steps == steps.size, \
        f'summary says {core_steps} steps, the probe got {steps.size} states'
    np.testing.assert_array_equal(steps, np.arange(BACKLOG),
                                  err_msg='lockstep must answer every joint state, in order')
    assert faults['skipped_joint_states'] == 0, f'lockstep skipped: {faults}'
