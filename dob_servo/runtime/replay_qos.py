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
rclpy QoS profiles from recorded offers, adapted as rosbag2 does.

The offers are rosbag2's version-9 profile dicts (``dob_servo.bag.offered_qos``):
policy names (``reliable``, ``transient_local``...) or, before version 9, the
policy integers; durations as ``{sec, nsec}``.
"""

from typing import Any, Mapping, Sequence

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)

__all__ = ['offer_for_recorded', 'request_for_offers']

#: Seconds from which a recorded duration means "no limit": rmw's infinite
#: (2**63 - 1 ns, ``sec`` 9223372036) and the 32-bit ``sec`` maximum.
_INFINITE_SEC = 0x7FFFFFFF


def _to_ns(duration: Any) -> int | None:
    if not isinstance(duration, dict):
        return None
    sec, nsec = int(duration.get('sec', 0)), int(duration.get('nsec', 0))
    if sec >= _INFINITE_SEC:
        return None
    return sec * 1_000_000_000 + nsec


def _enum(enum_type: Any, value: Any, default: Any) -> Any:
    if isinstance(value, int):
        try:
            return enum_type(value)
        except ValueError:
            return default
    try:
        return enum_type[str(value).upper()]
    except KeyError:
        return default


def request_for_offers(offers: Sequence[Mapping[str, Any]], depth: int) -> QoSProfile:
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
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    if offers:
        if not all(p.get('reliability') in ('reliable', 1) for p in offers):
            reliability = ReliabilityPolicy.BEST_EFFORT
        if all(p.get('durability') in ('transient_local', 1) for p in offers):
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


def offer_for_recorded(offers: Sequence[Mapping[str, Any]], depth: int) -> QoSProfile:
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
