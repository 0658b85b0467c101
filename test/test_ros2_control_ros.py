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
The controller against a ros2_control robot's topics, in realtime.

The robot is a stand-in written here with plain rclpy, none of the package's
node code: a joint_state_broadcaster-like writer of ``/joint_states`` with
three joints, default QoS (reliable, volatile, keep last 10) and stamps from
its own clock (an epoch of its own, jittered by +-0.2 ms), and a
forward-command-controller-like reader of ``std_msgs/Float64MultiArray`` on
``/effort_controller/commands`` (default QoS) whose one element drives the
joint and is mirrored into its effort state, as ros2_control's mock hardware
does. The joint is the paper's plant P(s), discretised here with scipy (ZOH),
with the 1 Hz, 3 V input disturbance. No ``/clock``, no reference node.
"""

import math
import sys
import time

import numpy as np
import pytest
import ros_helpers
from ros_helpers import NodeProcess, summary_faults
from scipy import signal

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The paper's actual plant P(s) = (15.985 s + 18.75) / (0.239 s^3 + 10.107 s^2 + 0.634 s
#: + 0.00677) (rad/V), written out here, and its 1 kHz step.
PLANT_NUM = (15.985, 18.75)
PLANT_DEN = (0.239, 10.107, 0.634, 0.00677)
DT = 1e-3
#: The input disturbance: 3 V at 1 Hz.
DISTURBANCE_AMPLITUDE = 3.0
DISTURBANCE_HZ = 1.0
#: The robot's joints; the controller's is the middle one.
JOINTS = ('shoulder', 'axis', 'wrist')
JOINT = 'axis'
#: Jitter of the stand-in's stamps (s, uniform +-): its controller manager's clock.
STAMP_JITTER = 2e-4
#: Wall time of each run (s), and the start of the judged part (s): after the first second.
RUN = 5.0
JUDGED_FROM = 1.0
COMMANDS_TOPIC = '/effort_controller/commands'


class Ros2ControlStandIn:
    """
    A one-axis ros2_control robot: joint_state_broadcaster + forward command controller.

    A thread steps P(s) at absolute 1-ms deadlines with the newest command
    (held; 0 V before the first) plus the disturbance, and publishes the joint
    states of the three joints after each step; the command is mirrored into
    the effort state. A deadline missed by more than a period skips to the
    next one: that update publishes nothing, and the axis still moves.
    """

    def __init__(self):
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=ros_helpers.DOMAIN)
        self.node = rclpy.create_node('controller_manager', context=self.context)
        default_qos = QoSProfile(depth=10)  # reliable, volatile, keep last 10
        self.joint_states = self.node.create_publisher(JointState, '/joint_states',
                                                       default_qos)
        # Taken by the stepping thread itself (no executor thread to share the GIL with).
        self.commands = self.node.create_subscription(
            Float64MultiArray, COMMANDS_TOPIC, self.on_command, default_qos)
        a, b, c, d = signal.tf2ss(PLANT_NUM, PLANT_DEN)
        self.ad, self.bd, self.cd, _, _ = signal.cont2discrete((a, b, c, d), DT, 'zoh')
        self.JointState = JointState
        self.u = 0.0
        self.commands_received = 0
        self.bad_commands = 0
        self.rng = np.random.default_rng(20)
        self.epoch_ns = time.time_ns() + 12_345_000_000_000  # its own clock
        self.y = []  # (t s, y rad) of every step
        self.skipped = 0  # updates missed (no joint states published)
        self.published = 0

    def take_commands(self):
        """Take every command that has arrived (the newest one is held)."""
        handle = self.commands.handle
        while True:
            with handle:
                taken = handle.take_message(self.commands.msg_type, False)
            if taken is None:
                return
            self.on_command(taken[0])

    def on_command(self, msg):
        if len(msg.data) == 1 and math.isfinite(msg.data[0]):
            self.u = float(msg.data[0])
            self.commands_received += 1
        else:
            self.bad_commands += 1

    def wait_for_controller(self, controller, timeout=30.0):
        """Wait until the controller's reader and writer are matched."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if (self.joint_states.get_subscription_count() >= 1
                    and self.commands.get_publisher_count() >= 1):
                return
            assert controller.poll() is None, f'controller exited:\n{controller.output()}'
            time.sleep(0.05)
        raise AssertionError(f'the controller did not match /joint_states and '
                             f'{COMMANDS_TOPIC} within {timeout} s:\n{controller.output()}')

    def run(self, duration):
        """Step P(s) for `duration` s of wall time at 1 kHz; return the y of every step."""
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)  # no other thread holds the GIL past a deadline
        try:
            return self._run(duration)
        finally:
            sys.setswitchinterval(switch_interval)

    def _run(self, duration):
        x = np.zeros((self.ad.shape[0], 1))
        steps = round(duration / DT)
        start = time.monotonic_ns()
        dt_ns = round(DT * 1e9)
        k = 0
        applied = 0.0
        while k < steps:
            deadline = start + k * dt_ns
            while True:
                now = time.monotonic_ns()
                if now >= deadline:
                    break
                time.sleep(min(max(deadline - now - 200_000, 0), 1_000_000) / 1e9)
            self.take_commands()
            y = float((self.cd @ x)[0, 0])
            self.y.append((k * DT, y))
            if (time.monotonic_ns() - deadline) < dt_ns:
                # On time: this update's joint states. A missed update publishes none.
                msg = self.JointState()
                stamp = self.epoch_ns + k * dt_ns + round(
                    self.rng.uniform(-1, 1) * STAMP_JITTER * 1e9)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.name = list(JOINTS)
                msg.position = [0.1, y, -0.2]
                msg.velocity = [0.0, 0.0, 0.0]
                # Mock hardware mirrors the command into the effort state.
                msg.effort = [0.0, applied, 0.0]
                self.joint_states.publish(msg)
                self.published += 1
            else:
                self.skipped += 1
            # The newest command arrived by now drives the step (ZOH), with the disturbance:
            # the axis moves on whether or not the update was on time.
            applied = self.u
            d = DISTURBANCE_AMPLITUDE * math.sin(2 * math.pi * DISTURBANCE_HZ * k * DT)
            x = self.ad @ x + self.bd * (applied + d)
            k += 1
        return np.array(self.y)

    def close(self):
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def controller_process(tmp_path, name, *args):
    """Start the realtime controller of the stand-in's joint, as ``ros2 run`` would."""
    return NodeProcess(name, ros_helpers.BIN / 'controller', [
        '-p', 'mode:=realtime', '-p', f'joint:={JOINT}',
        '-p', 'command_interface:=float64_multi_array', '-p', 'dob.input:=applied',
        '-r', f'servo/command:={COMMANDS_TOPIC}', *args], tmp_path)


