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
No setting traps the loop (issue 19 req 5), with the real controller node over DDS.

- A command range that excludes 0 V is refused, naming the values: at start-up
  (exit 2, one line) and on a runtime set (the set fails with the reason).
- The trap: joint states beyond ``position_plausible_limit`` are answered
  with the last command held. This test plays the plant: it publishes each
  joint state once the command of the previous one came (lockstep), the
  position chosen by the test. Back within the bound (at another position),
  the controller resumes from there bumplessly: with the DOB off, the PID at
  the same inputs sends the held command again (exact: u = kp e + I, I set to
  u_held - kp e), where the old controller's derivative saw the jump. After a
  ``~/reset`` (std_srvs/Trigger) while the state is implausible, 0 V is held,
  and back within the bound it resumes from 0 V, bumplessly too.
"""

import threading

import pytest

from ros_helpers import BIN, NodeProcess, PATIENCE, REPO

pytestmark = pytest.mark.ros
CONFIG = REPO / 'config'
PARAMS = ['--params-file', str(CONFIG / 'paper.yaml'),
          '--params-file', str(CONFIG / 'controllers' / 'pid.yaml'),
          '--params-file', str(CONFIG / 'experiments' / 'step_disturbance.yaml')]
#: One step (s, ns) of the paper's loop.
DT, DT_NS = 1e-3, 1_000_000
#: Rounding allowed on a command the PID rebuilds from its integral (V).
ROUNDING = 1e-9


class FakePlant:
    """The test as the plant: publish a joint state, wait for the command that answers it."""

    def __init__(self, probe):
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger

        from dob_servo.runtime.messages import JOINT_STATES_QOS, SERVO_QOS
        from dob_servo.wire.topics import COMMAND, JOINT_STATES
        self.node = probe.node
        self.pub = self.node.create_publisher(JointState, JOINT_STATES, JOINT_STATES_QOS)
        self.commands = {}
        self.arrived = threading.Condition()
        self.sub = self.node.create_subscription(JointState, COMMAND, self._on_command,
                                                 SERVO_QOS)
        self.reset_client = self.node.create_client(Trigger, '/controller/reset')
        self.k = 0

    def _on_command(self, msg):
        from dob_servo.runtime.messages import stamp_to_ns
        with self.arrived:
            self.commands[stamp_to_ns(msg.header.stamp)] = msg.effort[0]
            self.arrived.notify_all()

    def step(self, y, controller):
        """Publish the joint state of step k at position `y` (rad); return its command (V)."""
        from dob_servo.runtime.messages import joint_state
        ns = self.k * DT_NS
        self.pub.publish(joint_state('servo', ns, position=[y], velocity=[0.0], effort=[0.0]))
        self.k += 1
        with self.arrived:
            if not self.arrived.wait_for(lambda: ns in self.commands, PATIENCE):
                raise AssertionError(f'no command for step {self.k - 1} within {PATIENCE} s:\n'
                                     f'{controller.output()}')
            return self.commands[ns]

    def reset(self):
        """Call /controller/reset; return the response."""
        from std_srvs.srv import Trigger
        assert self.reset_client.wait_for_service(timeout_sec=PATIENCE), 'no /controller/reset'
        future = self.reset_client.call_async(Trigger.Request())
        with self.arrived:
            self.arrived.wait_for(future.done, PATIENCE)
        assert future.done(), f'/controller/reset did not answer within {PATIENCE} s'
        return future.result()


def start_controller(tmp_path, *extra):
    return NodeProcess('controller', BIN / 'controller',
                       PARAMS + ['-p', 'wait_for_reference:=false', '-p',
                                 'position_plausible_limit:=10.0', *extra], tmp_path)


def test_command_range_without_zero_is_refused_at_start_up(tmp_path):
    controller = start_controller(tmp_path, '-p', 'u_min:=5.0')
    try:
        code = controller.wait(PATIENCE)
        out = controller.output()
    finally:
        controller.close()
    assert code == 2, f'controller exit {code} with u_min 5 V, wanted 2:\n{out}'
    assert 'must contain 0 V, got u_min=5.0, u_max=inf' in out and 'Traceback' not in out, \
        f'the refusal does not name the range and the values:\n{out}'


def test_trap_is_refused_then_held_state_recovers_bumplessly(probe, tmp_path):
    controller = start_controller(tmp_path)
    plant = FakePlant(probe)
    try:
        for values in ({'u_min': 5.0}, {'u_max': -1.0}):
            result = probe.set_parameters(values)[0]
            name, value = next(iter(values.items()))
            assert not result.successful and 'must contain 0 V' in result.reason \
                and f'{name}={value}' in result.reason, \
                f'{values} not refused with the reason naming it: {result}'
        kp = probe.get_parameters(['kp'])['kp']
        assert probe.get_parameters(['dob.enabled'])['dob.enabled'] is False, 'pid.yaml: DOB off'
        for _ in range(200):  # the PID pulls the axis from 0.5 rad to r = 0: u builds up
            plant.step(0.5, controller)
        u_before = plant.step(0.5, controller)
        held = [plant.step(2000.0, controller) for _ in range(20)]  # beyond the bound (10 rad)
        assert held == [u_before] * 20, \
            f'the implausible states were not answered with the last command {u_before}: {held}'
        # Back within the bound at another position: the same command, then the PID moves on.
        u_back = plant.step(3.0, controller)
        assert abs(u_back - u_before) <= ROUNDING, \
            f'resume at y = 3 rad: u = {u_back} V after {u_before} V held, a bump of ' \
            f'{u_back - u_before:.3g} V (the derivative alone would see 2.5 rad in one step)'
        u_next = plant.step(3.0, controller)
        ki = probe.get_parameters(['ki'])['ki']
        assert abs(u_next - (u_back + ki * DT * (0.0 - 3.0))) <= ROUNDING, \
            f'the step after the resume: u = {u_next} V, the PID gives ' \
            f'{u_back + ki * DT * -3.0} V (kp {kp}, ki {ki})'
        # The trap again, then ~/reset: 0 V held, and the resume continues from 0 V.
        plant.step(2000.0, controller)
        response = plant.reset()
        assert response.success and 'holding 0 V' in response.message, \
            f'reset while the state is implausible: {response}'
        zeros = [plant.step(2000.0, controller) for _ in range(5)]
        assert zeros == [0.0] * 5, f'after the reset the implausible states got {zeros}, not 0 V'
        u_reset = plant.step(1.0, controller)
        assert abs(u_reset) <= ROUNDING, \
            f'resume after the reset at y = 1 rad: u = {u_reset} V, not 0 V (bumpless)'
        code = controller.stop()
        out = controller.output()
    finally:
        controller.close()
    assert code == 0 and 'resumed at t=' in out, f'controller exit {code}:\n{out}'
    assert 'fault at t=0.201 s: bad joint state' in out, \
        f'the closing fault line does not name the first held state (step 201):\n{out}'
