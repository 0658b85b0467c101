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
QoS profiles in rosbag2's version-9 form, and QoS adaptation as rosbag2 does it.

A profile is a dict with the keys rosbag2 (Jazzy) writes: ``history``,
``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
``liveliness``, ``liveliness_lease_duration`` (durations as ``{sec, nsec}``)
and ``avoid_ros_namespace_conventions``. Policies are named by
``rmw_qos_*_policy_to_str`` (``keep_last``, ``reliable``, ``volatile``...).
rclpy is imported only by the functions that build rclpy objects.
"""

from typing import Any, Iterable, Mapping, Sequence

from dob_servo.bag import yamlfmt
from dob_servo.bag.errors import BagError
import yaml

__all__ = ['dump_profiles', 'INFINITE', 'load_profiles', 'offer_for_recorded', 'profile_to_dict',
           'request_for_offers']

#: rmw's "infinite" duration, 2**63 - 1 ns, as rosbag2 writes it.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}

_POLICY_KEYS = ('history', 'reliability', 'durability', 'liveliness')


def _policy_name(policy):
    name = getattr(policy, 'name', None)
    if name is None:
        return str(policy)
    return name.lower()


def _duration(value):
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


def _to_ns(duration):
    if not isinstance(duration, dict):
        return None
    sec, nsec = int(duration.get('sec', 0)), int(duration.get('nsec', 0))
    if (sec, nsec) == (INFINITE['sec'], INFINITE['nsec']) or sec >= 0x7FFFFFFF:
        return None
    return sec * 1_000_000_000 + nsec


def _enum(enum_type, value, default):
    if isinstance(value, int):
        try:
            return enum_type(value)
        except ValueError:
            return default
    try:
        return enum_type[str(value).upper()]
    except KeyError:
        return default


def request_for_offers(offers: Sequence[Mapping[str, Any]], depth: int) -> Any:
    """
    Build the subscription QoS that matches every offer, as rosbag2 does.

    Reliable only if all publishers offer reliable, transient_local only if
    all offer it (``Rosbag2QoS::adapt_request_to_offers``).

    Parameters
    ----------
    offers : list of dict
        Offered profiles of the publishers (may be empty).
    depth : int
        Keep-last depth of the subscription (messages).

    Returns
    -------
    rclpy.qos.QoSProfile
        The request.

    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if offers:
        if not all(p.get('reliability') in ('reliable', 1) for p in offers):
            reliability = ReliabilityPolicy.BEST_EFFORT
        if all(p.get('durability') in ('transient_local', 1) for p in offers):
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


def offer_for_recorded(offers: Sequence[Mapping[str, Any]], depth: int) -> Any:
    """
    Build the QoS the player offers for a topic, from the recorded offers.

    As ``Rosbag2QoS::adapt_offer_to_recorded_offers``: the recorded profile if
    all offers agree (with keep-last ``depth`` history), else the default
    (reliable, volatile).

    Parameters
    ----------
    offers : list of dict
        Recorded ``offered_qos_profiles``.
    depth : int
        Keep-last depth of the publisher (messages).

    Returns
    -------
    rclpy.qos.QoSProfile
        The offer.

    """
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    if not offers:
        return qos
    keys = ('reliability', 'durability', 'deadline', 'liveliness', 'liveliness_lease_duration')
    first = offers[0]
    if any(tuple(p.get(k) for k in keys) != tuple(first.get(k) for k in keys) for p in offers):
        return qos
    qos.reliability = _enum(ReliabilityPolicy, first.get('reliability'),
                            ReliabilityPolicy.RELIABLE)
    qos.durability = _enum(DurabilityPolicy, first.get('durability'), DurabilityPolicy.VOLATILE)
    qos.liveliness = _enum(LivelinessPolicy, first.get('liveliness'),
                           LivelinessPolicy.SYSTEM_DEFAULT)
    for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        nanoseconds = _to_ns(first.get(key))
        if nanoseconds:
            setattr(qos, key, Duration(nanoseconds=nanoseconds))
    return qos
