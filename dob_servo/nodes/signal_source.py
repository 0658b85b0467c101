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
Shared body of the reference and disturbance nodes: a profile sampled at each step.

The node publishes ahead of the loop: on step k, every value not yet
published through step k + ``lookahead_steps`` (steps 0 to ``lookahead_steps``
at start-up), so the value is waiting when the controller or plant needs it
and the loop's critical path is only plant -> controller -> plant. A plant
that publishes ``/clock`` every n steps (``clock_every``) needs
``lookahead_steps`` >= n. With ``lookahead`` false it publishes the value at
the step's own time instead. Changes of the profile parameters are validated
as a whole and applied from the first step not yet published; a frequency
change keeps the phase of a sine or square wave continuous.

What marks a step is the ``trigger`` parameter:

- ``clock``: each change of the node's ROS time, i.e. each ``/clock`` message
  under ``use_sim_time`` (a jump callback on the node's clock, so no
  subscription beyond the one ``use_sim_time`` already makes). A clock that
  starts at 0 does not jump on its first message, so the node publishes its
  start-up steps as soon as that subscription has matched a /clock
  publisher.
- ``joint_states``: each ``/joint_states`` message (its header stamp); works
  without simulated time, counts joint states without the joint, and starts
  over when the stamps go back (a new run).
- ``auto`` (default): ``clock`` under ``use_sim_time``, else ``joint_states``.

With ``joint_states``, a ``sample_time`` other than the step of the plant's
stamps stops the node with exit 2 naming both (``core.timebase.SampleTimeCheck``).
With ``clock`` the node sees /clock only every ``clock_every`` steps and cannot
tell; the controller's check and the plant's wait for the disturbance of every
step catch a source on another grid there.

