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
    error (exit code 3).
realtime
    A wall-clock timer steps the plant at 1/sample_time; the last command is
    held, and zeroed after ``command_timeout`` s without one (watchdog).
"""

import json
import math
import time

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .core.config import PAPER_PLANT_DEN, PAPER_PLANT_NUM, PlantConfig
from .core.errors import ConfigError
from .core.plant import MeasurementNoise, Plant
from .core.timebase import dt_to_ns
from .interface import COMMAND, DISTURBANCE, JOINT_STATES, PLANT_STATE, PLANT_STATE_FIELDS
from .node_common import descriptor, first_value, joint_state, NodeExit, ns_to_stamp
from .node_common import run_node, SERVO_QOS, stamp_to_ns


class PlantNode(Node):
    """Simulated servo axis publishing /joint_states and /clock."""

    NODE_NAME = 'plant'

    def __init__(self):
        super().__init__(self.NODE_NAME)
        ro = True
        self.declare_parameter('joint_name', 'servo', descriptor('joint name', read_only=ro))
        self.declare_parameter('model.num', list(PAPER_PLANT_NUM), descriptor(
            'numerator of the actual plant P(s), descending powers of s', 'rad/V', read_only=ro))
        self.declare_parameter('model.den', list(PAPER_PLANT_DEN), descriptor(
            'denominator of P(s), descending powers of s', read_only=ro))
        self.declare_parameter('sample_time', 1e-3, descriptor(
            'step dt', 's', 1e-6, 1.0, read_only=ro))
        self.declare_parameter('substeps', 1, descriptor(
            'exact ZOH sub-steps per step', None, 1, 1000, read_only=ro, integer=True))
        self.declare_parameter('initial_state', [0.0], descriptor(
            'initial state of the tf2ss realisation ([0.0] or [] = zeros)', read_only=ro))
        self.declare_parameter('noise.stddev', 0.0, descriptor(
            'measurement noise standard deviation', 'rad', 0.0, None, read_only=ro))
        self.declare_parameter('noise.seed', 0, descriptor(
            'measurement noise seed', None, 0, 2**31 - 1, read_only=ro, integer=True))
        self.declare_parameter('mode', 'lockstep', descriptor(
            'lockstep | realtime', read_only=ro, additional='one of: lockstep, realtime'))
        self.declare_parameter('duration', 8.0, descriptor(
            'run length, then the node exits (0 = no end)', 's', 0.0, None, read_only=ro))
        self.declare_parameter('command_timeout', 0.05, descriptor(
            'realtime: zero the command after this long without one', 's', 0.0, None))
        self.declare_parameter('peer_timeout', 10.0, descriptor(
            'lockstep: stop with an error after this long without a reply', 's', 0.01, None))
        self.declare_parameter('start_timeout', 30.0, descriptor(
            'stop with an error if the peers have not appeared after this long', 's', 0.1,
            None))
        self.declare_parameter('wait_for_subscribers', 1, descriptor(
            'start once /joint_states has this many matched subscribers', None, 0, 100,
            read_only=ro, integer=True))
        self.declare_parameter('wait_for_disturbance', True, descriptor(
            'lockstep: wait for the disturbance of every step (false: d = 0 if none)',
            read_only=ro))
        self.declare_parameter('stats_file', '', descriptor(
            'write timing statistics (JSON) here at the end', read_only=ro))

        p = {name: self.get_parameter(name).value for name in (
            'model.num', 'model.den', 'sample_time', 'substeps', 'initial_state', 'noise.stddev',
            'noise.seed', 'duration')}
        initial = [float(v) for v in p['initial_state']]
        if not any(initial):
            initial = []
        p['initial_state'] = initial
        self.config = PlantConfig.from_params(p)
        self.mode = self.get_parameter('mode').value
        if self.mode not in ('lockstep', 'realtime'):
            raise ConfigError(f"mode must be 'lockstep' or 'realtime', got {self.mode!r}")
        self.joint = self.get_parameter('joint_name').value
        self.plant = Plant(self.config.model(), self.config.sample_time, self.config.substeps,
                           self.config.initial_state or None)
        self.noise = MeasurementNoise(self.config.noise_stddev, self.config.noise_seed)
        self.dt_ns = dt_to_ns(self.config.sample_time)
        self.steps = self.config.steps() if self.config.duration > 0 else math.inf
        self.k = 0
        self.started = False
        self.faults = {'bad_command': 0, 'bad_disturbance': 0, 'watchdog': 0, 'stale': 0}
        self.commands = {}
        self.disturbances = {}
        self.held_command = (0.0, None)
        self.held_disturbance = 0.0
        self.periods = []
        self.last_tick = None
        self.applied = None

        self.clock_pub = self.create_publisher(Clock, '/clock', SERVO_QOS)
        self.js_pub = self.create_publisher(JointState, JOINT_STATES, SERVO_QOS)
        self.state_pub = self.create_publisher(Float64MultiArray, PLANT_STATE, SERVO_QOS)
        self.cmd_sub = self.create_subscription(JointState, COMMAND, self.on_command, SERVO_QOS)
        self.dist_sub = self.create_subscription(JointState, DISTURBANCE, self.on_disturbance,
                                                 SERVO_QOS)
        self.created = time.monotonic()
        self.last_progress = self.created
        self.wait_timer = self.create_timer(0.01, self.check_start)
        self.get_logger().info(
            f'{self.mode} plant, dt={self.config.sample_time} s, '
            f'{self.config.duration} s run; waiting for peers')

    # -- start-up -----------------------------------------------------------
    def peers_ready(self):
        """Return (ready, what is missing)."""
        missing = []
        wanted = self.get_parameter('wait_for_subscribers').value
        if self.js_pub.get_subscription_count() < wanted:
            missing.append(f'{wanted} subscriber(s) of {JOINT_STATES} '
                           f'(have {self.js_pub.get_subscription_count()})')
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
                raise NodeExit(3, 'error: peers did not appear: missing ' + '; '.join(missing))
            return
        self.wait_timer.cancel()
        self.started = True
        self.get_logger().info('peers matched; starting')
        self.t_start = time.monotonic()
        if self.mode == 'lockstep':
            self.watchdog = self.create_timer(0.05, self.check_peers)
            self.publish_step()
        else:
            self.publish_step()
            self.timer = self.create_timer(self.config.sample_time, self.on_tick)
            self.last_tick = time.monotonic()

    # -- inputs -------------------------------------------------------------
    def on_command(self, msg):
        """Store the command u of the step it answers."""
        u, reason = first_value(msg, 'effort', self.joint)
        if reason:
            self.faults['bad_command'] += 1
            self.get_logger().warn(f'ignored command: {reason}', throttle_duration_sec=1.0)
            return
        ns = stamp_to_ns(msg.header.stamp)
        if self.mode == 'realtime':
            self.held_command = (u, time.monotonic())
            return
        if ns < self.k * self.dt_ns:
            self.faults['stale'] += 1
            return
        self.commands[ns] = u
        self.try_advance()

    def on_disturbance(self, msg):
        """Store the input disturbance d of a step."""
        d, reason = first_value(msg, 'effort', self.joint)
        if reason:
            self.faults['bad_disturbance'] += 1
            self.get_logger().warn(f'ignored disturbance: {reason}', throttle_duration_sec=1.0)
            return
        if self.mode == 'realtime':
            self.held_disturbance = d
            return
        ns = stamp_to_ns(msg.header.stamp)
        if ns < self.k * self.dt_ns:
            self.faults['stale'] += 1
            return
        self.disturbances[ns] = d
        self.try_advance()

    # -- stepping -----------------------------------------------------------
    def try_advance(self):
        """Lockstep: apply step k once its command and disturbance are in."""
        if not self.started:
            return
        ns = self.k * self.dt_ns
        if ns not in self.commands:
            return
        wait_d = self.get_parameter('wait_for_disturbance').value
        if ns not in self.disturbances:
            if wait_d or self.dist_sub.get_publisher_count() > 0:
                return
            d = 0.0
        else:
            d = self.disturbances.pop(ns)
        u = self.commands.pop(ns)
        self.apply(u, d)
        self.last_progress = time.monotonic()
        if self.k >= self.steps:
            self.publish_applied()
            self.finish()
            return
        self.publish_step()

    def on_tick(self):
        """Realtime: step with the held command, watchdog-zeroed when stale."""
        if not self.started:
            return
        now = time.monotonic()
        self.periods.append(now - self.last_tick)
        self.last_tick = now
        u, received = self.held_command
        if received is None or now - received > self.get_parameter('command_timeout').value:
            if received is not None:
                self.faults['watchdog'] += 1
            u = 0.0
        self.apply(u, self.held_disturbance)
        if self.k >= self.steps:
            self.publish_applied()
            self.finish()
            return
        self.publish_step()

    def apply(self, u, d):
        """Advance the plant over step k with u + d and publish what was applied."""
        y_true = self.plant.position()
        y_measured = y_true + self.noise.sample(self.k)
        velocity = self.plant.velocity()
        t = self.k * self.dt_ns / 1e9
        self.plant.step(u + d)
        self.applied = self._plant_state((t, y_true, y_measured, velocity, u, d, u + d))
        self.k += 1

    def _plant_state(self, values):
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=','.join(PLANT_STATE_FIELDS),
                                              size=len(values), stride=len(values))]
        msg.data = [float(v) for v in values]
        return msg

    def publish_step(self):
        """
        Publish the joint state of the current step k, then /clock and the plant state.

        The joint state goes first: it is what the controller waits for.
        """
        ns = self.k * self.dt_ns
        y = self.plant.position() + self.noise.sample(self.k)
        self.js_pub.publish(joint_state(self.joint, ns, [y], [self.plant.velocity()],
                                        [self.plant.last_input]))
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
            raise NodeExit(3, f'error: no {what} for step {self.k} '
                              f'(t={ns / 1e9:.3f} s) within {silent:.1f} s; is a peer dead?')

    def finish(self):
        """End of the run: stop stepping, let the last samples reach the readers, exit."""
        wall = time.monotonic() - self.t_start
        self.started = False
        for timer in (getattr(self, 'timer', None), getattr(self, 'watchdog', None)):
            if timer is not None:
                timer.cancel()
        self.summary = (f'done: {self.k} steps in {wall:.3f} s wall '
                        f'({self.k / wall:.0f} steps/s); faults {self.faults}')
        self.wall = wall
        self.create_timer(0.5, self.exit_done)

    def exit_done(self):
        """Leave the executor with exit code 0."""
        raise NodeExit(0, self.summary)

    def on_shutdown(self):
        """Write the timing statistics, if asked."""
        path = self.get_parameter('stats_file').value
        if not path:
            return
        stats = {'mode': self.mode, 'steps': self.k, 'faults': self.faults,
                 'wall_s': getattr(self, 'wall', None)}
        if self.periods:
            import numpy as np
            periods = np.asarray(self.periods[1:])
            err = np.abs(periods - self.config.sample_time)
            stats.update({
                'period_error_p50_ms': float(np.percentile(err, 50) * 1e3),
                'period_error_p99_ms': float(np.percentile(err, 99) * 1e3),
                'period_error_max_ms': float(err.max() * 1e3),
                'missed_periods': int(np.sum(periods > 1.5 * self.config.sample_time)),
                'periods': int(periods.size)})
        with open(path, 'w', encoding='utf-8') as handle:
            json.dump(stats, handle, indent=2)


def main(args=None):
    """Run the plant node."""
    return run_node(PlantNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
