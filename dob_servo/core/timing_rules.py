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
What a host allows a realtime run, and whether a run's timing leaves its numbers trustworthy.

No ROS here: the plant's start-up self-check (``dob_servo.runtime.host_probe``)
measures, this module turns the measurements into statistics and plain words,
and the report applies the same rule to the statistics a bag holds.

Rules
-----
The period cannot be met (the plant warns once) when the timer floor's period
error p99, or the median round trip to the controller, is at least the period.
A realtime run's numbers are untrustworthy (the report flags it) when more than
:data:`MISSED_PERCENT_LIMIT` % of its periods were missed, or when its command
age p99 exceeds the delay its design tolerates: :data:`COMMANDED_DOB_TOLERATED_AGE`
period for the paper's commanded DOB (its sampled loop with the real plant has
spectral radius 0.99883 at one step of delay, 1.0154 at two: ``docs/DELAY.md``),
:data:`TOLERATED_AGE` periods otherwise (issue 11's realtime target).

A stall (an interval in which a process of the loop did not run, or the loop
delivered nothing) is the host's only when a witness saw it: some witness
(``bench/stall_probe.py``, one SCHED_FIFO process pinned to each CPU, waking
every 1 ms) has gaps covering at least :data:`WITNESSED_SHARE` of the stall's
span (:func:`host_stall`). A stall no witness saw is the loop's own.
"""

import math
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ['COMMANDED_DOB_TOLERATED_AGE', 'host_stall', 'MISSED_PERCENT_LIMIT',
           'period_problems', 'round_trip_statistics', 'timer_floor_statistics',
           'timing_verdict', 'tolerated_command_age', 'TOLERATED_AGE', 'witness_saw',
           'WITNESSED_SHARE']

#: A run that missed more than this share of its periods (%) is flagged.
MISSED_PERCENT_LIMIT = 1.0
#: Command age (periods) the paper's commanded DOB survives: it diverges from 2.
COMMANDED_DOB_TOLERATED_AGE = 1
#: Command age (periods) tolerated by the other designs (PID, applied-input DOB).
TOLERATED_AGE = 3
#: Share of a stall's span that one witness's gaps must cover for it to have seen the stall.
WITNESSED_SHARE = 0.5


def timer_floor_statistics(periods_ns: Sequence[int], dt_ns: int) -> dict[str, Any]:
    """
    Return the statistics of a bare absolute-deadline loop.

    Parameters
    ----------
    periods_ns : array_like of int
        Intervals between successive wake-ups (ns).
    dt_ns : int
        The period (ns).

    Returns
    -------
    dict
        ``period_error_p50_ms``, ``period_error_p99_ms``, ``period_error_max_ms``
        (|period - dt|, ms), ``missed_periods`` = sum(max(round(period / dt) - 1, 0))
        and ``missed_percent`` (of the intervals), ``periods``.

    """
    periods = np.asarray(periods_ns, dtype=np.int64)
    error = np.abs(periods - dt_ns) / 1e6
    missed = int(np.maximum(np.rint(periods / dt_ns) - 1, 0).sum())
    return {'periods': int(periods.size),
            'period_error_p50_ms': float(np.percentile(error, 50)),
            'period_error_p99_ms': float(np.percentile(error, 99)),
            'period_error_max_ms': float(error.max()),
            'missed_periods': missed, 'missed_percent': 100.0 * missed / periods.size}


def witness_saw(gaps: Sequence[Sequence[float]], start_ns: float, end_ns: float) -> bool:
    """
    Return whether one witness saw the stall `start_ns`..`end_ns` (CLOCK_MONOTONIC ns).

    Parameters
    ----------
    gaps : sequence of (end_ns, length_ms)
        The witness's gaps (intervals it did not run), as ``stall_probe`` prints them.
    start_ns, end_ns : float
        The stall's span (ns).

    Returns
    -------
    bool
        True when its gaps cover at least :data:`WITNESSED_SHARE` of the span
        (never for an empty span).

    """
    covered = 0.0
    for gap_end, length_ms in gaps:
        gap_start = gap_end - length_ms * 1e6
        covered += max(0.0, min(gap_end, end_ns) - max(gap_start, start_ns))
    return end_ns > start_ns and covered >= WITNESSED_SHARE * (end_ns - start_ns)


def host_stall(witness_gaps: Mapping[Any, Sequence[Sequence[float]]], start_ns: float,
               end_ns: float) -> bool:
    """
    Return whether the stall `start_ns`..`end_ns` (monotonic ns) is the host's.

    Parameters
    ----------
    witness_gaps : mapping
        ``{cpu: gaps}`` of every witness of the run (see :func:`witness_saw`).
    start_ns, end_ns : float
        The stall's span (ns).

    Returns
    -------
    bool
        True when some witness saw it (:func:`witness_saw`); no witness, no host stall.

    """
    return any(witness_saw(gaps, start_ns, end_ns) for gaps in witness_gaps.values())


def round_trip_statistics(round_trips_ns: Sequence[int]) -> dict[str, Any]:
    """
    Return p50, p99 and max (ms) of round trips (ns) and their number (``pairs``).

    An empty sequence gives ``pairs`` 0 and no percentiles.
    """
    trips = np.asarray(round_trips_ns, dtype=np.int64) / 1e6
    stats: dict[str, Any] = {'pairs': int(trips.size)}
    if trips.size:
        stats.update(round_trip_p50_ms=float(np.percentile(trips, 50)),
                     round_trip_p99_ms=float(np.percentile(trips, 99)),
                     round_trip_max_ms=float(trips.max()))
    return stats


def period_problems(timer_floor: Mapping[str, Any], round_trip: Mapping[str, Any],
                    dt_ns: int) -> list[str]:
    """
    Return why the period cannot be met, as plain sentences (empty: it can).

    Parameters
    ----------
    timer_floor : dict
        :func:`timer_floor_statistics` of the start-up burst.
    round_trip : dict
        :func:`round_trip_statistics` of the first joint state -> command pairs.
    dt_ns : int
        The period (ns).

    """
    period_ms = dt_ns / 1e6
    problems = []
    p99 = timer_floor.get('period_error_p99_ms')
    if p99 is not None and p99 >= period_ms:
        problems.append(
            f"the timer floor's period error p99 {p99:.2f} ms (over "
            f"{timer_floor['periods']} periods) is not below the {period_ms:.2f} ms period: "
            'this host misses more than 1 % of its deadlines even without ROS')
    trip = round_trip.get('round_trip_p50_ms')
    if trip is not None and trip >= period_ms:
        old = math.ceil(trip / period_ms)
        problems.append(
            f"round trip to the controller {trip:.2f} ms (median of {round_trip['pairs']}) is "
            f'longer than the {period_ms:.2f} ms period: commands will be at least {old} '
            'periods old; ' + ('the applied-input DOB tolerates this, the commanded one does not'
                               if old <= TOLERATED_AGE else
                               f'more than any design tolerates (applied-input DOB '
                               f'{TOLERATED_AGE}, commanded {COMMANDED_DOB_TOLERATED_AGE})'))
    elif round_trip.get('pairs', 0) == 0:
        problems.append('no command answered a joint state during the self-check, so the '
                        'round trip to the controller is unknown')
    return problems


def tolerated_command_age(dob_enabled: bool, dob_input: str) -> int:
    """Return the command age p99 (periods) a design tolerates (see the module's rules)."""
    if dob_enabled and dob_input == 'commanded':
        return COMMANDED_DOB_TOLERATED_AGE
    return TOLERATED_AGE


def timing_verdict(stats: Mapping[str, Any], dob_enabled: bool, dob_input: str) -> list[str]:
    """
    Return the reasons (plain sentences) why a realtime run's numbers are untrustworthy.

    Parameters
    ----------
    stats : dict
        The plant's run statistics (``missed_percent``, ``command_age_p99_periods``).
    dob_enabled : bool
        Whether the run's DOB compensated.
    dob_input : str
        The DOB's input structure, ``commanded`` or ``applied``.

    Returns
    -------
    list of str
        Empty when the run's timing leaves its numbers trustworthy.

    """
    reasons = []
    missed = stats.get('missed_percent')
    if missed is not None and missed > MISSED_PERCENT_LIMIT:
        reasons.append(f'{missed:.2f} % of the periods missed (limit {MISSED_PERCENT_LIMIT:g} %)')
    age = stats.get('command_age_p99_periods')
    tolerated = tolerated_command_age(dob_enabled, dob_input)
    design = f'{dob_input} DOB' if dob_enabled else 'PID'
    if age is not None and age > tolerated:
        reasons.append(f'command age p99 {age:g} periods, above the {tolerated} the {design} '
                       'design tolerates')
    if stats.get('command_age_p99_periods') is None and stats.get('steps', 0):
        reasons.append('no command reached the plant')
    return reasons
