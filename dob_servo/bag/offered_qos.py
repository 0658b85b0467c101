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
QoS profiles in rosbag2's version-9 form: from rclpy profiles, to and from YAML.

A profile is a dict with the keys rosbag2 (Jazzy) writes: ``history``,
``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
``liveliness``, ``liveliness_lease_duration`` (durations as ``{sec, nsec}``)
and ``avoid_ros_namespace_conventions``. Policies are named by
``rmw_qos_*_policy_to_str`` (``keep_last``, ``reliable``, ``volatile``...).
No rclpy here: the rclpy profiles built from recorded offers are in
:mod:`dob_servo.runtime.replay_qos`.
"""

from typing import Any, Iterable, Mapping

from dob_servo.bag import yamlfmt
from dob_servo.bag.errors import BagError
import yaml

__all__ = ['dump_profiles', 'INFINITE', 'load_profiles', 'profile_to_dict']

#: rmw's "infinite" duration, 2**63 - 1 ns, as rosbag2 writes it.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def _policy_name(policy: Any) -> str:
    name = getattr(policy, 'name', None)
    if name is None:
        return str(policy)
    return name.lower()


def _duration(value: Any) -> dict[str, int]:
    nanoseconds = getattr(value, 'nanoseconds', value)
    if nanoseconds is None or nanoseconds < 0:
        return dict(INFINITE)
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def profile_to_dict(qos: Any) -> dict[str, Any]:
    """
    Convert an rclpy ``QoSProfile`` to rosbag2's version-9 dict.

    Parameters
    ----------
    qos : rclpy.qos.QoSProfile
        E.g. ``TopicEndpointInfo.qos_profile`` of a publisher.

    Returns
    -------
    dict
        The profile, keys in rosbag2's order.

    """
    return {
        'history': _policy_name(qos.history),
        'depth': int(qos.depth),
        'reliability': _policy_name(qos.reliability),
        'durability': _policy_name(qos.durability),
        'deadline': _duration(qos.deadline),
        'lifespan': _duration(qos.lifespan),
        'liveliness': _policy_name(qos.liveliness),
        'liveliness_lease_duration': _duration(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def dump_profiles(profiles: Iterable[Mapping[str, Any]]) -> str:
    """
    Serialize profiles as the ``offered_qos_profiles`` MCAP channel metadata.

    Parameters
    ----------
    profiles : list of dict
        Profiles from :func:`profile_to_dict`.

    Returns
    -------
    str
        YAML text (``YAML::Dump`` of a sequence; ``[]`` when empty).

    """
    return yamlfmt.dump(list(profiles))


def load_profiles(value: Any) -> list[dict[str, Any]]:
    """
    Parse ``offered_qos_profiles`` from channel metadata or metadata.yaml.

    Parameters
    ----------
    value : str or list or None
        YAML text (MCAP channel metadata, or metadata version < 9) or the
        already parsed list (metadata.yaml version 9).

    Returns
    -------
    list of dict
        The profiles (policy values as written: names, or ints before v9).

    Raises
    ------
    BagError
        If the text is not a YAML sequence.

    """
    if value is None or value == '':
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as error:
            raise BagError(f'offered_qos_profiles is not YAML: {error}') from None
    if value is None:
        return []
    if not isinstance(value, list):
        raise BagError('offered_qos_profiles is not a sequence')
    return value
