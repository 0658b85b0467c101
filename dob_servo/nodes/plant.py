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
Plant simulator node: the actual servo P(s), stepped exactly (ZOH).

Modes
-----
lockstep
    The plant owns simulated time: it publishes ``/clock`` and the joint state
    of step k, and moves to k + 1 only once the command (and the disturbance)
    stamped t_k have arrived. Runs as fast as the middleware allows; results do
    not depend on load. A peer silent for ``peer_timeout`` s stops it with an
    error (exit code 3). ``command_delay`` D > 0 applies each command D steps
    late (the core ``CommandDelay`` of ``dob-servo simulate --delay D``; 0 V
    before the first arrives), so a lockstep run reproduces the simulator's
    delayed loop exactly.
realtime
    A dedicated thread steps the plant at absolute wall-clock deadlines
    start + k dt (sleep, then a short spin; SCHED_FIFO when permitted); the last
    command is held (the newest that has arrived: the command reader keeps
    the last sample only, a command stamped before the held one is counted
    ``stale`` and dropped), and zeroed after ``command_timeout`` s without one
    (watchdog). A deadline missed by more than a period is counted and the
    thread resynchronises to the grid (no burst of catch-up steps). That
    thread takes the command and disturbance messages itself at each step; the
    executor serves only parameters and timers in the main thread, so it never
    holds the GIL at a deadline.
