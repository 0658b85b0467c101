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
PID + DOB controller node: a thin ROS wrapper around ``core.controller.ServoController``.

Each joint state (with the reference of the same stamp, when a reference node
runs) gives one controller step; the command goes out stamped like the joint
state it answers. With ``dob.input: applied`` the DOB estimates from the joint's
effort in the joint state, the command the plant applied over the last step (the
servo amplifier's report; held, late or zeroed commands included).

Against a ros2_control robot (``docs/USAGE.md``, A ros2_control robot) the
joint is taken by name (``joint``) from a joint_state_broadcaster's multi-joint
``/joint_states``, the command goes out as a one-element
``std_msgs/Float64MultiArray`` (``command_interface``) to a
JointGroupEffortController, and without a reference node the ``reference``
parameter is the set-point. In realtime the readers and writers are volatile
(``runtime.messages.REALTIME_QUEUE_QOS``), as ros2_control's default QoS.

In lockstep (``mode``) it answers every joint state, in order. In realtime it
answers the newest: its /joint_states reader keeps only the last sample, and
the joint states it could not answer in time are skipped and counted
(``skipped_joint_states``, from the gaps of the stamps); it never waits for a
reference, but drains the reference queue at each step and uses the one
stamped like the joint state, else the newest before it (``late_reference``).

The design must keep the sampled loop with ``dob.design_delay`` steps of
command delay stable for the nominal model Pn and for Pn x g and Pn / g
(g = ``dob.check_gain_margin``; ``core.stability.check_design_stability``): an
unstable design stops the node at start-up (exit 2, one line naming the
spectral radius and the plant), and a runtime change that makes it unstable is
refused by the on-set callback, with that reason. A set over ROS is checked in
a worker thread first (``runtime.param_precheck``: tens of ms, measured by
``bench/bench_stability_check.py``), so the executor keeps answering joint
states meanwhile. Accepted changes take effect, bumplessly, at the next step. A
``sample_time`` other than the step of the plant's /joint_states stamps stops
the node (exit 2, naming both; ``core.timebase.SampleTimeCheck``).

A joint state that is not plausible (``position_plausible_limit``, non-finite,
another joint) is not stepped on: the last command is held. At the first
plausible one after such a hold the controller resumes from the present state,
bumplessly (``ServoController.resume_at``: its filters restart at the present
position, the command continues from the one held). The ``~/reset`` service
(``std_srvs/Trigger``) clears the supervisor's latch and the filters and
resumes the same way at the next plausible joint state; while the joint state
stays implausible after a reset, 0 V is held instead of the last command.

The core's supervisor (``core.supervisor``) watches every step. A trip (the
DOB switched off, or the command held at 0 V) shows in the state's
``supervisor_fault``, in one error line naming the bound, the value and t, and
in the fault counts of the closing summary; setting ``dob.enabled`` (true)
again clears the latch and brings the DOB back, bumplessly.

A lockstep plant restarted alone (its joint states' stamps start again from
0) stops the node (exit 3) with a message saying so: the restarted plant would
take this controller's commands of the earlier run, still in its writer's
history, for its own, and so ran ahead (which the lockstep check would blame
on a realtime plant); every node of a lockstep run restarts together.