In lockstep, ``clock`` spares the plant one delivery per source per step and
each source one wake-up per step.
"""

import math

from rclpy.clock import Clock as RclpyClock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..core.config import profile_spec
from ..core.errors import DobServoError
from ..core.param_tables import MAX_SOURCE_BURST_STEPS, SOURCE_PARAMETERS
from ..core.signals import make_profile
from ..core.timebase import dt_to_ns, REALTIME_CHECK_INTERVALS, SampleTimeCheck
from ..runtime.declare_params import check_parameters, declare_parameters, parameter_value
from ..runtime.graph import SingleWriterGuard
from ..runtime.messages import control_path_qos, joint_state, stamp_to_ns, writer_qos
from ..runtime.ports import Ports
from ..wire.topics import CLOCK, JOINT_STATES

__all__ = ['SignalSourceNode']


class SignalSourceNode(Node):
    """
    Publish a profile's value for every step of the loop, ahead of it.

    Subclasses set NODE_NAME, TOPIC, UNIT and ``message(ns, t, value)``.
    """

    NODE_NAME = 'signal_source'
    PARAMETERS = SOURCE_PARAMETERS
    TOPIC = '/servo/signal'

    def __init__(self):
        super().__init__(self.NODE_NAME)
        values = declare_parameters(self, SOURCE_PARAMETERS)
        sample_time = self.get_parameter('sample_time').value
        self.dt_ns = dt_to_ns(sample_time)
        # Trigger joint_states: a sample_time other than the plant's stops the node (exit 2).
        # In a composed realtime loop the source gets only the newest joint state, as the
        # controller does, so it looks at as many intervals as the realtime controller.
        self.sample_check = SampleTimeCheck(self.NODE_NAME, sample_time, JOINT_STATES,
                                            intervals=REALTIME_CHECK_INTERVALS)
        self.lookahead = self.get_parameter('lookahead').value
        self.lead_ns = self.get_parameter('lookahead_steps').value * self.dt_ns \
            if self.lookahead else 0
        self.joint = self.get_parameter('joint').value
        self.spec = profile_spec(values)
        self.profile = make_profile(self.spec)
        # (spec, profile) built and validated by the on-set callback, staged after the set.
        self.candidate = None
        self.pending = None
        self.faults = {'bad_joint_state': 0, 'rejected_parameters': 0}
        self.add_on_set_parameters_callback(self.validate_parameters)
        self.add_post_set_parameters_callback(self.stage_parameters)
        # Inputs and outputs by topic (the composed servo wires them in the process).
        self.ports = Ports(self)
        self.mode = self.get_parameter('mode').value
        self.pub = self.ports.publisher(JointState, self.TOPIC, writer_qos(self.mode))
        self.wanted_readers = self.get_parameter('wait_for_readers').value \
            if self.mode == 'realtime' else 0
        self.writer_guard = SingleWriterGuard(self, (self.TOPIC,), shared=(CLOCK, JOINT_STATES))
        self.trigger = self._trigger()
        self.jump_handle = None
        if self.trigger == 'clock':
            every_change = JumpThreshold(min_forward=Duration(nanoseconds=1),
                                         min_backward=Duration(nanoseconds=-1),
                                         on_clock_change=False)
            self.jump_handle = self.get_clock().create_jump_callback(
                every_change, post_callback=self.on_clock_jump)
            # Joint states delivered in the process step it instead of the clock.
            self.ports.add_input(JOINT_STATES, self.on_joint_state,
                                 on_local=self._stop_clock_trigger)
        else:
            # Realtime: the newest joint state (volatile matches any writer, ros2_control's
            # too); a skipped one's steps are published with the next.
            self.ports.subscribe(JointState, JOINT_STATES, self.on_joint_state,
                                 control_path_qos(self.mode))
        self.get_logger().info(f'{self.TOPIC}: {self.spec} (trigger: {self.trigger})')
        self.next_ns = 0
        self.start_timer = None
        self.clock_sub = None
        if self.trigger == 'clock':
            # use_sim_time's /clock subscription is best effort: a /clock sent before it
            # has matched the plant is lost. Publishing the first steps only once it has
            # matched holds the loop (which waits for them) until no step can be missed.
            clock = self.resolve_topic_name(CLOCK)
            self.clock_sub = next(sub for sub in self.subscriptions if sub.topic_name == clock)
        if self.wanted_readers:
            self.get_logger().info(f'{self.TOPIC}: realtime, publishing once '
                                   f'{self.wanted_readers} reader(s) have matched')
        if self.clock_sub is not None or self.wanted_readers:
            self.start_timer = self.create_timer(
                0.005, self.start_when_matched,
                clock=RclpyClock(clock_type=ClockType.STEADY_TIME))
        else:
            self.publish_through(self.lead_ns)

    def _stop_clock_trigger(self, port):
        """Stop stepping on /clock: the joint states come in the process (`port`)."""
        if self.jump_handle is not None:
            self.jump_handle.unregister()
            self.jump_handle = None

    def start_when_matched(self):
        """Publish the start-up steps once /clock (trigger clock) and the readers are matched."""
        if self.clock_sub is not None and self.clock_sub.get_publisher_count() < 1:
            return
        if self.pub.get_subscription_count() < self.wanted_readers:
            return
        self.start_timer.cancel()
        self.publish_through(self.lead_ns)

    def _trigger(self):
        trigger = self.get_parameter('trigger').value
        sim_time = self.get_parameter('use_sim_time').value
        if trigger == 'auto':
            return 'clock' if sim_time else 'joint_states'
        if trigger == 'clock' and not sim_time:
            raise DobServoError("trigger 'clock' needs use_sim_time true (the /clock of the "
                                "plant); use 'joint_states' for a loop on wall time")
        if trigger not in ('clock', 'joint_states'):
            raise DobServoError(f'trigger {trigger!r} is not one of auto, clock, joint_states')
        return trigger

    def _spec(self, overrides=None):
        params = {p.name: parameter_value(self.get_parameter(p.name))
                  for p in SOURCE_PARAMETERS if p.field}
        params.update(overrides or {})
        return profile_spec(params)

    def validate_parameters(self, parameters):
        """Accept changes only if the resulting profile is valid (built here, once)."""
        self.candidate = None
        fields = {p.name for p in SOURCE_PARAMETERS if p.field}
        overrides = {p.name: parameter_value(p) for p in parameters if p.name in fields}

        def build(changes):
            spec = self._spec(changes)
            self.candidate = (spec, make_profile(spec))
        result = check_parameters(overrides, build, self.faults)
        if not result.successful:
            self.candidate = None
        return result

    def stage_parameters(self, parameters):
        """After acceptance: the validated profile takes effect at the next step."""
        if self.candidate is not None:
            self.pending, self.candidate = self.candidate, None

    def _apply_pending(self, t):
        new, profile = self.pending
        self.pending = None
        old = self.spec
        if (new.get('profile') == old.get('profile') and new.get('profile') in ('sine', 'square')
                and new.get('frequency_hz') != old.get('frequency_hz')
                and new.get('phase') == old.get('phase') and t >= new.get('start_time', 0.0)):
            # Same phase at t with the new frequency: no jump in the waveform.
            elapsed = t - new.get('start_time', 0.0)
            old_phase = 2.0 * math.pi * old.get('frequency_hz', 1.0) * elapsed + old.get(
                'phase', 0.0)
            new_phase = old_phase - 2.0 * math.pi * new.get('frequency_hz', 1.0) * elapsed
            new = dict(new, phase=math.remainder(new_phase, 2.0 * math.pi))
            profile = make_profile(new)
        self.spec = new
        self.profile = profile
        self.get_logger().info(f'{self.TOPIC}: now {new}')

    def on_joint_state(self, msg):
        """Answer the joint state of step k: publish each unpublished step through k + lead."""
        if self.joint not in msg.name:
            self.faults['bad_joint_state'] += 1
            self.get_logger().warn(f'ignored joint state without joint {self.joint!r}',
                                   throttle_duration_sec=1.0)
            return
        ns = stamp_to_ns(msg.header.stamp)
        self.sample_check.observe(ns)
        if ns + self.dt_ns < self.next_ns - self.lead_ns or \
                ns - self.next_ns > MAX_SOURCE_BURST_STEPS * self.dt_ns:
            self.next_ns = ns  # a new run (time went back) or a far jump ahead
        self.publish_through(ns + self.lead_ns)

    def on_clock_jump(self, jump):
        """
        Answer a change of the ROS time (a /clock message): publish through it + the lead.

        ``use_sim_time`` keeps only the newest /clock message (depth 1), so
        a source that fell behind sees the clock skip steps: it publishes
        every step it has not published yet, up to the new one. A jump
        backwards (a new run) starts over from there.
        """
        ns = self.get_clock().now().nanoseconds
        if jump.delta.nanoseconds < 0 or ns - self.next_ns > MAX_SOURCE_BURST_STEPS * self.dt_ns:
            self.next_ns = ns
        self.publish_through(ns + self.lead_ns)

    def publish_through(self, ns):
        """Publish every step from the next unpublished one through time `ns`."""
        while self.next_ns <= ns:
            self.publish_value(self.next_ns)
            self.next_ns += self.dt_ns

    def publish_value(self, ns):
        """Publish the value for time `ns` (applying staged parameter changes first)."""
        t = ns / 1e9
        if self.pending is not None:
            self._apply_pending(t)
        self.pub.publish(self.message(ns, t, self.profile(t)))

    def message(self, ns, t, value):
        """Return the message for `value` at `ns`."""
        return joint_state(self.joint, ns, effort=[value])

    def on_shutdown(self):
        """Return the closing summary: fault counters."""
        return f'faults {self.faults}'