"""

from array import array
import json
import math
import time

from rclpy.clock import Clock as RclpyClock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout, String

from .plant_realtime import RealtimeStepper
from ..core.config import PlantConfig
from ..core.diagnostics import HealthSample, missed_periods, percentiles
from ..core.errors import ConfigError
from ..core.param_tables import PLANT_PARAMETERS, RUN_MODES
from ..core.plant_side import PlantSide
from ..core.plausibility import array_entry, joint_entry
from ..core.timebase import dt_to_ns, SampleTimeCheck
from ..runtime.cpu_latency import CpuLatencyRequest
from ..runtime.declare_params import declare_parameters
from ..runtime.diagnostics import NodeDiagnostics
from ..runtime.graph import SingleWriterGuard
from ..runtime.host_probe import HostSelfCheck, PLANT_STATS_QOS
from ..runtime.live_view import LiveView
from ..runtime.messages import control_path_qos, first_value, joint_state, JOINT_STATES_QOS
from ..runtime.messages import ns_to_stamp, queue_qos, stamp_to_ns, writer_qos
from ..runtime.node import EXIT_FAULT, EXIT_OK, EXIT_PEER_TIMEOUT, NodeExit, run_node
from ..runtime.ports import Ports
from ..wire.cdr import decode_float64_multi_array, decode_joint_state
from ..wire.errors import WireError
from ..wire.topics import CLOCK, COMMAND, DISTURBANCE, JOINT_STATES, PLANT_STATE
from ..wire.topics import PLANT_STATE_FIELDS
from ..wire.topics import PLANT_STATS, relative

#: Longest wait at the end of a run for the readers' acknowledgements (s).
EXIT_ACK_TIMEOUT = 5.0
#: Realtime: a run whose watchdog zeroed the command on more than this fraction of its
#: steps is reported as a fault (the axis stood at 0 V for 1 % of the experiment).
WATCHDOG_FAULT_FRACTION = 0.01

__all__ = ['EXIT_ACK_TIMEOUT', 'main', 'PlantNode', 'WATCHDOG_FAULT_FRACTION', 'WATCHED_FAULTS']

#: Fault counts whose growth is a WARN on /diagnostics (the watchdog has its thresholds).
WATCHED_FAULTS = ('bad_command', 'bad_disturbance')


class PlantNode(Node):
    """Simulated servo axis publishing /joint_states and /clock."""

    NODE_NAME = 'plant'
    PARAMETERS = PLANT_PARAMETERS

    def __init__(self):
        super().__init__(self.NODE_NAME)
        p = declare_parameters(self, PLANT_PARAMETERS)
        if not any(float(v) for v in p['initial_state']):
            p['initial_state'] = []
        self.config = PlantConfig.from_params(p)
        self.mode = self.get_parameter('mode').value
        if self.mode not in RUN_MODES:
            raise ConfigError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        self.joint = self.get_parameter('joint').value
        # /joint_states names these joints too, at rest (a robot's joint_state_broadcaster).
        self.joint_names = [j for j in self.get_parameter('extra_joints').value if j] + [
            self.joint]
        self.rest = array('d', [0.0] * (len(self.joint_names) - 1))
        # float64_multi_array: a forward command controller's command, one element, no stamp.
        self.array_commands = (
            self.get_parameter('command_interface').value == 'float64_multi_array')
        if self.array_commands and self.mode != 'realtime':
            raise ConfigError('command_interface float64_multi_array needs mode realtime: its '
                              'commands carry no stamp, and a lockstep step waits for the one '
                              'stamped like it')
        command_delay = self.get_parameter('command_delay').value
        if command_delay and self.mode != 'lockstep':
            raise ConfigError(f'command_delay is lockstep only (got {command_delay} steps with '
                              f'mode {self.mode!r}): a realtime loop has its own delay')
        # Delay, clip, plant, noise and the watchdog: the core's, as in the simulator.
        self.side = PlantSide(self.config, command_delay,
                              command_timeout=self.get_parameter('command_timeout').value)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.dt_ns = dt_to_ns(self.config.sample_time)
        # Lockstep: the disturbance node publishes one sample per step, on its own grid.
        self.disturbance_check = SampleTimeCheck(
            self.NODE_NAME, self.config.sample_time, DISTURBANCE,
            stamped_by='the disturbance node')
        self.steps = self.config.steps() if self.config.duration > 0 else math.inf
        self.started = False
        # bad_command / bad_disturbance: all rejections; command_<kind>: each kind of them.
        # 'watchdog' is the core's count (fault_counts).
        self.faults = {'bad_command': 0, 'bad_disturbance': 0, 'watchdog': 0, 'stale': 0}
        self.plausible_limits = {'bad_command': self.config.command_plausible_limit,
                                 'bad_disturbance': math.inf}
        self.commands = {}
        self.disturbances = {}
        self.applied = None
        # Lockstep hot path: the read-only wait_for_disturbance and the plant state layout.
        self.wait_disturbance = self.get_parameter('wait_for_disturbance').value
        self.clock_every = self.get_parameter('clock_every').value
        size = len(PLANT_STATE_FIELDS)
        self.state_layout = MultiArrayLayout(dim=[MultiArrayDimension(
            label=','.join(PLANT_STATE_FIELDS), size=size, stride=size)])

        realtime = self.mode == 'realtime'
        # Inputs and outputs by topic (the composed servo wires them in the process).
        self.ports = Ports(self)
        self.clock_pub = self.create_publisher(Clock, CLOCK, writer_qos(self.mode))
        self.js_pub = self.ports.publisher(JointState, JOINT_STATES,
                                           writer_qos(self.mode, JOINT_STATES_QOS),
                                           from_other_thread=realtime)
        self.state_pub = self.create_publisher(Float64MultiArray, relative(PLANT_STATE),
                                               writer_qos(self.mode))
        # Realtime: the stepping thread takes the inputs as CDR bytes (RealtimeStepper),
        # the newest command only (keep-last 1), every disturbance (each waits for its step).
        self.cmd_sub = self.ports.subscribe(
            Float64MultiArray if self.array_commands else JointState, COMMAND, self.on_command,
            control_path_qos(self.mode), raw=realtime,
            take=self.hold_command_message if realtime else None,
            on_local=self._read_locally).subscription
        self.dist_sub = self.ports.subscribe(
            JointState, DISTURBANCE, self.on_disturbance, queue_qos(self.mode), raw=realtime,
            take=self.queue_disturbance_message if realtime else None,
            on_local=self._read_locally).subscription
        self.stepper = RealtimeStepper(self, self.cmd_sub, self.dist_sub) if realtime else None
        #: Publishers whose readers must have every sample before the process exits
        #: (the composed servo adds the other nodes' ones).
        self.exit_publishers = [self.js_pub, self.state_pub, self.clock_pub]
        #: The composed servo's other outputs (``wait_for_output_subscribers``).
        self.observed_outputs = []
        # Realtime: the self-check at the start and the run's statistics at the end (latched).
        self.stats_pub = self.create_publisher(String, relative(PLANT_STATS), PLANT_STATS_QOS) \
            if realtime else None
        if realtime:
            self.exit_publishers.append(self.stats_pub)
        self.self_check = None
        self.writer_guard = SingleWriterGuard(self, (CLOCK, JOINT_STATES, PLANT_STATE),
                                              watched=(COMMAND,))
        self.cpu_latency = CpuLatencyRequest(self.get_parameter('cpu_latency_us').value)
        if self.cpu_latency.microseconds >= 0:
            self.log_outcome(self.cpu_latency.held, self.cpu_latency.status)
        self.created = time.monotonic()
        self.last_progress = self.created
        # Wall-clock timers, also when this node is given use_sim_time.
        self.steady = RclpyClock(clock_type=ClockType.STEADY_TIME)
        self.wait_timer = self.create_timer(0.01, self.check_start, clock=self.steady)
        self.watchdog = None  # lockstep: the peers' watchdog timer, from the start
        self.command_delay = command_delay
        # /diagnostics: the realtime timing read so far (stepping statistics, missed periods).
        self.health_read = {'periods': 0, 'ages': 0, 'missed': 0}
        self.diagnostics = NodeDiagnostics(self, self.health, lambda: {
            name: self.faults[name] for name in WATCHED_FAULTS})
        self.live_view = None
        port = self.get_parameter('foxglove_port').value
        if port:
            self.live_view = LiveView(self, port, self.get_parameter('foxglove_host').value)
            self.get_logger().info(f'live view: Foxglove WebSocket on {self.live_view.url}')
        self.get_logger().info(
            f'{self.mode} plant, dt={self.config.sample_time} s, '
            f'{self.config.duration} s run, command delay {command_delay} step(s); '
            'waiting for peers')

    # -- start-up -----------------------------------------------------------
    def peers_ready(self):
        """Return (ready, what is missing)."""
        missing = []
        counts = [(publisher.get_subscription_count(), topic, self.get_parameter(parameter).value)
                  for publisher, topic, parameter in (
                      (self.js_pub, JOINT_STATES, 'wait_for_subscribers'),
                      (self.clock_pub, CLOCK, 'wait_for_clock_subscribers'),
                      (self.state_pub, PLANT_STATE, 'wait_for_state_subscribers'))]
        # The composed servo's other outputs: DDS readers only, as a realtime writer is
        # volatile and an observer (the recorder) matched after the first step lost it.
        wanted = self.get_parameter('wait_for_output_subscribers').value
        counts += [(output.publisher.get_subscription_count(), topic, wanted)
                   for topic, output in self.observed_outputs]
        for have, topic, wanted in counts:
            if self.live_view is not None:
                have -= self.live_view.readers_of(topic)
            if have < wanted:
                missing.append(f'{wanted} subscriber(s) of {topic} (have {have})')
        if self.mode == 'lockstep':
            if self.cmd_sub.get_publisher_count() < 1:
                missing.append(f'a publisher of {COMMAND}')
            if self.get_parameter('wait_for_disturbance').value and \
                    self.dist_sub.get_publisher_count() < 1:
                missing.append(f'a publisher of {DISTURBANCE}')
        return not missing, missing

    def check_start(self):
        """Start the run once the peers are matched."""
        ready, missing = self.peers_ready()
        if not ready:
            if time.monotonic() - self.created > self.get_parameter('start_timeout').value:
                raise NodeExit(EXIT_PEER_TIMEOUT,
                               'error: peers did not appear: missing ' + '; '.join(missing))
            return
        self.wait_timer.cancel()
        self.started = True
        self.get_logger().info('peers matched; starting')
        self.t_start = time.monotonic()
        if self.mode == 'lockstep':
            self.watchdog = self.create_timer(0.05, self.check_peers, clock=self.steady)
            self.publish_step()
        else:
            self.self_check = HostSelfCheck(self, self.dt_ns, self.cpu_latency,
                                            self.publish_stats)
            if self.array_commands:
                self.self_check.finish([])  # array commands carry no stamp to pair
            else:
                self.self_check.start_round_trip()
            self.publish_step()
            self.stepper.start(self.get_parameter('lock_memory').value,
                               self.get_parameter('realtime_cpu').value, self.on_realtime_done)
            self.t_start = self.stepper.start_ns / 1e9

    def log_outcome(self, ok, status):
        """Log the status of a start-up request: info if `ok`, else a warning; return it."""
        (self.get_logger().info if ok else self.get_logger().warn)(status)
        return status

    # -- inputs -------------------------------------------------------------
    def read_input(self, msg, fault):
        """Return (value, stamp ns) of a command or disturbance, or None (counted as `fault`)."""
        if fault == 'bad_command' and self.array_commands:
            value, kind, reason = array_entry(msg.data, 'effort', self.plausible_limits[fault])
            return self.accept_input(value, kind, reason, fault, None)
        value, kind, reason = first_value(msg, 'effort', self.joint, self.plausible_limits[fault])
        return self.accept_input(value, kind, reason, fault, stamp_to_ns(msg.header.stamp))

    def read_raw_input(self, data, fault):
        """As :meth:`read_input`, from the CDR bytes of a JointState (realtime)."""
        if fault == 'bad_command' and self.array_commands:
            try:
                _, data = decode_float64_multi_array(data)
            except WireError as error:
                return self.accept_input(None, 'undecodable',
                                         f'undecodable Float64MultiArray ({error})', fault, None)
            value, kind, reason = array_entry(data, 'effort', self.plausible_limits[fault])
            return self.accept_input(value, kind, reason, fault, None)
        try:
            stamp, names, _, _, effort = decode_joint_state(data)
        except WireError as error:
            return self.accept_input(None, 'undecodable', f'undecodable JointState ({error})',
                                     fault, None)
        value, kind, reason = joint_entry(names, effort, 'effort', self.joint,
                                          self.plausible_limits[fault])
        return self.accept_input(value, kind, reason, fault, stamp)

    def accept_input(self, value, kind, reason, fault, ns):
        """Return (value, ns), or count `fault` and its `kind`, warn (throttled), return None."""
        if reason:
            self.faults[fault] += 1
            what = fault.split('_', 1)[1]
            key = f'{what}_{kind}'
            self.faults[key] = self.faults.get(key, 0) + 1
            self.get_logger().warn(f'ignored {what}: {reason}', throttle_duration_sec=1.0)
            return None
        return value, ns

    def on_command(self, msg):
        """Lockstep: store the command u of the step it answers."""
        entry = self.read_input(msg, 'bad_command')
        if entry is None:
            return
        u, ns = entry
        if ns < self.k * self.dt_ns:
            self.faults['stale'] += 1
            return
        self.commands[ns] = u
        self.try_advance()

    def on_disturbance(self, msg):
        """Lockstep: store the input disturbance d of a step."""
        entry = self.read_input(msg, 'bad_disturbance')
        if entry is None:
            return
        d, ns = entry
        self.disturbance_check.observe(ns)
        if ns < self.k * self.dt_ns:
            self.faults['stale'] += 1
            return
        self.disturbances[ns] = d
        self.try_advance()

    def hold_command_message(self, msg):
        """Realtime, in the process: hold the command of `msg` for the stepping thread."""
        entry = self.read_input(msg, 'bad_command')
        if entry is not None:
            self.stepper.hold_command(entry[0], entry[1], time.monotonic_ns())

    def queue_disturbance_message(self, msg):
        """Realtime, in the process: queue the disturbance of `msg` for its step."""
        entry = self.read_input(msg, 'bad_disturbance')
        if entry is not None:
            self.stepper.add_disturbance(*entry)

    def _read_locally(self, port):
        """Read `port`'s stand-in: the composed servo serves its topic in the process."""
        if port.topic == COMMAND:
            self.cmd_sub = port.subscription
        else:
            self.dist_sub = port.subscription
        if self.stepper is not None:
            self.stepper.command_sub, self.stepper.disturbance_sub = self.cmd_sub, self.dist_sub

    def flush_at_exit(self, publishers):
        """At the end of the run, wait for the readers of `publishers` too (the composed servo)."""
        self.exit_publishers.extend(publishers)

    def wait_for_observers_of(self, outputs):
        """
        Start only once each port of `outputs` has ``wait_for_output_subscribers`` DDS readers.

        `outputs` is a ``{topic: OutputPort}`` mapping (a node's ``ports.outputs``).

        The composed servo's controller and sources publish from this process:
        their observers (the recorder) must be matched before the first step.
        """
        self.observed_outputs.extend(outputs.items())

    # -- stepping -----------------------------------------------------------
    def try_advance(self):
        """Lockstep: apply step k once its command and disturbance are in."""
        if not self.started:
            return
        ns = self.k * self.dt_ns
        if ns not in self.commands:
            return
        if ns not in self.disturbances:
            if self.wait_disturbance or self.dist_sub.get_publisher_count() > 0:
                return
            d = 0.0
        else:
            d = self.disturbances.pop(ns)
        self.apply(self.commands.pop(ns), d, ns)
        self.last_progress = time.monotonic()
        if self.k >= self.steps:
            self.publish_applied()
            self.finish()
            return
        self.publish_step()

    def on_realtime_done(self):
        """Executor thread: the stepping thread ended (run complete or failed)."""
        if not self.started:
            return
        if self.stepper.error is not None:
            raise NodeExit(EXIT_FAULT,
                           f'error: realtime stepping failed: {self.stepper.error!r}')
        self.finish()

    def apply(self, u, d, command_ns, silent_for=0.0):
        """
        Advance the plant over step k with u + d and stage the plant state of the step.

        Parameters
        ----------
        u : float or None
            The command for the step (V), None if none has come yet (0 V). The core's
            plant side zeroes it after ``command_timeout`` s of `silent_for`
            (watchdog), delays it by ``command_delay`` and clips it to
            ``input_limit``; the value applied is in the plant state and in the
            next joint state's ``effort[0]``.
        d : float
            The input disturbance of the step (V).
        command_ns : int or None
            Stamp (ns) of the command `u`; None if none.
        silent_for : float
            Time since `u` was received (s).

        """
        sample = self.side.measure()
        t = self.k * self.dt_ns / 1e9
        step = self.side.step(u, d, command_ns, silent_for)
        command_t = math.nan if step.stamp is None else step.stamp / 1e9
        self.applied = self._plant_state(
            (t, sample.y_true, sample.y, sample.velocity, step.applied, d, step.applied + d,
             command_t))

    @property
    def k(self):
        """Return the current step (the core plant side's)."""
        return self.side.k

    def on_parameters_set(self, parameters):
        """Hand a new ``command_timeout`` to the core's watchdog."""
        for parameter in parameters:
            if parameter.name == 'command_timeout':
                self.side.command_timeout = float(parameter.value)

    def fault_counts(self):
        """Return the fault counters, the core's watchdog count included."""
        self.faults['watchdog'] = self.side.watchdog_steps
        return self.faults

    def _plant_state(self, values):
        return Float64MultiArray(layout=self.state_layout, data=array('d', values))

    def publish_step(self):
        """
        Publish the joint state of the current step k, then /clock and the plant state.

        The joint state's ``effort[0]`` is what a servo amplifier reports: the
        command applied over the last step (not u + d; the true d is on
        ``/servo/plant_state``). The joint state goes first: it is what the
        controller waits for. /clock
        goes out on every ``clock_every``-th step only (both modes; in realtime the
        stepping thread takes the bursts of early samples it causes, cheaply).
        """
        ns = self.k * self.dt_ns
        sample = self.side.measure()
        if self.rest:
            msg = joint_state(self.joint, ns, self.rest + array('d', (sample.y,)),
                              self.rest + array('d', (sample.velocity,)),
                              self.rest + array('d', (sample.applied,)))
            msg.name = self.joint_names
            self.js_pub.publish(msg)
        else:
            self.js_pub.publish(joint_state(self.joint, ns, [sample.y], [sample.velocity],
                                            [sample.applied]))
        if self.k % self.clock_every == 0:
            clock = Clock()
            ns_to_stamp(ns, clock.clock)
            self.clock_pub.publish(clock)
        self.publish_applied()

    def publish_applied(self):
        """Publish the plant state of the step just applied, if any."""
        if self.applied is not None:
            self.state_pub.publish(self.applied)
            self.applied = None

    def check_peers(self):
        """Lockstep watchdog: stop with an error when no reply comes."""
        silent = time.monotonic() - self.last_progress
        limit = self.get_parameter('peer_timeout').value
        if self.k == 0:
            # Step 0 may wait for discovery to complete on every link.
            limit = max(limit, self.get_parameter('start_timeout').value)
        if silent > limit:
            ns = self.k * self.dt_ns
            missing = [name for name, store in (('command', self.commands),
                                                ('disturbance', self.disturbances))
                       if ns not in store]
            what = ' or '.join(missing) or 'reply'
            if 'command' in missing and self.faults['bad_command']:
                what += (f" ({self.faults['bad_command']} commands rejected: "
                         f'{self.fault_counts()})')
            hint = ''
            if self.clock_every > 1 and self.k % self.clock_every:
                hint = (f' (with clock_every={self.clock_every} the sources need '
                        f'lookahead_steps >= {self.clock_every}, a player sync_lookahead >= '
                        f'{self.clock_every * self.config.sample_time:g} s)')
            raise NodeExit(EXIT_PEER_TIMEOUT,
                           f'error: no {what} for step {self.k} (t={ns / 1e9:.3f} s) '
                           f'within {silent:.1f} s; is a peer dead?' + hint)

    def finish(self):
        """End of the run: stop stepping, let the last samples reach the readers, exit."""
        wall = time.monotonic() - self.t_start
        if self.stepper is not None:
            self.stepper.stop()
            wall = self.stepper.wall()  # start to the last step
        self.started = False
        if self.watchdog is not None:
            self.watchdog.cancel()
        self.summary = (f'done: {self.k} steps in {wall:.3f} s wall '
                        f'({self.k / wall:.0f} steps/s); faults {self.fault_counts()}; '
                        f'{self.side.saturated_steps} steps saturated at input_limit '
                        f'{self.side.input_limit:g} V')
        self.wall = wall
        if self.self_check is not None:
            self.self_check.finish()  # if the run ended before the round trip was measured
            self.publish_stats(self.run_stats(), kind='run')
        self.exit_deadline = time.monotonic() + EXIT_ACK_TIMEOUT
        self.create_timer(0.02, self.exit_when_acknowledged, clock=self.steady)

    def publish_stats(self, stats, kind='self_check'):
        """Publish `stats` as JSON on ``/servo/plant_stats`` (latched: the recorder's record)."""
        self.stats_pub.publish(String(data=json.dumps({'kind': kind, **stats})))

    def run_stats(self):
        """Return the run's statistics: steps, faults and, in realtime, timing and self-check."""
        stats = {'mode': self.mode, 'steps': self.k, 'faults': self.fault_counts(),
                 'saturated_steps': self.side.saturated_steps,
                 'wall_s': getattr(self, 'wall', None),
                 'clock_every': self.clock_every, 'cpu_latency': self.cpu_latency.status}
        if self.stepper is not None and self.stepper.thread is not None:
            self.stepper.stop(timeout=2.0)
            stats.update(self.stepper.stats(self.config.sample_time, self.k,
                                            getattr(self, 'wall', None)))
        if self.self_check is not None:
            stats['self_check'] = self.self_check.result
        return stats

    def exit_when_acknowledged(self):
        """
        Leave the executor (exit 0) once every reliable reader has every sample.

        A reader that lags (the recorder, a probe, beside CPU hogs) would lose the
        run's last samples when this process and its writers go (the composed
        ``servo`` takes the controller's and the sources' writers with it). Polled
        without blocking; after ``EXIT_ACK_TIMEOUT`` s it exits anyway, naming the
        topics still unacknowledged.
        """
        waiting = [pub.topic_name for pub in self.exit_publishers
                   if not pub.wait_for_all_acked(Duration(seconds=0))]
        if waiting and time.monotonic() < self.exit_deadline:
            return
        if waiting:
            self.get_logger().warning(
                f'exiting with samples of {waiting} not acknowledged after '
                f'{EXIT_ACK_TIMEOUT:g} s: a reader that lags may miss the last ones')
        raise NodeExit(EXIT_OK, self.summary)

    def health(self):
        """
        Return the loop health for /diagnostics (``core.diagnostics``; the status timer).

        Realtime: the step intervals and command ages the stepping thread added
        since the last status (copied by slicing, under the GIL; the arrays keep
        growing there).
        """
        k = self.k
        realtime = self.mode == 'realtime'
        measured, age, missed = None, None, 0.0
        stepper = self.stepper
        if realtime and getattr(stepper, 'periods', None) is not None:
            read = self.health_read
            periods = stepper.periods[read['periods']:]
            ages = stepper.ages[read['ages']:]
            read['periods'] += len(periods)
            read['ages'] += len(ages)
            read['missed'] += missed_periods(periods, self.dt_ns)
            missed = 100.0 * read['missed'] / max(k + read['missed'], 1)
            if len(periods):
                measured = sum(periods) / len(periods) / 1e9
            age = percentiles(ages)
        elif not realtime and k > 0:
            age = (float(self.command_delay), float(self.command_delay))
        return HealthSample(mode=self.mode, period_target=self.config.sample_time,
                            measured_period=measured, missed_percent=missed, command_age=age,
                            skipped=self.faults['stale'], watchdog=self.side.watchdog_steps,
                            steps=k, started=self.started or k > 0)

    def run_fault(self):
        """
        Return (t of the first zeroing in s, what) if the watchdog zeroed too many steps.

        More than ``WATCHDOG_FAULT_FRACTION`` of the steps run; else None.
        """
        zeroed = self.side.watchdog_steps
        first = self.side.first_watchdog_step
        if first is None or zeroed <= WATCHDOG_FAULT_FRACTION * self.k:
            return None
        return (first * self.dt_ns / 1e9,
                f'the watchdog zeroed the command on {zeroed} of {self.k} steps (more than '
                f'{WATCHDOG_FAULT_FRACTION:.0%}; command_timeout '
                f"{self.get_parameter('command_timeout').value:g} s)")

    def on_shutdown(self):
        """Stop the live view, drop the CPU latency request; write the timing statistics."""
        self.close_live_view()
        self.cpu_latency.close()
        path = self.get_parameter('stats_file').value
        if not path:
            return
        stats = self.run_stats()
        with open(path, 'w', encoding='utf-8') as handle:
            json.dump(stats, handle, indent=2)

    def close_live_view(self):
        """Stop the live view's thread and server, if any."""
        if getattr(self, 'live_view', None) is not None:
            self.live_view.close()

    def destroy_node(self):
        """Stop the live view, then destroy the node."""
        self.close_live_view()
        return super().destroy_node()


def main(args=None):
    """Run the plant node."""
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
