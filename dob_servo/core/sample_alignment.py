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
The controller side's sample alignment: which joint state is answered, with which set-point.

Stamps are integer nanoseconds on the loop's grid (step ``sample_time_ns``).

Lockstep (``newest_only=False``) answers every joint state, in order. With
``wait_for_reference`` a joint state waits for the set-point of its own stamp;
when the next joint state comes first, the waiting one is answered with the
last set-point received. Without it, each is answered at once with the last
set-point received.

Realtime (``newest_only=True``) answers the newest joint state and never
waits. The samples between the last answered stamp and the new one were
skipped: (gap in periods) - 1 of them, counted in ``skipped_joint_states``. The
set-point is the one stamped like the joint state, else the newest stamped
before it (counted in ``late_reference`` once any came), else the last one used; the
set-points due by the answered stamp are dropped. Before the first answered
sample the controller is settled at its y; before a later one it steps through
the skipped samples (:meth:`SampleAlignment.catch_up`).
"""

from dataclasses import dataclass
from typing import Dict, List, MutableMapping, Optional, Protocol, Tuple

__all__ = ['AlignedSample', 'MAX_CATCH_UP_STEPS', 'MAX_WAITING_REFERENCES',
           'SampleAlignment']

#: Realtime: the most skipped samples the controller steps through before it
#: answers the next one (11 us a step on the quiet 2-CPU host: 0.5 s of samples
#: in 5.5 ms); a longer stall is stepped through its last ones only.
MAX_CATCH_UP_STEPS = 500

#: The most set-points kept waiting for the joint state of their stamp (the oldest go first).
MAX_WAITING_REFERENCES = 1000


@dataclass(frozen=True)
class AlignedSample:
    """
    One joint state to answer, paired with its set-point.

    Attributes
    ----------
    ns : int
        Stamp of the joint state (ns).
    y : float
        Measured position (rad).
    r : float
        Set-point chosen for it (rad).
    applied : float or None
        The input the plant applied over the last step (V), None if unknown.
    skipped : int
        Realtime: samples skipped since the last answered one (0 in lockstep).
    y_last : float or None
        Realtime: y of the last answered sample (rad), None before the first.
    starts_run : bool
        Realtime: the first answered sample (the controller is settled at `y`).

    """

    ns: int
    y: float
    r: float
    applied: Optional[float]
    skipped: int = 0
    y_last: Optional[float] = None
    starts_run: bool = False


class _CatchUpController(Protocol):
    """What :meth:`SampleAlignment.catch_up` needs of ``ServoController``."""

    def settle_at(self, y: float) -> None:
        """Start as if the servo had rested at `y` (rad)."""

    def step_skipped(self, skipped: int, r: float, y_last: float, y: float,
                     u_applied: Optional[float] = None,
                     max_steps: Optional[int] = None) -> str:
        """Step once for each skipped sample; return the first supervisor trip."""


class SampleAlignment:
    """
    Pair joint states with set-points by stamp and count the samples skipped.

    Parameters
    ----------
    sample_time_ns : int
        Step of the loop's stamps (ns).
    newest_only : bool
        Realtime: answer the newest joint state, skip and count the others.
    wait_for_reference : bool
        Lockstep: a joint state waits for the set-point of its stamp.
    counts : mapping of str to int, optional
        Where ``skipped_joint_states`` and ``late_reference`` are counted
        (e.g. the node's fault counters); a new dict by default.
    max_catch_up_steps : int
        The most skipped samples :meth:`catch_up` steps through.
    reference : float
        The set-point (rad) before the first one received, held without a
        reference node (``late_reference`` counts only once one came).

    Attributes
    ----------
    reference : float
        The last set-point received (lockstep) or used (realtime) (rad).
    counts : mapping of str to int

    """

    def __init__(self, sample_time_ns: int, newest_only: bool, wait_for_reference: bool = True,
                 counts: Optional[MutableMapping[str, int]] = None,
                 max_catch_up_steps: int = MAX_CATCH_UP_STEPS, reference: float = 0.0) -> None:
        self.sample_time_ns = int(sample_time_ns)
        self.newest_only = newest_only
        self.wait_for_reference = wait_for_reference
        self.counts: MutableMapping[str, int] = {} if counts is None else counts
        for key in ('skipped_joint_states', 'late_reference'):
            self.counts.setdefault(key, 0)
        self.max_catch_up_steps = max_catch_up_steps
        self.reference = reference
        self._references: Dict[int, float] = {}
        # A set-point came: from now on a joint state without its own is late_reference.
        self._referenced = False
        # Lockstep: (ns, y, applied) of the joint state waiting for its set-point.
        self._waiting: Optional[Tuple[int, float, Optional[float]]] = None
        # Realtime: the stamp (ns) and y (rad) of the last answered joint state.
        self._answered_ns: Optional[int] = None
        self._answered_y: Optional[float] = None

    def store_reference(self, ns: int, r: float) -> None:
        """Keep set-point `r` (rad) stamped `ns` until its joint state comes."""
        self._referenced = True
        self._references[ns] = r
        if len(self._references) > MAX_WAITING_REFERENCES:
            self._references.pop(next(iter(self._references)))

    def reference_arrived(self, ns: int, r: float) -> Optional[AlignedSample]:
        """
        Take set-point `r` (rad) stamped `ns`; it becomes the last one received.

        Returns
        -------
        AlignedSample or None
            The joint state that waited for this stamp, now to be answered.

        """
        self.reference = r
        waiting = self._waiting
        if waiting is not None and waiting[0] == ns:
            self._waiting = None
            return AlignedSample(ns, waiting[1], r, waiting[2])
        self.store_reference(ns, r)
        return None

    def rejected(self, ns: int) -> None:
        """
        Note a joint state stamped `ns` that was not usable (answered with the held command).

        Realtime counts the samples skipped before it, and its stamp becomes the last answered.
        """
        if self.newest_only:
            self._count_skipped(ns)

    def accepted(self, ns: int, y: float, applied: Optional[float]) -> List[AlignedSample]:
        """
        Take the joint state stamped `ns` with position `y` (rad) and applied input (V).

        Returns
        -------
        list of AlignedSample
            The joint states to answer now, oldest first: none (it waits for
            its set-point), the one that waited before it, or this one.

        """
        if self.newest_only:
            skipped = self._count_skipped(ns)
            y_last, self._answered_y = self._answered_y, y
            return [AlignedSample(ns, y, self._reference_for(ns), applied, skipped, y_last,
                                  starts_run=y_last is None)]
        if not self.wait_for_reference:
            return [AlignedSample(ns, y, self.reference, applied)]
        if ns in self._references:
            return [AlignedSample(ns, y, self._references.pop(ns), applied)]
        answered = []
        if self._waiting is not None:
            # The set-point of the waiting joint state never came: the last one received.
            old_ns, old_y, old_applied = self._waiting
            answered.append(AlignedSample(old_ns, old_y, self.reference, old_applied))
        self._waiting = (ns, y, applied)
        return answered

    def catch_up(self, controller: _CatchUpController, sample: AlignedSample) -> str:
        """
        Bring `controller` to the sample just before `sample` (realtime).

        At the first answered sample it is settled at its y (a servo that
        starts away from 0, e.g. a restarted controller); after a gap it steps
        once for each skipped sample, up to ``max_catch_up_steps`` (a longer
        stall: its last ones; ``ServoController.step_skipped``).

        Returns
        -------
        str
            The first supervisor trip among the steps ('' if none).

        """
        if sample.starts_run:
            controller.settle_at(sample.y)
        elif sample.skipped and sample.y_last is not None:
            return controller.step_skipped(sample.skipped, sample.r, sample.y_last, sample.y,
                                           sample.applied, max_steps=self.max_catch_up_steps)
        return ''

    def _count_skipped(self, ns: int) -> int:
        """Count and return the samples between the last answered stamp and `ns`."""
        skipped = 0
        if self._answered_ns is not None and ns > self._answered_ns:
            # Rounded: hardware stamps jitter around the grid.
            step = self.sample_time_ns
            skipped = max(0, (ns - self._answered_ns + step // 2) // step - 1)
            self.counts['skipped_joint_states'] += skipped
        self._answered_ns = ns
        return skipped

    def _reference_for(self, ns: int) -> float:
        """Return the set-point for stamp `ns` and drop the set-points due by it."""
        references = self._references
        if ns not in references and self._referenced:
            self.counts['late_reference'] += 1
        due = [stamp for stamp in references if stamp <= ns]
        if due:
            self.reference = references[max(due)]
            for stamp in due:
                del references[stamp]
        return self.reference