A ``/joint_states`` writer that has matched for 5 s without one sample is
said once, as an error naming it (``runtime.graph.SilentWriterCheck``: a
node restarted after a SIGKILL can be left so by Fast DDS's shared memory).
"""

from array import array
import gc
import math
import sys
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from std_srvs.srv import Trigger

from ..core.config import controller_config_from_params
from ..core.controller import ServoController
from ..core.diagnostics import HealthSample
from ..core.errors import ConfigError, DobServoError
from ..core.param_tables import CONTROLLER_ALIASES, CONTROLLER_PARAMETERS, mirror_aliases
from ..core.sample_alignment import SampleAlignment
from ..core.stability import check_design_stability
from ..core.supervisor import FAULT_NAMES, HOLD, SAFE_COMMAND
from ..core.timebase import dt_to_ns, LockstepCheck, REALTIME_CHECK_INTERVALS, SampleTimeCheck
from ..runtime.declare_params import alias_parameter_sets, check_parameters, declare_parameters
from ..runtime.declare_params import parameter_value, start_up_aliases
from ..runtime.diagnostics import NodeDiagnostics
from ..runtime.executor import poll_subscription, take_messages
from ..runtime.graph import SilentWriterCheck, SingleWriterGuard
from ..runtime.messages import control_path_qos, first_value, joint_state, queue_qos
from ..runtime.messages import stamp_to_ns, writer_qos
from ..runtime.node import EXIT_PEER_TIMEOUT, NodeExit, run_node
from ..runtime.param_precheck import precheck_parameter_sets
from ..runtime.ports import Ports
from ..runtime.realtime import middleware_scheduling, realtime_scheduling
from ..wire.topics import CLOCK, COMMAND, CONTROLLER_STATE, CONTROLLER_STATE_FIELDS
from ..wire.topics import JOINT_STATES, REFERENCE

__all__ = ['ControllerNode', 'main', 'WATCHED_FAULTS']

#: Fault counts whose growth is a WARN on /diagnostics (the rest have their own rule).
WATCHED_FAULTS = ('bad_joint_state', 'bad_reference', 'non_finite', 'no_applied_input')


class ControllerNode(Node):
    """Servo controller: /joint_states + /servo/reference -> /servo/command."""

    NODE_NAME = 'controller'
    PARAMETERS = CONTROLLER_PARAMETERS

    def __init__(self):
        super().__init__(self.NODE_NAME)
        # control_toolbox's names (p, i, d, ...) set ours alike, at start-up and later.
        values = start_up_aliases(self, sys.argv, declare_parameters(self, CONTROLLER_PARAMETERS))
        self.add_pre_set_parameters_callback(alias_parameter_sets)
        self.joint = self.get_parameter('joint').value
        # The name the JointState command gives the joint (joint '': the one seen).
        self.command_joint = self.joint or 'servo'
        self.command_interface = self.get_parameter('command_interface').value
        mode = self.get_parameter('mode').value
        self.realtime = mode == 'realtime'
        self.controller_config = controller_config_from_params(values)
        self.design_delay = self.get_parameter('dob.design_delay').value
        self.gain_margin = self.get_parameter('dob.check_gain_margin').value
        # An unstable design raises ConfigError here: exit 2 with the spectral radius.
        check_design_stability(self.controller_config, self.design_delay, self.gain_margin)
        self.controller = ServoController(self.controller_config)
        # (inputs, config, radius or refusal) of the last check run in the worker thread.
        self.stability_verdict = None
        # A sample_time other than the step of the plant's stamps stops the node (exit 2).
        # Realtime keeps only the newest joint state: a skip lengthens an interval, so
        # it looks at more of them before it decides, and on their mean period (hardware
        # stamps, e.g. a joint_state_broadcaster's, jitter around it).
        self.sample_check = SampleTimeCheck(
            self.NODE_NAME, self.controller_config.sample_time, JOINT_STATES,
            intervals=REALTIME_CHECK_INTERVALS if self.realtime else 10,
            jittered=self.realtime)
        # The reference node publishes one set-point per step, stamped on its own grid.
        self.reference_check = SampleTimeCheck(
            self.NODE_NAME, self.controller_config.sample_time, REFERENCE,
            stamped_by='the reference node')
        self.pending_config = None
        # The config the on-set callback built and validated, staged once the set succeeds.
        self.candidate_config = None
        # bad_joint_state / bad_reference: all rejections; joint_state_<kind>: each kind.
        self.faults = {'bad_joint_state': 0, 'bad_reference': 0, 'rejected_parameters': 0,
                       'non_finite': 0, 'no_applied_input': 0, 'skipped_joint_states': 0,
                       'late_reference': 0, 'supervisor_dob_off': 0, 'supervisor_hold': 0}
        self.position_limit = self.get_parameter('position_plausible_limit').value
        # Which joint state is answered, with which set-point (counted in the faults).
        self.alignment = SampleAlignment(
            dt_to_ns(self.controller_config.sample_time), newest_only=self.realtime,
            wait_for_reference=self.get_parameter('wait_for_reference').value,
            counts=self.faults, reference=self.get_parameter('reference').value)
        # Set by a set of dob.enabled:=true: clear the supervisor's latch at the next step.
        self.rearm_pending = False
        self.last_u = 0.0
        # The run's first fault, (t in s, what): the node's closing fault line (run_fault).
        self.first_fault = None
        # Implausible joint states are being answered with a held command; resume_pending:
        # restart from the present state at the next step (after a hold, or ~/reset).
        self.holding = False
        self.resume_pending = False
        # Lockstep: the newest joint state stamp (ns), to tell a restarted plant.
        self.last_joint_state_ns = None
        self.reset_service = self.create_service(Trigger, '~/reset', self.on_reset)
        self.realtime_priority = self.get_parameter('realtime_priority').value
        self.add_on_set_parameters_callback(self.validate_parameters)
        self.add_post_set_parameters_callback(self.stage_parameters)
        precheck_parameter_sets(self, self.prepare_stability_check)
        # Inputs and outputs by topic (the composed servo wires them in the process).
        self.ports = Ports(self)
        self.cmd_pub = self.ports.publisher(
            Float64MultiArray if self.command_interface == 'float64_multi_array' else JointState,
            COMMAND, writer_qos(mode))
        self.state_pub = self.ports.publisher(Float64MultiArray, CONTROLLER_STATE,
                                              writer_qos(mode))
        self.writer_guard = SingleWriterGuard(self, (CONTROLLER_STATE,),
                                              shared=(CLOCK, JOINT_STATES))
        self.reference_input = self.ports.subscribe(JointState, REFERENCE, self.on_reference,
                                                    queue_qos(mode))
        if self.realtime:
            # Drained at each step (drain_references).
            poll_subscription(self.reference_input.subscription)
        # Lockstep: a plant that does not wait for the commands (mode realtime on the
        # plant alone) stops the node (exit 2), from the joint states' source times.
        self.lockstep_check = None if self.realtime else LockstepCheck(
            self.NODE_NAME, self.controller_config.sample_time)
        self.ports.subscribe(
            JointState, JOINT_STATES,
            self.on_joint_state if self.realtime else self.on_lockstep_joint_state,
            control_path_qos(mode), take=self.on_joint_state)
        self.silent_writer = SilentWriterCheck(self, JOINT_STATES)
        self.last_fault = ''
        self.diagnostics = NodeDiagnostics(self, self.health, lambda: {
            name: self.faults[name] for name in WATCHED_FAULTS})
        self.label = ','.join(CONTROLLER_STATE_FIELDS)
        # One layout for every controller state message (built once, not per step).
        size = len(CONTROLLER_STATE_FIELDS)
        self.state_layout = MultiArrayLayout(dim=[MultiArrayDimension(
            label=self.label, size=size, stride=size)])
        c = self.controller_config
        state = 'on' if c.dob_enabled else 'off'
        joint = repr(self.joint) if self.joint else '(the only one)'
        self.get_logger().info(
            f'PID kp={c.kp} ki={c.ki} kd={c.kd}, DOB {state} '
            f'(tau={c.dob_tau} s, N={c.dob_order}, r={c.dob_relative_degree}, input '
            f'{c.dob_input}), dt={c.sample_time}; sampled loop stable at '
            f'{self.design_delay} step(s) of command delay for Pn x/ '
            f'{self.gain_margin:g}; joint {joint}, command '
            f'{self.command_interface}; {mode}: answers '
            + ('the newest joint state' if self.realtime else 'every joint state'))

    def _controller_params(self, overrides=None):
        params = {p.name: parameter_value(self.get_parameter(p.name))
                  for p in CONTROLLER_PARAMETERS if p.field}
        params.update(overrides or {})
        return params

    # -- parameters -----------------------------------------------------------
    def validate_parameters(self, parameters):
        """
        Accept a set of changes only if the whole resulting configuration is valid.

        The candidate config is built (and validated, Q(s) included) and its
        sampled loop checked for stability at ``dob.design_delay`` here, once
        (the worker thread's verdict if it checked this config, see
        :meth:`prepare_stability_check`); ``stage_parameters`` stages that same
        object after the set succeeds, and the next step applies it without
        checking again.
        """
        self.candidate_config = None
        try:
            overrides = self.config_overrides(parameters)
        except ConfigError as error:
            self.faults['rejected_parameters'] += 1
            return SetParametersResult(successful=False, reason=str(error))
        for name, value in overrides.items():
            if isinstance(value, float) and math.isnan(value):
                self.faults['rejected_parameters'] += 1
                return SetParametersResult(successful=False, reason=f'{name} must not be NaN')

        def build(changes):
            inputs = self.candidate_inputs(changes)
            verdict = self.stability_verdict
            if verdict is not None and verdict[0] == inputs:
                config, outcome = verdict[1], verdict[2]  # built and checked before the set
            else:
                config = self.candidate_from(inputs)
                outcome = self.stability_outcome(config)
            if isinstance(outcome, ConfigError):
                raise ConfigError(str(outcome))
            self.candidate_config = config
        result = check_parameters(overrides, build, self.faults)
        if not result.successful:
            self.candidate_config = None
        return result

    @staticmethod
    def config_overrides(parameters):
        """
        Return ``{name: value}`` of the parameters that are controller settings, by our names.

        A control_toolbox alias sets its parameter; ConfigError if both differ.
        """
        fields = {p.name for p in CONTROLLER_PARAMETERS if p.field}
        changes = mirror_aliases({p.name: parameter_value(p) for p in parameters
                                  if p.name in fields or p.name in CONTROLLER_ALIASES})
        return {name: value for name, value in changes.items() if name in fields}

    def candidate_inputs(self, overrides):
        """Return what the candidate config of `overrides` is built from: (params, base)."""
        return self._controller_params(overrides), self.pending_config or self.controller.config

    def candidate_from(self, inputs):
        """Return the validated config of :meth:`candidate_inputs` (stability not checked)."""
        params, base = inputs
        return self.controller.check(controller_config_from_params(params, base=base))

    def stability_outcome(self, config):
        """Return the spectral radius of `config`'s check, or its refusal (a ConfigError)."""
        try:
            return check_design_stability(config, self.design_delay, self.gain_margin)
        except ConfigError as error:
            return error

    def prepare_stability_check(self, parameters):
        """
        Executor thread, before a set over ROS: return the stability check to run in a worker.

        None if the set changes no controller setting or cannot build a config
        (the on-set callback refuses it). The worker leaves the candidate and its
        verdict in :attr:`stability_verdict`, where :meth:`validate_parameters`
        takes both when its inputs are the same (Q(s) is built once per set).
        """
        try:
            overrides = self.config_overrides(parameters)
        except ConfigError:
            return None
        if not overrides or any(isinstance(v, float) and math.isnan(v)
                                for v in overrides.values()):
            return None
        inputs = self.candidate_inputs(overrides)
        try:
            config = self.candidate_from(inputs)
        except (DobServoError, TypeError, ValueError):
            return None

        def check():
            self.stability_verdict = (inputs, config, self.stability_outcome(config))
        return check

    def stage_parameters(self, parameters):
        """After acceptance: stage the validated config; it takes effect at the next step."""
        for p in parameters:
            if p.name == 'wait_for_reference':
                self.alignment.wait_for_reference = p.value
            if p.name == 'reference':
                self.alignment.reference = p.value
            if p.name == 'dob.enabled' and p.value is True:
                self.rearm_pending = True
        if self.candidate_config is not None:
            self.pending_config, self.candidate_config = self.candidate_config, None
            self.get_logger().info('accepted: ' + ', '.join(
                f'{p.name}={parameter_value(p)}' for p in parameters))

    # -- inputs ---------------------------------------------------------------
    def read_reference(self, msg):
        """Return (stamp ns, set-point r) of a reference, or None (counted, warned)."""
        r, kind, reason = first_value(msg, 'position', self.joint, self.position_limit)
        if reason:
            self.count_rejection('reference', kind)
            self.get_logger().warn(f'ignored reference: {reason}', throttle_duration_sec=1.0)
            return None
        ns = stamp_to_ns(msg.header.stamp)
        self.reference_check.observe(ns)
        return ns, r

    def on_reference(self, msg):
        """Take the set-point r of a step; lockstep: answer the joint state waiting for it."""
        entry = self.read_reference(msg)
        if entry is not None:
            sample = self.alignment.reference_arrived(*entry)
            if sample is not None:
                self.step(sample)

    def on_lockstep_joint_state(self, msg, info):
        """Lockstep, over DDS: check the plant waited for the last command, then step."""
        ns = stamp_to_ns(msg.header.stamp)
        last, self.last_joint_state_ns = self.last_joint_state_ns, max(
            ns, self.last_joint_state_ns or 0)
        if last is not None and ns < last:
            raise NodeExit(EXIT_PEER_TIMEOUT, (
                f'error: the plant restarted (a joint state stamped t={ns / 1e9:.3f} s after '
                f't={last / 1e9:.3f} s): in lockstep it would take the commands this '
                'controller sent in the earlier run for its own; restart every node of the '
                'run together (scripts/run_experiment.sh), or the controller with the plant'))
        self.lockstep_check.joint_state_sent(ns, info.get('source_timestamp', 0))
        self.on_joint_state(msg)

    def publish_command(self, ns, u):
        """Publish the command `u` (V) stamped `ns`; lockstep notes when it was sent."""
        if self.lockstep_check is not None:
            self.lockstep_check.command_sent(ns, time.time_ns())
        if self.command_interface == 'float64_multi_array':
            self.cmd_pub.publish(Float64MultiArray(data=array('d', (u,))))
        else:
            self.cmd_pub.publish(joint_state(self.command_joint, ns, effort=[u]))

    def on_joint_state(self, msg):
        """Answer this measurement (``core.sample_alignment``): one controller step or more."""
        if self.realtime_priority:
            self.enter_realtime()
        if self.silent_writer is not None:
            self.silent_writer.received()
            self.silent_writer = None
        ns = stamp_to_ns(msg.header.stamp)
        y, kind, reason = first_value(msg, 'position', self.joint, self.position_limit)
        if reason:
            self.alignment.rejected(ns)
            self.count_rejection('joint_state', kind)
            self.note_fault(ns, f'bad joint state ({reason}); held u={self.last_u} V')
            self.holding = True
            # A joint not found is a wrong setting of `joint` (or a wrong robot): an error.
            # (rclpy's throttled call sites keep one severity each.)
            if kind == 'wrong_joint':
                self.get_logger().error(f'bad joint state ({reason}); holding u={self.last_u}',
                                        throttle_duration_sec=1.0)
            else:
                self.get_logger().warn(f'bad joint state ({reason}); holding u={self.last_u}',
                                       throttle_duration_sec=1.0)
            self.publish_command(ns, self.last_u)
            return
        self.sample_check.observe(ns)
        if not self.joint:
            self.command_joint = msg.name[0]
        if self.holding:
            self.holding = False
            self.resume_pending = True
        # The command applied over the last step (None: no finite effort[0]).
        applied, _, _ = first_value(msg, 'effort', self.joint)
        if self.realtime:
            self.drain_references()
        for sample in self.alignment.accepted(ns, y, applied):
            if not self.resume_pending or sample.starts_run:
                # After a hold the controller resumes from the present state instead.
                self.catch_up(sample)
            self.step(sample)

    def drain_references(self):
        """Realtime: store the set-points queued on the reference reader, without waiting."""
        for msg in take_messages(self.reference_input.subscription):
            entry = self.read_reference(msg)
            if entry is not None:
                self.alignment.store_reference(*entry)

    def apply_staged(self):
        """Apply the parameter change accepted since the last step, if any (bumpless, once)."""
        if self.pending_config is not None:
            self.controller.reconfigure(self.pending_config, checked=True)
            self.pending_config = None

    def catch_up(self, sample):
        """
        Realtime: bring the core to the sample before `sample` (``SampleAlignment.catch_up``).

        Staged parameters apply first. A supervisor trip among the skipped
        samples is logged and counted as at any step.
        """
        self.apply_staged()
        trip = self.alignment.catch_up(self.controller, sample)
        if trip:
            self.count_trip(trip, sample.ns)

    def count_rejection(self, what, kind):
        """Count a rejected `what` (joint_state, reference) in bad_<what> and <what>_<kind>."""
        self.faults[f'bad_{what}'] += 1
        key = f'{what}_{kind}'
        self.faults[key] = self.faults.get(key, 0) + 1

    def leave_thread_scheduling(self):
        """
        Never raise the executor thread (``realtime_priority`` unapplied).

        For a controller that shares its executor thread with a node that sets
        its scheduling (the composed realtime plant, above the controller's).
        """
        self.realtime_priority = 0

    def enter_realtime(self):
        """
        Raise the executor thread to SCHED_FIFO (once, at the first joint state).

        Only now, after discovery; the middleware's threads too, below it
        (``runtime.realtime.middleware_scheduling``). Start-up objects are frozen
        out of the garbage collector's way (shorter pauses).
        """
        priority, self.realtime_priority = self.realtime_priority, 0
        gc.freeze()
        policy = realtime_scheduling(priority)
        self.get_logger().info(f'executor thread: {policy}; {middleware_scheduling()}')

    def step(self, sample):
        """
        Apply staged parameters, step the core controller for `sample`, publish.

        `sample` is a ``core.sample_alignment.AlignedSample``. Its ``applied``
        is the joint state's ``effort[0]`` (V), None if it has no finite one.
        The ``applied`` DOB estimates from it; without it, from its own last
        command (counted as ``no_applied_input``).
        """
        ns, applied = sample.ns, sample.applied
        self.apply_staged()
        if self.rearm_pending:
            self.rearm_pending = False
            reason = self.controller.supervisor.reason
            if self.controller.rearm():
                self.get_logger().info(f'supervisor re-armed at t={ns / 1e9:.3f} s by '
                                       f'dob.enabled (cleared: {reason}); DOB on, bumplessly')
        if self.resume_pending:
            self.resume_pending = False
            self.controller.resume_at(sample.r, sample.y, self.last_u)
            self.get_logger().info(f'resumed at t={ns / 1e9:.3f} s from the present state '
                                   f'(y={sample.y:.6g} rad, u={self.last_u:.6g} V), '
                                   'bumplessly')
        if applied is None and self.controller.config.dob_input == 'applied':
            self.faults['no_applied_input'] += 1
            self.get_logger().warn('joint state without a finite effort[0]: the DOB estimates '
                                   'from its own last command', throttle_duration_sec=1.0)
        out = self.controller.step(sample.r, sample.y, applied)
        if self.controller.trip:
            self.count_trip(self.controller.trip, ns)
        if not math.isfinite(out.u):
            # A diverged loop (e.g. a DOB with more delay than it tolerates):
            # restart the controller from rest and hold the last finite command.
            self.faults['non_finite'] += 1
            self.note_fault(ns, f'non-finite command; controller reset, held u={self.last_u} V')
            self.get_logger().error(
                f'non-finite command at t={ns / 1e9:.3f} s; controller reset, holding '
                f'u={self.last_u}', throttle_duration_sec=1.0)
            self.controller.reset()
            self.publish_command(ns, self.last_u)
            return
        self.last_u = out.u
        self.publish_command(ns, out.u)
        row = out.as_row(ns / 1e9)
        self.state_pub.publish(Float64MultiArray(layout=self.state_layout, data=array('d', row)))

    def on_reset(self, request, response):
        """
        ``~/reset`` (std_srvs/Trigger): clear the supervisor's latch, resume at the next step.

        The next plausible joint state restarts the controller from the present
        state, bumplessly; while the joint states stay implausible, 0 V is held.
        """
        cleared = self.controller.supervisor.reason
        self.controller.supervisor.clear()
        self.resume_pending = True
        if self.holding:
            self.last_u = SAFE_COMMAND
        response.success = True
        response.message = (
            'reset: ' + (f'supervisor latch cleared ({cleared}); ' if cleared else '')
            + ('the joint state is implausible: holding 0 V until it is back within '
               f'{self.position_limit:g} rad; ' if self.holding else '')
            + f'resuming from the present state at the next joint state, from u='
            f'{self.last_u:g} V')
        self.get_logger().info(response.message)
        return response

    def count_trip(self, trip, ns):
        """Count and log a supervisor trip at `ns` (the reason `trip` names the bound, value)."""
        held = self.controller.supervisor.fault == HOLD
        self.faults['supervisor_hold' if held else 'supervisor_dob_off'] += 1
        self.note_fault(ns, trip)
        self.get_logger().error(f'{trip}; set dob.enabled to re-arm')

    def note_fault(self, ns, what):
        """Keep `what`, at the stamp `ns`, as the last fault, and as the run's if the first."""
        self.last_fault = f'{what} at t={(ns or 0) / 1e9:.3f} s'
        if self.first_fault is None:
            self.first_fault = ((ns or 0) / 1e9, what)

    def health(self):
        """Return the loop health for /diagnostics (``core.diagnostics``; the status timer)."""
        c = self.controller
        fault = c.supervisor.fault
        steps = c.steps
        skipped = self.faults['skipped_joint_states']
        return HealthSample(
            mode='realtime' if self.realtime else 'lockstep',
            period_target=self.controller_config.sample_time,
            missed_percent=100.0 * skipped / max(steps, 1) if self.realtime else 0.0,
            skipped=skipped, steps=steps, dob_enabled=bool(c.config.dob_enabled),
            supervisor=FAULT_NAMES[fault] if fault else 'armed',
            last_fault=self.last_fault, started=steps > 0)

    def run_fault(self):
        """Return the run's first fault, (t in s, what), or None (``runtime.node``)."""
        return self.first_fault

    def on_shutdown(self):
        """Return the closing summary: steps and fault counters."""
        summary = f'{self.controller.steps} steps; faults {self.faults}'
        if self.controller.supervisor.fault:
            summary += f'; supervisor fault latched: {self.controller.supervisor.reason}'
        return summary


def main(args=None):
    """Run the controller node."""
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
