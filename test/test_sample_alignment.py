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
Tests of dob_servo.core.sample_alignment: pairing by stamp, skipping and counting, catch-up.

Stamps are on a 1 ms grid (k * 1e6 ns). The expected values are counted by
hand from the definitions: a gap of g periods between two answered stamps
skips g - 1 samples; a set-point is the one of the joint state's stamp, else
the newest stamped before it, else the last one used.
"""

import math

from dob_servo.core.controller import ServoController
from dob_servo.core.sample_alignment import (AlignedSample, MAX_CATCH_UP_STEPS,
                                             MAX_WAITING_REFERENCES, SampleAlignment)
import pytest

DT_NS = 1_000_000


def stamp(k):
    """Return the time stamp of step k, in ns."""
    return k * DT_NS


class RecordingController:
    """Stands in for ServoController: records the catch-up calls (the only ones catch_up makes)."""

    def __init__(self):
        self.calls = []

    def settle_at(self, y):
        self.calls.append(('settle_at', y))

    def step_skipped(self, skipped, r, y_last, y, u_applied=None, max_steps=None):
        self.calls.append(('step_skipped', skipped, r, y_last, y, u_applied, max_steps))
        return 'trip' if skipped > 100 else ''


# -- realtime: skipping and counting -----------------------------------------------------------
def test_realtime_counts_each_gap_minus_one():
    """Steps 0, 1, 2, 5, 6, 10: gaps 1, 1, 3, 1, 4 periods skip 0, 0, 2, 0, 3 samples (5)."""
    alignment = SampleAlignment(DT_NS, newest_only=True)
    skipped = [alignment.accepted(stamp(k), 0.0, None)[0].skipped for k in (0, 1, 2, 5, 6, 10)]
    assert skipped == [0, 0, 0, 2, 0, 3], f'skipped per answered sample: {skipped}'
    assert alignment.counts['skipped_joint_states'] == 5, f'counted {alignment.counts}'


def test_realtime_gap_off_the_grid_rounds_to_the_nearest_period():
    """Jittered hardware stamps: gaps of 0.8, 1.3, 2.2, 2.5 periods skip 0, 0, 1, 2 samples."""
    for periods, expected in ((0.8, 0), (1.3, 0), (2.2, 1), (2.5, 2)):
        alignment = SampleAlignment(DT_NS, newest_only=True)
        alignment.accepted(0, 0.0, None)
        sample = alignment.accepted(round(periods * DT_NS), 0.0, None)[0]
        assert sample.skipped == expected, \
            f'{sample.skipped} skipped for a {periods}-period gap, expected {expected}'
    assert alignment.counts['skipped_joint_states'] == 2, f'counted {alignment.counts}'


def test_realtime_stamp_back_in_time_skips_nothing_and_restarts_the_count():
    """A new run (stamp 3 after 100): 0 skipped; then 3 -> 6 skips 2 (not 100 -> 6)."""
    alignment = SampleAlignment(DT_NS, newest_only=True)
    for k in (99, 100, 3, 6):
        last = alignment.accepted(stamp(k), 0.0, None)[0]
    assert last.skipped == 2, f'{last.skipped} skipped from step 3 to 6'
    assert alignment.counts['skipped_joint_states'] == 2, f'counted {alignment.counts}'


def test_realtime_rejected_sample_is_not_skipped_but_gives_no_y():
    """Steps 0, 1 (rejected), 2: none skipped; the bridge starts from the y of step 0."""
    alignment = SampleAlignment(DT_NS, newest_only=True)
    alignment.accepted(stamp(0), 0.25, None)
    alignment.rejected(stamp(1))
    sample = alignment.accepted(stamp(2), 0.75, 1.0)[0]
    assert (sample.skipped, sample.y_last, sample.starts_run) == (0, 0.25, False), \
        f'after a rejected sample: {sample}'


def test_realtime_first_sample_starts_the_run_then_bridges_from_the_last_y():
    alignment = SampleAlignment(DT_NS, newest_only=True)
    first = alignment.accepted(stamp(7), 0.5, None)[0]
    second = alignment.accepted(stamp(10), 0.8, 2.0)[0]
    assert first.starts_run and first.y_last is None, f'first answered sample: {first}'
    assert (second.starts_run, second.skipped, second.y_last) == (False, 2, 0.5), \
        f'second answered sample: {second}'


# -- realtime: the set-point ---------------------------------------------------------------
def test_realtime_reference_by_stamp_else_newest_before_else_last_used():
    """
    Set-points stamped 1, 2, 3, 5 (r = 10 k). Joint state 3: r(3), 1 and 2 dropped.

    Joint state 4: none due is left, so r(3) again (late). Joint state 6: r(5)
    (late). Joint state 7: r(5) (late). So 3 late of 4.
    """
    alignment = SampleAlignment(DT_NS, newest_only=True)
    for k in (1, 2, 3, 5):
        alignment.store_reference(stamp(k), 10.0 * k)
    chosen = [alignment.accepted(stamp(k), 0.0, None)[0].r for k in (3, 4, 6, 7)]
    assert chosen == [30.0, 30.0, 50.0, 50.0], f'set-points chosen: {chosen}'
    assert alignment.counts['late_reference'] == 3, f'counted {alignment.counts}'


def test_realtime_drops_the_set_points_due_and_keeps_the_early_ones():
    """Set-points 1..5 before joint state 3: 4 and 5 stay, so joint state 5 is on time."""
    alignment = SampleAlignment(DT_NS, newest_only=True)
    for k in range(1, 6):
        alignment.store_reference(stamp(k), float(k))
    alignment.accepted(stamp(3), 0.0, None)
    r5 = alignment.accepted(stamp(5), 0.0, None)[0].r
    assert r5 == 5.0 and alignment.counts['late_reference'] == 0, \
        f'r at 5: {r5}, counts {alignment.counts}'


def test_waiting_set_points_are_bounded_oldest_first():
    """MAX_WAITING_REFERENCES + 1 stored: the first one is gone, the second is kept."""
    alignment = SampleAlignment(DT_NS, newest_only=True)
    for k in range(MAX_WAITING_REFERENCES + 1):
        alignment.store_reference(stamp(k), float(k))
    first = alignment.accepted(stamp(0), 0.0, None)[0]
    assert first.r == 0.0 and alignment.counts['late_reference'] == 1, \
        f'set-point 0 should be gone (last used 0.0, late): {first}, {alignment.counts}'
    second = alignment.accepted(stamp(1), 0.0, None)[0]
    assert second.r == 1.0 and alignment.counts['late_reference'] == 1, \
        f'set-point 1 should be kept: {second}, {alignment.counts}'


# -- lockstep: pairing ---------------------------------------------------------------------
def test_lockstep_joint_state_waits_for_its_set_point():
    alignment = SampleAlignment(DT_NS, newest_only=False)
    assert alignment.accepted(stamp(4), 0.1, 0.5) == [], 'answered before its set-point came'
    paired = alignment.reference_arrived(stamp(4), 2.0)
    assert paired == AlignedSample(stamp(4), 0.1, 2.0, 0.5), f'paired: {paired}'


def test_lockstep_set_point_first_is_kept_for_its_joint_state():
    alignment = SampleAlignment(DT_NS, newest_only=False)
    assert alignment.reference_arrived(stamp(4), 2.0) is None, 'nothing waited for it'
    assert alignment.reference_arrived(stamp(5), 3.0) is None, 'nothing waited for it'
    answered = alignment.accepted(stamp(4), 0.1, None)
    assert [s.r for s in answered] == [2.0], f'joint state 4 answered with {answered}'


def test_lockstep_missing_set_point_answers_with_the_last_received():
    """No set-point 4: joint state 4 is answered when 5 comes, with r(3); 5 waits for r(5)."""
    alignment = SampleAlignment(DT_NS, newest_only=False)
    alignment.reference_arrived(stamp(3), 3.0)
    alignment.accepted(stamp(3), 0.0, None)
    assert alignment.accepted(stamp(4), 0.4, 1.0) == [], 'joint state 4 did not wait'
    answered = alignment.accepted(stamp(5), 0.5, 1.5)
    assert answered == [AlignedSample(stamp(4), 0.4, 3.0, 1.0)], f'answered: {answered}'
    assert alignment.reference_arrived(stamp(5), 5.0) == AlignedSample(stamp(5), 0.5, 5.0, 1.5), \
        'joint state 5 not paired with its own set-point'
    assert alignment.counts == {'skipped_joint_states': 0, 'late_reference': 0}, \
        f'lockstep counted {alignment.counts}'


def test_lockstep_without_waiting_answers_at_once_with_the_last_received():
    alignment = SampleAlignment(DT_NS, newest_only=False, wait_for_reference=False)
    first = alignment.accepted(stamp(0), 0.0, None)
    alignment.reference_arrived(stamp(9), 9.0)
    second = alignment.accepted(stamp(1), 0.0, None)
    assert [s.r for s in first + second] == [0.0, 9.0], f'answered: {first + second}'


def test_counts_go_into_the_given_mapping():
    faults = {'bad_joint_state': 0}
    alignment = SampleAlignment(DT_NS, newest_only=True, counts=faults)
    alignment.accepted(stamp(0), 0.0, None)
    alignment.accepted(stamp(4), 0.0, None)
    # No set-point ever came: none is late (the held reference, no reference node).
    assert faults == {'bad_joint_state': 0, 'skipped_joint_states': 3, 'late_reference': 0}, \
        f'counted into {faults}'


# -- catch-up ------------------------------------------------------------------------------
def test_catch_up_settles_first_then_steps_the_skipped_with_the_bound():
    alignment = SampleAlignment(DT_NS, newest_only=True)
    controller = RecordingController()
    trips = [alignment.catch_up(controller, alignment.accepted(stamp(k), 0.1 * k, 2.0)[0])
             for k in (5, 6, 10, 1000)]
    assert controller.calls == [
        ('settle_at', 0.1 * 5),
        ('step_skipped', 3, 0.0, 0.1 * 6, 0.1 * 10, 2.0, MAX_CATCH_UP_STEPS),
        ('step_skipped', 989, 0.0, 0.1 * 10, 0.1 * 1000, 2.0, MAX_CATCH_UP_STEPS)], \
        f'calls: {controller.calls}'
    assert trips == ['', '', '', 'trip'], f'trips returned: {trips}'
    assert MAX_CATCH_UP_STEPS == 500, f'MAX_CATCH_UP_STEPS is {MAX_CATCH_UP_STEPS}'


def test_lockstep_catch_up_does_nothing():
    alignment = SampleAlignment(DT_NS, newest_only=False, wait_for_reference=False)
    controller = RecordingController()
    for k in (0, 7):
        alignment.catch_up(controller, alignment.accepted(stamp(k), 1.0, None)[0])
    assert controller.calls == [], f'lockstep called {controller.calls}'


@pytest.mark.parametrize('answered_steps', [(0, 1, 2, 3, 9, 10, 40, 41), (0, 5, 6, 7, 30)])
def test_realtime_loop_on_a_ramp_equals_answering_every_sample(answered_steps):
    """
    A ramp y = 2 t (rad/s), applied input 1.5 V, answered on some steps only.

    Interpolation is exact on a ramp, so the core's state after the last
    answered step equals a twin's that answered every step (1e-9), and the
    core ran one step per sample (the last stamp + 1, minus the steps before the first).
    """
    alignment = SampleAlignment(DT_NS, newest_only=True)
    core, twin = ServoController(), ServoController()
    first, last = answered_steps[0], answered_steps[-1]
    for k in range(first, last + 1):
        twin.step(0.0, 2.0 * k * 1e-3, 1.5)
    for k in answered_steps:
        sample = alignment.accepted(stamp(k), 2.0 * k * 1e-3, 1.5)[0]
        alignment.catch_up(core, sample)
        core.step(sample.r, sample.y, sample.applied)
    assert core.steps == twin.steps == last - first + 1, \
        f'{core.steps} core steps, the twin {twin.steps}'
    worst = max(abs(a - b) for a, b in zip(core.state(), twin.state()))
    assert worst < 1e-9 and not math.isnan(worst), f'states differ by {worst:.3g}'


def test_without_a_reference_node_the_reference_parameter_is_held_and_none_is_late():
    alignment = SampleAlignment(DT_NS, newest_only=True, reference=0.3)
    rs = [alignment.accepted(stamp(k), 0.0, None)[0].r for k in range(3)]
    assert rs == [0.3, 0.3, 0.3] and alignment.counts['late_reference'] == 0, \
        f'held set-points {rs}, counts {alignment.counts}'
    alignment.store_reference(stamp(3), 1.0)
    alignment.accepted(stamp(3), 0.0, None)
    r = alignment.accepted(stamp(4), 0.0, None)[0].r
    assert r == 1.0 and alignment.counts['late_reference'] == 1, \
        f'after a set-point came, the next without its own is late: r={r}, {alignment.counts}'
