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
Plausibility of the loop's inputs: the amplifier's saturation and the checks of one entry.

A servo amplifier clips the command to its output range (:func:`saturate`,
``input_limit`` of the plant; the offline simulator applies the same). A value
beyond a plausibility bound, a non-finite one, or a message of the wrong shape
is not clipped but rejected (:func:`joint_entry`): the nodes count each
rejection by its kind (:data:`REJECTION_KINDS`) and do not use the value.
"""

import math
from typing import Optional, Sequence, Tuple

__all__ = ['array_entry', 'joint_entry', 'REJECTION_KINDS', 'saturate']

#: Why an entry was rejected, in the order they are checked.
REJECTION_KINDS = ('undecodable', 'empty', 'wrong_joint', 'wrong_length', 'non_finite',
                   'implausible')


def saturate(value: float, limit: float) -> float:
    """
    Clip `value` to [-limit, limit], as a servo amplifier does.

    Parameters
    ----------
    value : float
        The command (V).
    limit : float
        The amplifier's output limit (V), > 0; ``inf`` returns `value` itself.

    Returns
    -------
    float
        The applied value (V).

    """
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value


def joint_entry(names: Sequence[str], values: Sequence[float], field: str, joint: str,
                limit: float = math.inf) -> Tuple[Optional[float], str, str]:
    """
    Return the entry of `joint` in a joint message, or why it is rejected.

    A message names its joints, and each of its arrays has one entry per joint
    (or none: an empty array), as ``sensor_msgs/JointState`` does: a
    joint_state_broadcaster's message carries every joint of the robot, and
    `joint` is found by name. An empty `joint` takes the one joint of a
    message that has exactly one, whatever its name.

    Parameters
    ----------
    names : sequence of str
        The message's joint names.
    values : sequence of float
        One of its ``position``, ``velocity``, ``effort`` arrays.
    field : str
        That array's name (for the reason).
    joint : str
        The node's joint ('' : the message's only joint).
    limit : float, optional
        Plausibility bound of ``|value|`` (the field's unit); beyond it the value is
        ``implausible``.

    Returns
    -------
    tuple
        ``(value, '', '')``, or ``(None, kind, reason)`` with `kind` one of
        :data:`REJECTION_KINDS` and `reason` naming the values (a missing joint:
        the joints the message has).

    """
    count = len(values)
    if count == 0:
        return None, 'empty', f'{field} is empty'
    if joint:
        if joint not in names:
            return None, 'wrong_joint', (f'joint {joint!r} not in the message (joints: '
                                         f"{', '.join(names) or 'none'})")
        index = list(names).index(joint)
    elif len(names) != 1:
        return None, 'wrong_joint', (f'joint not set and the message has {len(names)} joints '
                                     f"({', '.join(names) or 'none'}): set joint to one")
    else:
        index = 0
    if count != len(names):
        return None, 'wrong_length', (f'{count} {field} entries for {len(names)} joints '
                                      f'{list(names)}')
    value = float(values[index])
    name = names[index]
    if not math.isfinite(value):
        return None, 'non_finite', f'non-finite {field} {value!r} for joint {name!r}'
    if abs(value) > limit:
        return None, 'implausible', (f'{field} {value!r} for joint {name!r} beyond the '
                                     f'plausible bound {limit:g}')
    return value, '', ''


def array_entry(values: Sequence[float], field: str,
                limit: float = math.inf) -> Tuple[Optional[float], str, str]:
    """
    Return the one value of a one-joint array message, or why it is rejected.

    A ros2_control forward command controller of one joint takes a
    ``std_msgs/Float64MultiArray`` with one element, the joint's command.

    Parameters
    ----------
    values : sequence of float
        The message's ``data``.
    field : str
        What the value is (for the reason).
    limit : float, optional
        Plausibility bound of ``|value|`` (the field's unit).

    Returns
    -------
    tuple
        As :func:`joint_entry`.

    """
    if len(values) == 0:
        return None, 'empty', f'{field} array is empty'
    if len(values) != 1:
        return None, 'wrong_length', f'{len(values)} {field} elements for one joint'
    value = float(values[0])
    if not math.isfinite(value):
        return None, 'non_finite', f'non-finite {field} {value!r}'
    if abs(value) > limit:
        return None, 'implausible', f'{field} {value!r} beyond the plausible bound {limit:g}'
    return value, '', ''
