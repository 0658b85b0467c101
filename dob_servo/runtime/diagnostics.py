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
A node's loop health on ``/diagnostics``: one DiagnosticStatus, every ``diagnostics.period``.

As ``diagnostic_updater`` does: a ``diagnostic_msgs/DiagnosticArray`` on the
absolute topic ``/diagnostics`` (default QoS: reliable, volatile, keep last 10),
one status named by the node's full name, with the joint as hardware id. The
status is built by a steady-clock timer in the node's executor thread, between
its callbacks, never in a step: the node hands over a
``core.diagnostics.HealthSample`` of counters it keeps anyway, and
``core.diagnostics.health_status`` grades it against the ``diagnostics.*``
thresholds (settable at runtime; warn must stay below error).
"""

import dataclasses
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType

from ..core.diagnostics import ERROR, health_status, new_faults, OK, WARN
from ..core.errors import ConfigError
from ..core.param_tables import DIAGNOSTICS_PARAMETERS, diagnostics_thresholds

__all__ = ['DIAGNOSTICS_TOPIC', 'NodeDiagnostics']

#: diagnostic_updater's topic, absolute: every node of the robot reports on the same one.
DIAGNOSTICS_TOPIC = '/diagnostics'
_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}
_NAMES = tuple(p.name for p in DIAGNOSTICS_PARAMETERS if p.name != 'diagnostics.period')


class NodeDiagnostics:
    """
    Publish `node`'s loop health on /diagnostics every ``diagnostics.period`` s.

    Parameters
    ----------
    node : rclpy.node.Node
        A node that declared :data:`~dob_servo.core.param_tables.DIAGNOSTICS_PARAMETERS`
        and ``joint``.
    sample : callable
        Returns the node's ``core.diagnostics.HealthSample`` (executor thread);
        a ``measured_period`` of None is measured here, as the wall time per
        step since the last status (from the second status with steps on).
    faults : callable, optional
        Returns ``{name: count}`` of the faults whose growth since the last
        status raises a WARN and becomes the last fault.

    Raises
    ------
    ConfigError
        A warn threshold not below its error threshold (at start-up: exit 2).

    """

    def __init__(self, node, sample, faults=None):
        self.node = node
        self.sample = sample
        self.faults = faults
        self.thresholds = diagnostics_thresholds(self._values({}))
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.name = node.get_fully_qualified_name()
        self.hardware_id = node.get_parameter('joint').value or self.name
        self.last_ns = time.monotonic_ns()
        self.last_steps = 0
        self.last_counts = dict(faults()) if faults else {}
        self.last_fault = ''
        node.add_on_set_parameters_callback(self.validate)
        node.add_post_set_parameters_callback(self.apply)
        self.timer = node.create_timer(node.get_parameter('diagnostics.period').value,
                                       self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _values(self, changes):
        values = {name: self.node.get_parameter(name).value for name in _NAMES}
        values.update({name: value for name, value in changes.items() if name in _NAMES})
        return values

    def validate(self, parameters):
        """On-set callback: refuse thresholds with a warn not below its error, naming both."""
        changes = {p.name: p.value for p in parameters}
        if not set(changes) & set(_NAMES):
            return SetParametersResult(successful=True)
        try:
            diagnostics_thresholds(self._values(changes))
        except (ConfigError, TypeError, ValueError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def apply(self, parameters):
        """Post-set callback: take the new thresholds."""
        if {p.name for p in parameters} & set(_NAMES):
            self.thresholds = diagnostics_thresholds(self._values({}))

    def status(self):
        """Return this node's DiagnosticStatus now (and move the measuring window on)."""
        sample = self.sample()
        now = time.monotonic_ns()
        # A whole status period of stepping only: not the one in which the first step came.
        if sample.measured_period is None and self.last_steps > 0 and \
                sample.steps > self.last_steps:
            sample = dataclasses.replace(
                sample, measured_period=(now - self.last_ns) / 1e9 / (sample.steps
                                                                      - self.last_steps))
        self.last_ns, self.last_steps = now, sample.steps
        if self.faults is not None:
            counts = dict(self.faults())
            grown = new_faults(self.last_counts, counts)
            self.last_counts = counts
            if grown:
                self.last_fault = f'{grown} at step {sample.steps}'
                sample = dataclasses.replace(sample, new_faults=grown)
        if not sample.last_fault and self.last_fault:
            sample = dataclasses.replace(sample, last_fault=self.last_fault)
        level, message, values = health_status(sample, self.thresholds)
        return DiagnosticStatus(level=_LEVELS[level], name=self.name, message=message,
                                hardware_id=self.hardware_id,
                                values=[KeyValue(key=k, value=v) for k, v in values])

    def publish(self):
        """Timer: publish one DiagnosticArray with this node's status."""
        msg = DiagnosticArray(status=[self.status()])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)