def drive(tmp_path, name, *args, duration=RUN):
    """Run the stand-in against a controller for `duration` s; return (y rows, robot, output)."""
    controller = controller_process(tmp_path, name, *args)
    robot = Ros2ControlStandIn()
    try:
        robot.wait_for_controller(controller)
        rows = robot.run(duration)
        time.sleep(0.2)
        code = controller.stop()
        out = controller.output()
    finally:
        robot.close()
        controller.close()
    assert code == 0 and 'Traceback' not in out, f'{name} exited {code}:\n{out}'
    assert 'stamps advance by' not in out, f'{name} refused the jittered stamps:\n{out}'
    return rows, robot, out


def judged_peak(rows):
    """Return max |y| (rad) after the first second."""
    return float(np.max(np.abs(rows[rows[:, 0] >= JUDGED_FROM, 1])))


def disturbance_amplitude(rows):
    """
    Return the amplitude (rad) of y's 1 Hz component over the whole periods after 1 s.

    The attenuation of a sinusoidal disturbance is the ratio of these (the loop's
    gain from d to y at 1 Hz); the peak also holds the host's timing noise.
    """
    periods = math.floor((RUN - JUDGED_FROM) * DISTURBANCE_HZ)
    t, y = rows[:, 0], rows[:, 1]
    keep = (t >= JUDGED_FROM) & (t < JUDGED_FROM + periods / DISTURBANCE_HZ)
    phase = 2 * math.pi * DISTURBANCE_HZ * t[keep]
    basis = np.column_stack([np.sin(phase), np.cos(phase), np.ones(phase.size)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y[keep], rcond=None)
    return math.hypot(a, b)


def test_pid_dob_against_a_ros2_control_stand_in_attenuates_the_disturbance(tmp_path):
    pid_rows, pid_robot, pid_out = drive(tmp_path, 'pid', '-p', 'dob.enabled:=false')
    dob_rows, dob_robot, dob_out = drive(tmp_path, 'pid_dob')
    steps = round(RUN / DT)
    for label, robot, rows, out in (('PID', pid_robot, pid_rows, pid_out),
                                    ('PID + DOB', dob_robot, dob_rows, dob_out)):
        # The controller answered the joint states: a command for most of them (a host
        # this loaded drops some of either side's).
        assert robot.commands_received >= 0.5 * robot.published and not robot.bad_commands, \
            (f'{label}: {robot.commands_received} commands ({robot.bad_commands} bad) for '
             f'{robot.published} joint states ({robot.skipped} of {steps} updates missed)\n'
             f'{out}')
        faults = summary_faults(out, 'controller')
        assert faults['bad_joint_state'] == 0 and faults['no_applied_input'] == 0, \
            f'{label}: the controller did not find its joint or effort: {faults}'
        assert faults['late_reference'] == 0, \
            f'{label}: no reference node runs, yet late references were counted: {faults}'
    pid_peak, dob_peak = judged_peak(pid_rows), judged_peak(dob_rows)
    pid_amp, dob_amp = disturbance_amplitude(pid_rows), disturbance_amplitude(dob_rows)
    print(f'after {JUDGED_FROM} s: 1 Hz amplitude PID {pid_amp:.4g} rad, PID + DOB '
          f'{dob_amp:.4g} rad, attenuation {pid_amp / dob_amp:.1f}x; max |y| PID '
          f'{pid_peak:.4g} rad, PID + DOB {dob_peak:.4g} rad ({pid_peak / dob_peak:.1f}x); '
          f'stand-in missed {pid_robot.skipped} and {dob_robot.skipped} of {steps} updates; '
          f'commands {pid_robot.commands_received}, {dob_robot.commands_received}')
    # PID alone is the paper's loop (offline 0.341 rad): the disturbance reached the axis.
    assert 0.3 < pid_amp < 0.4, f'PID alone: 1 Hz amplitude {pid_amp:.4g} rad, offline 0.341'
    assert dob_peak < 0.1, f'PID + DOB: max |y| {dob_peak:.4g} rad after 1 s (>= 0.1)\n{dob_out}'
    assert pid_amp >= 20 * dob_amp, \
        (f'PID + DOB attenuates the 1 Hz disturbance only {pid_amp / dob_amp:.1f}x (PID '
         f'{pid_amp:.4g} rad, PID + DOB {dob_amp:.4g} rad; >= 20x wanted)')


def test_a_missing_joint_is_one_error_line_naming_the_joints(tmp_path):
    _, _, out = drive(tmp_path, 'missing', '-p', 'joint:=elbow', duration=0.5)
    errors = [line for line in out.splitlines() if '[ERROR]' in line and 'elbow' in line]
    assert errors and all('shoulder, axis, wrist' in line for line in errors), \
        f'no error line naming the joints seen:\n{out}'


#: What the ROS CLI prints when QoS does not fit: none of it may appear.
QOS_COMPLAINTS = ('incompatible', 'A message was lost')


def cli_says(what, code, out, err):
    """Assert a ros2 call succeeded without a QoS complaint; `what` names it."""
    text = out + err
    assert code == 0 and not any(c.lower() in text.lower() for c in QOS_COMPLAINTS), \
        f'{what}: exit {code}\n{text}'


def test_ros2_topic_pub_and_echo_with_default_qos_on_the_realtime_servo_topics(tmp_path):
    """Real ros2cli, default QoS: echo each realtime writer's topic, pub to each reader's."""
    from dob_servo.wire.topics import COMMAND, CONTROLLER_STATE, DISTURBANCE, JOINT_STATES
    from dob_servo.wire.topics import PLANT_STATE, REFERENCE
    from test_ros_cli_ros import ros2, ros2_all  # skips without the real CLI

    def echo_each(topics_and_types):
        """Echo one message of each topic, the CLIs side by side."""
        results = ros2_all([('topic', 'echo', '--once', '--spin-time', '10', topic, msg_type)
                            for topic, msg_type in topics_and_types], timeout=120)
        for (topic, msg_type), (code, out, err) in zip(topics_and_types, results):
            cli_says(f'ros2 topic echo --once {topic}', code, out, err)
            field = 'stamp' if msg_type.endswith('/JointState') else 'data'
            assert field in out, f'echo {topic} printed no message ({field}):\n{out}'

    ros2('--help')
    plant = NodeProcess('plant', ros_helpers.BIN / 'plant', [
        '-p', 'mode:=realtime', '-p', 'duration:=0.0', '-p', 'wait_for_subscribers:=1'],
        tmp_path)
    controller = NodeProcess('controller', ros_helpers.BIN / 'controller',
                             ['-p', 'mode:=realtime'], tmp_path)
    sources = []
    try:
        end = time.monotonic() + 60.0
        while 'starting' not in plant.output() and time.monotonic() < end:
            assert plant.poll() is None, f'plant exited:\n{plant.output()}'
            time.sleep(0.1)
        assert 'starting' in plant.output(), f'the plant did not start:\n{plant.output()}'
        echo_each(((JOINT_STATES, 'sensor_msgs/msg/JointState'),
                   (PLANT_STATE, 'std_msgs/msg/Float64MultiArray'),
                   (COMMAND, 'sensor_msgs/msg/JointState'),
                   (CONTROLLER_STATE, 'std_msgs/msg/Float64MultiArray')))
        pubs = ((REFERENCE, 'position'), (DISTURBANCE, 'effort'), (COMMAND, 'effort'))
        results = ros2_all([('topic', 'pub', '--once', '-w', '1', '--spin-time', '10', topic,
                             'sensor_msgs/msg/JointState', f'{{name: [servo], {value}: [0.0]}}')
                            for topic, value in pubs], timeout=120)
        for (topic, _), (code, out, err) in zip(pubs, results):
            cli_says(f'ros2 topic pub {topic}', code, out, err)
            assert 'publishing #1' in out, f'pub {topic} found no matching reader:\n{out}'
        # The realtime sources after the pubs (a second writer of their topic stops them).
        sources = [NodeProcess(name, ros_helpers.BIN / name, ['-p', 'mode:=realtime'], tmp_path)
                   for name in ('reference', 'disturbance')]
        echo_each(((REFERENCE, 'sensor_msgs/msg/JointState'),
                   (DISTURBANCE, 'sensor_msgs/msg/JointState')))
        for node in (controller, plant, *sources):
            assert node.poll() is None and 'incompatible' not in node.output().lower(), \
                f'{node.name}:\n{node.output()}'
    finally:
        for node in reversed(sources):
            node.close()
        controller.close()
        plant.close()


def test_the_plant_plays_the_ros2_control_robot(tmp_path):
    """The package's plant with three joints and array commands: the controller holds r."""
    import threading

    from std_msgs.msg import Float64MultiArray

    from dob_servo.wire.topics import PLANT_STATE, PLANT_STATE_FIELDS
    hardware = ['-p', f'joint:={JOINT}', '-p', 'command_interface:=float64_multi_array',
                '-r', f'servo/command:={COMMANDS_TOPIC}']
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_helpers.DOMAIN)
    node = rclpy.create_node('plant_state_reader', context=context)
    rows = []
    node.create_subscription(Float64MultiArray, PLANT_STATE,
                             lambda m: rows.append(tuple(m.data)), ros_helpers.deep_servo_qos())
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=lambda: executor.spin(), daemon=True)
    spinner.start()
    controller = controller_process(tmp_path, 'controller', '-p', 'reference:=0.2')
    plant = NodeProcess('plant', ros_helpers.BIN / 'plant', hardware + [
        '-p', 'mode:=realtime', '-p', 'duration:=4.0', '-p', 'extra_joints:=[shoulder, wrist]',
        '-p', 'wait_for_state_subscribers:=1', '-p', 'wait_for_disturbance:=false'], tmp_path)
    try:
        plant_code = plant.wait(60.0)
        code = controller.stop()
        plant_out, out = plant.output(), controller.output()
    finally:
        plant.close()
        controller.close()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    assert plant_code in (0, 5) and code == 0, f'plant {plant_code}, controller {code}:\n' \
        f'{plant_out}\n{out}'
    faults = summary_faults(out, 'controller')
    assert faults['bad_joint_state'] == 0 and faults['no_applied_input'] == 0, \
        f'the controller did not find its joint or effort among three: {faults}\n{out}'
    assert summary_faults(plant_out, 'plant')['bad_command'] == 0, \
        f'the plant refused array commands:\n{plant_out}'
    data = np.array(rows).reshape(-1, len(PLANT_STATE_FIELDS))
    t, y = data[:, PLANT_STATE_FIELDS.index('t')], data[:, PLANT_STATE_FIELDS.index('y_true')]
    u = data[:, PLANT_STATE_FIELDS.index('u')]
    late = t >= 3.0
    assert late.sum() > 100 and np.all(np.abs(y[late] - 0.2) < 0.02), \
        (f'y did not settle at the held reference 0.2 rad: {y[late].min() if late.any() else []}'
         f'..{y[late].max() if late.any() else []} over {late.sum()} steps')
    assert np.any(u != 0.0), 'no array command was applied'
