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

__all__ = ['joint_entry', 'REJECTION_KINDS', 'saturate']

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
    Return the entry of `joint` in a one-joint message, or why it is rejected.

    A message of this package names exactly one joint, and each of its arrays
    has one entry for it (or none: an empty array).

    Parameters
    ----------
    names : sequence of str
        The message's joint names.
    values : sequence of float
        One of its ``position``, ``velocity``, ``effort`` arrays.
    field : str
        That array's name (for the reason).
    joint : str
        The one joint of the node.
    limit : float, optional
        Plausibility bound of ``|value|`` (the field's unit); beyond it the value is
        ``implausible``.

    Returns
    -------
    tuple
        ``(value, '', '')``, or ``(None, kind, reason)`` with `kind` one of
        :data:`REJECTION_KINDS` and `reason` naming the values.

    """
    count = len(values)
    if count == 0:
        return None, 'empty', f'{field} is empty'
    if joint not in names:
        return None, 'wrong_joint', f'joint {joint!r} not in {list(names)} ({count} {field})'
    if count != 1 or len(names) != 1:
        return None, 'wrong_length', (f'{count} {field} entries for joints {list(names)}; '
                                      f'this node has one joint, {joint!r}')
    value = float(values[0])
    if not math.isfinite(value):
        return None, 'non_finite', f'non-finite {field} {value!r} for joint {joint!r}'
    if abs(value) > limit:
        return None, 'implausible', (f'{field} {value!r} for joint {joint!r} beyond the '
                                     f'plausible bound {limit:g}')
    return value, '', ''
