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
Topic names, message types and field layouts shared by the nodes, the bags and the report.

This module imports no rclpy, so offline code (bag reading, report) can use
it. The contract is fixed in ``docs/DESIGN.md``.
"""

from collections.abc import Iterable

__all__ = ['CLOCK', 'CLOCK_TYPE', 'COMMAND', 'CONTROLLER_STATE', 'CONTROLLER_STATE_FIELDS',
           'DISTURBANCE', 'JOINT_STATE_TYPE', 'JOINT_STATES', 'MULTI_ARRAY_TYPE', 'PLANT_STATE',
           'PLANT_STATE_FIELDS', 'PLANT_STATS', 'REFERENCE', 'relative', 'RENAMED_FIELDS',
           'SERVO_TOPICS', 'servo_namespace']

#: Labels of the ``std_msgs/Float64MultiArray`` on ``/servo/controller_state``:
#: ``p``, ``i``, ``d_term`` the PID terms (V), ``dob_enabled`` 1 when the DOB compensated
#: the step, ``supervisor_fault`` the supervisor's latched fault (0 none, 1 DOB switched
#: off, 2 command held at 0 V).
#: New fields go at the end; readers map older, shorter layouts by their labels.
CONTROLLER_STATE_FIELDS = (
    't', 'r', 'y', 'error', 'u_r', 'p', 'i', 'd_term', 'delta', 'u', 'dob_enabled',
    'saturated', 'supervisor_fault')

#: Labels of the ``std_msgs/Float64MultiArray`` on ``/servo/plant_state``: ``u`` is the
#: command applied over the step (held, late or watchdog-zeroed included),
#: ``disturbance`` the input disturbance d applied (V), ``u_plus_d`` their sum,
#: ``command_t`` the stamp (s) of the command u came from (NaN: no command, the
#: plant applied 0).
#: New fields go at the end; readers map older, shorter layouts by their labels.
PLANT_STATE_FIELDS = ('t', 'y_true', 'y_measured', 'velocity', 'u', 'disturbance',
                      'u_plus_d', 'command_t')

#: The names below are those of a run in the root namespace, as its bag holds them. The
#: nodes use them as relative names (:func:`relative`), so ``-r __ns:=/axis1`` moves
#: every one of them to ``/axis1/...``; ``/clock`` stays absolute, as ROS's time source
#: reads it (a namespaced lockstep run remaps it: ``-r /clock:=/axis1/clock``).
JOINT_STATES = '/joint_states'
COMMAND = '/servo/command'
DISTURBANCE = '/servo/disturbance'
REFERENCE = '/servo/reference'
CONTROLLER_STATE = '/servo/controller_state'
PLANT_STATE = '/servo/plant_state'
CLOCK = '/clock'
#: The realtime plant's self-check and run statistics (JSON, latched; not a servo
#: topic: the recorder stores them as the bag's ``dob_servo.plant_stats`` record).
PLANT_STATS = '/servo/plant_stats'

#: Field names older bags carry, ``{topic: {recorded name: current name}}``: both
#: states once labelled a field ``d`` (the derivative term, the disturbance).
RENAMED_FIELDS = {CONTROLLER_STATE: {'d': 'd_term'}, PLANT_STATE: {'d': 'disturbance'}}

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY_TYPE = 'std_msgs/msg/Float64MultiArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'

#: Every topic of a running experiment with its message type, ``{topic: type}``.
SERVO_TOPICS = {
    CLOCK: CLOCK_TYPE,
    JOINT_STATES: JOINT_STATE_TYPE,
    COMMAND: JOINT_STATE_TYPE,
    DISTURBANCE: JOINT_STATE_TYPE,
    REFERENCE: JOINT_STATE_TYPE,
    CONTROLLER_STATE: MULTI_ARRAY_TYPE,
    PLANT_STATE: MULTI_ARRAY_TYPE,
}


def relative(topic: str) -> str:
    """
    Return the name a node gives `topic`: relative, so that its namespace moves it.

    ``'/servo/command'`` -> ``'servo/command'``; :data:`CLOCK` stays ``'/clock'``,
    the name ROS's time source reads (a remap moves it).
    """
    return topic if topic == CLOCK else topic.lstrip('/')


def servo_namespace(names: Iterable[str]) -> str:
    """
    Return the namespace of a run's topics among `names` (``''`` for the root).

    The namespace is the prefix of the one ``.../servo/controller_state``,
    ``.../servo/plant_state`` or ``.../joint_states`` found, e.g. ``'/axis1'``.
    Raises ValueError when the names hold the topics of runs in several namespaces.
    """
    found = set()
    for name in names:
        for topic in (CONTROLLER_STATE, PLANT_STATE, JOINT_STATES):
            if name.endswith(topic):
                found.add(name[:-len(topic)])
    if len(found) > 1:
        raise ValueError('the topics of runs in several namespaces: '
                         + ', '.join(sorted(ns or '/' for ns in found)))
    return found.pop() if found else ''
