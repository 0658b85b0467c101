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
Tests of dob_servo.core.controller: ControllerConfig rules and ServoController.reconfigure.

A rejected reconfiguration must leave the controller exactly as it was: a twin
that never saw the call produces bit-identical outputs afterwards. An accepted
one is bumpless by integral re-initialisation: replaying the last step under the
new settings (new gains on the last error and filtered rate, the corrected
integral, the new filters' estimate) gives the command that was applied.
"""

import copy
import dataclasses
import functools
import math

from dob_servo.core.controller import ControllerConfig, QUADRATIC_GAP_MAX, ServoController
from dob_servo.core.errors import ConfigError, DobServoError
from dob_servo.core.plant import Plant
from dob_servo.core.supervisor import Supervisor
from dob_servo.core.xferfcn import TransferFunction
from dob_servo.wire.topics import CONTROLLER_STATE_FIELDS
import numpy as np
import pytest

P_NUM = [15.985, 18.75]
P_DEN = [0.239, 10.107, 0.634, 0.00677]


def drive(controllers, steps, start=0):
    """
    Step every controller with the same (r, y): y from the paper's plant under the first one.

    Returns the outputs of each controller, a list per controller.
    """
    plant = Plant(TransferFunction(P_NUM, P_DEN), 1e-3)
    outputs = [[] for _ in controllers]
    for k in range(start, start + steps):
        t = k * 1e-3
        r, y = math.sin(2.0 * math.pi * t), plant.position()
        for out, controller in zip(outputs, controllers):
            out.append(controller.step(r, y))
        plant.step(outputs[0][-1].u + 3.0 * math.sin(2.0 * math.pi * t))
    return outputs


def test_default_config_is_the_paper_design():
    """Defaults: C(s) = 10 + 40/s + 0.2 s, Pn = 1.53/(0.0254 s^2 + s), eq. (13), 1 kHz."""
    c = ControllerConfig().validate()
    assert (c.kp, c.ki, c.kd) == (10.0, 40.0, 0.2), 'paper gains'
    assert (c.nominal_num, c.nominal_den) == ((1.53,), (0.0254, 1.0, 0.0)), 'paper Pn'
    assert (c.dob_tau, c.dob_order, c.dob_relative_degree, c.sample_time) == \
        (1e-3, 2, 2, 1e-3), 'paper Q filter and rate'
    assert c.dob_enabled and c.anti_windup == 'none' and c.derivative_on == 'error', \
        'the paper: DOB on, no anti-windup, derivative on the error'


@pytest.mark.parametrize('changes', [
    {'u_min': -12.0, 'u_max': 12.0}, {'u_max': 5.0}, {'anti_windup': 'back_calculation'},
    {'anti_windup': 'conditional_integration', 'tracking_time': 0.1},
    {'dob_method': 'zoh'}, {'dob_method': 'foh'}, {'dob_order': 3, 'dob_relative_degree': 2},
    {'dob_order': 3, 'dob_relative_degree': 3}, {'derivative_filter_time': 0.0},
    {'ki': 0.0, 'kd': 0.0}, {'dob_enabled': False}, {'sample_time': 5e-4},
])
def test_valid_configs_are_accepted(changes):
    """Legal settings validate and build a controller."""
    config = ControllerConfig().with_changes(**changes)
    for name, value in changes.items():
        assert getattr(config, name) == value, f'{name} not applied'
    ServoController(config).step(1.0, 0.0)


@pytest.mark.parametrize('changes, error, fragment', [
    ({'sample_time': 0.0}, ConfigError, 'sample_time'),
    ({'sample_time': math.nan}, ConfigError, 'sample_time'),
    ({'sample_time': 'fast'}, ConfigError, 'sample_time'),
    ({'u_min': 1.0, 'u_max': -1.0}, ConfigError, 'u_min must be < u_max'),
    ({'u_max': None}, ConfigError, 'u_max'),
    ({'anti_windup': 'clamp'}, ConfigError, 'anti-windup'),
    ({'derivative_on': 'y'}, ConfigError, 'derivative_on'),
    ({'dob_method': 'euler'}, ConfigError, 'dob.method'),
    ({'tracking_time': -0.1}, ConfigError, 'tracking_time'),
    ({'tracking_time': 'auto'}, ConfigError, 'tracking_time'),
    ({'dob_tau': 0.0}, ConfigError, 'tau'),
    ({'dob_tau': math.inf}, ConfigError, 'tau'),
    ({'dob_order': 0}, ConfigError, 'order'),
    ({'dob_order': math.nan}, ConfigError, 'dob_order'),
    ({'dob_order': 'two'}, ConfigError, 'dob_order'),
    ({'dob_order': 3, 'dob_relative_degree': 4}, ConfigError, 'relative degree'),
    ({'dob_relative_degree': 1}, ConfigError, 'improper'),
    ({'dob_enabled': 'false'}, ConfigError, 'dob_enabled'),
    ({'kd': -0.2}, ConfigError, 'kd'),
    ({'nominal_den': (0.0, 1.0, 0.0)}, DobServoError, 'leading denominator'),
    ({'nominal_num': (1.0, 0.0, 0.0, 0.0)}, DobServoError, 'improper'),
])
def test_invalid_configs_are_rejected(changes, error, fragment):
    """Every rule of validate() raises (ConfigError; ModelError for Pn) naming the setting."""
    config = dataclasses.replace(ControllerConfig(), **changes)
    with pytest.raises(error) as info:
        config.validate()
    assert fragment in str(info.value), f'message {str(info.value)!r} should mention {fragment!r}'
    assert isinstance(info.value, ValueError), 'configuration errors are ValueErrors'
    with pytest.raises(error):
        ServoController(config)


def test_with_changes_rejects_unknown_settings():
    """with_changes() names unknown fields and validates the result."""
    with pytest.raises(ConfigError, match='kq'):
        ControllerConfig().with_changes(kq=1.0)
    with pytest.raises(ConfigError, match='kp'):
        ControllerConfig().with_changes(kp=-1.0)


@pytest.mark.parametrize('changes', [
    {'sample_time': 2e-3}, {'kp': -1.0}, {'ki': math.nan}, {'u_min': 3.0, 'u_max': 3.0},
    {'dob_relative_degree': 1}, {'dob_method': 'euler'}, {'anti_windup': 'x'},
    {'dob_tau': -1e-3, 'kp': 20.0}, {'dob_enabled': 'no', 'kd': 0.0},
    {'nominal_den': (0.0, 1.0)}, {'kp': 30.0, 'sample_time': 1e-4},
])
def test_rejected_reconfigure_changes_nothing(changes):
    """After a rejected reconfigure the controller behaves bit for bit like an untouched twin."""
    subject, twin = ServoController(), ServoController()
    drive([subject, twin], 500)
    config = subject.config
    bad = dataclasses.replace(config, **changes)
    with pytest.raises(DobServoError) as info:
        subject.reconfigure(bad)
    if 'sample_time' in changes and len(changes) == 1:
        assert 'sample_time cannot change' in str(info.value), f'message {info.value}'
    assert subject.config is config, 'the configuration was replaced'
    after_subject, after_twin = drive([subject, twin], 300, start=500)
    for k, (a, b) in enumerate(zip(after_subject, after_twin)):
        assert a == b, f'step {k} after the rejected reconfigure: {a} != {b}'


@pytest.mark.parametrize('changes', [
    {'kp': 25.0}, {'ki': 5.0}, {'kd': 0.05}, {'derivative_filter_time': 3e-3},
    {'dob_enabled': False}, {'dob_tau': 3e-3}, {'dob_order': 3, 'dob_relative_degree': 2},
    {'kp': 5.0, 'kd': 0.4, 'dob_tau': 5e-4, 'dob_enabled': False},
    {'dob_input': 'applied'}, {'dob_input': 'applied', 'dob_prediction_steps': 3.0},
])
def test_reconfigure_replays_the_applied_command(changes):
    """The last step replayed under the new settings gives the command that was applied."""
    controller = ServoController()
    out = drive([controller], 700)[0][-1]
    old = controller.config
    rate = out.d / old.kd
    increment = controller.pid.integral - out.i
    controller.reconfigure(old.with_changes(**changes))
    new = controller.config
    delta = controller.dob.estimate if new.dob_enabled else 0.0
    replay = new.kp * out.error + (controller.pid.integral - increment) + new.kd * rate - delta
    assert replay == pytest.approx(out.u, abs=1e-9 * max(1.0, abs(out.u))), \
        f'{changes}: replayed command {replay} V, applied {out.u} V'


def test_output_fields_follow_the_interface():
    """as_row() gives (t,) + the fields of CONTROLLER_STATE_FIELDS in that order."""
    out = ServoController(ControllerConfig(u_max=0.5, dob_enabled=False)).step(1.0, 0.2)
    row = out.as_row(0.25)
    assert len(row) == len(CONTROLLER_STATE_FIELDS), f'row of {len(row)} values'
    assert row[0] == 0.25, 'the first value is t'
    attribute = {'d_term': 'd'}  # ControllerOutput keeps the PID's names p, i, d
    for name, value in zip(CONTROLLER_STATE_FIELDS[1:], row[1:]):
        assert value == float(getattr(out, attribute.get(name, name))), \
            f'{name} is not at its interface position'
    assert out.saturated and out.u == 0.5, 'u_max applies and is flagged'
    assert out.error == pytest.approx(0.8) and out.u_r == out.p + out.i + out.d, \
        'error = r - y and u_r = p + i + d'


def test_peek_is_pure_and_reset_restarts():
    """peek() leaves the controller alone; reset() makes it a fresh controller."""
    subject, twin = ServoController(), ServoController()
    drive([subject, twin], 200)
    first = subject.peek(0.3, 0.1)
    assert subject.peek(0.3, 0.1) == first, 'peek() is not repeatable'
    after_peek, untouched = drive([subject, twin], 50, start=200)
    assert after_peek == untouched, 'peek() changed the following steps'
    subject.reset()
    fresh = ServoController()
    assert subject.steps == 0 and subject.dob.estimate == 0.0, 'reset keeps counters or estimate'
    a, b = drive([subject, fresh], 100)
    assert a == b, 'a reset controller differs from a fresh one'
    assert np.isfinite([o.u for o in a]).all(), 'outputs must be finite'


# -- realtime catch-up (ServoController.step_skipped) -----------------------------------------
def ramp_twins(gap, max_steps, speed=2.0, u_applied=1.5):
    """
    Return (caught_up, twin): the servo on a ramp y = speed * t (rad/s), applied DOB.

    The twin answers every sample; the other answers samples 0..99, skips `gap`,
    catches up (``step_skipped`` with `max_steps`) and answers the next one.
    Both are stepped with the same input applied, `u_applied` (V).
    """
    config = dataclasses.replace(ControllerConfig(), dob_input='applied')
    caught_up, twin = ServoController(config), ServoController(config)
    for k in range(100):
        y = speed * k * 1e-3
        caught_up.step(0.0, y, u_applied)
        twin.step(0.0, y, u_applied)
    for k in range(100, 100 + gap):
        twin.step(0.0, speed * k * 1e-3, u_applied)
    y_last, y_now = speed * 99e-3, speed * (100 + gap) * 1e-3
    caught_up.step_skipped(gap, 0.0, y_last, y_now, u_applied, max_steps=max_steps)
    return caught_up, twin, y_now


@pytest.mark.parametrize('gap', [1, 7, 20, 343])
def test_catch_up_of_a_ramp_equals_answering_every_sample(gap):
    """Interpolation is exact on a ramp: state and the next command as the twin's (1e-9)."""
    caught_up, twin, y_now = ramp_twins(gap, max_steps=500)
    assert caught_up.steps == twin.steps == 100 + gap, \
        f'{caught_up.steps} core steps, the twin {twin.steps}'
    np.testing.assert_allclose(caught_up.state(), twin.state(), rtol=0, atol=1e-9,
                               err_msg=f'state after catching up {gap} samples')
    a, b = caught_up.step(0.0, y_now, 1.5), twin.step(0.0, y_now, 1.5)
    assert abs(a.u - b.u) < 1e-9 and abs(a.delta - b.delta) < 1e-9, \
        f'next command {a.u} vs {b.u} V, delta {a.delta} vs {b.delta} V'


@pytest.mark.parametrize('gap', [501, 2000])
def test_catch_up_of_a_long_stall_steps_its_last_samples(gap):
    """
    Gap > max_steps: 500 steps, and the DOB's estimate as the twin's (1e-9 V).

    Q's poles (0.33 a step at tau = 1 ms) forget where the filters were
    settled within the 500 steps; the PID's integral misses the rest of the gap.
    On a ramp at 2 rad/s with 1.5 V applied, delta = speed / Pn's gain - u = -0.193 V.
    """
    caught_up, twin, y_now = ramp_twins(gap, max_steps=500)
    assert caught_up.steps == 100 + 500, f'{caught_up.steps} core steps, expected 600'
    a, b = caught_up.step(0.0, y_now, 1.5), twin.step(0.0, y_now, 1.5)
    assert abs(a.delta - b.delta) < 1e-9, f'delta {a.delta} V, the twin {b.delta} V'
    assert a.delta == pytest.approx(2.0 / 1.53 - 1.5, abs=1e-6), \
        f'delta {a.delta} V on a 2 rad/s ramp with 1.5 V applied'


@pytest.mark.parametrize('gap', [1, 4, 19])
def test_catch_up_of_a_parabola_equals_answering_every_sample(gap):
    """
    A gap shorter than QUADRATIC_GAP_MAX is bridged on a parabola: exact for a parabola.

    The parabola goes through the sample before the last, the last and the new one. A
    chord instead gives the DOB's inverse model (a second derivative) an impulse at each
    end of the gap.
    """
    config = dataclasses.replace(ControllerConfig(), dob_input='applied')
    caught_up, twin = ServoController(config), ServoController(config)

    def y_at(k):
        t = k * 1e-3
        return 0.5 * 300.0 * t * t - 2.0 * t  # 300 rad/s^2 from -2 rad/s

    for k in range(100):
        caught_up.step(0.0, y_at(k), 1.5)
        twin.step(0.0, y_at(k), 1.5)
    for k in range(100, 100 + gap):
        twin.step(0.0, y_at(k), 1.5)
    caught_up.step_skipped(gap, 0.0, y_at(99), y_at(100 + gap), 1.5)
    np.testing.assert_allclose(caught_up.state(), twin.state(), rtol=0, atol=1e-9,
                               err_msg=f'state after catching up {gap} samples of a parabola')


def restart_with_gaps(quadratic_gap_max, monkeypatch):
    """
    Return (controller, largest |delta_k - delta_k-1| in V) of a restart far from y = 0.

    The paper's servo drifts for 4 s under its 3 V, 1 Hz disturbance (no controller),
    to about -3 rad; a fresh controller (applied DOB, +-10 V with back-calculation, the
    plant's amplifier +-10 V) then brings it back for 1 s. After its first 20 samples it
    answers 7 samples in 10 and skips 3 (a starved realtime process; the plant holds
    the last command), as a restarted controller beside two CPU hogs did in CI.
    """
    monkeypatch.setattr('dob_servo.core.controller.QUADRATIC_GAP_MAX', quadratic_gap_max)
    config = dataclasses.replace(ControllerConfig(), dob_input='applied', u_min=-10.0,
                                 u_max=10.0, anti_windup='back_calculation')
    plant = Plant(TransferFunction(P_NUM, P_DEN), 1e-3)
    controller = ServoController(config)
    u, deltas = 0.0, []
    answered = None
    for k in range(5000):
        d = 3.0 * math.sin(2.0 * math.pi * k * 1e-3)
        j = k - 4000
        y = plant.position()
        if j == 0:
            controller.settle_at(y)
        if j >= 0 and (j < 20 or j % 10 not in (1, 2, 3)):
            if answered is not None and k - answered[0] > 1:
                controller.step_skipped(k - answered[0] - 1, 0.0, answered[1], y, u)
            out = controller.step(0.0, y, u)
            u, answered = out.u, (k, y)
            deltas.append(out.delta)
        plant.step(float(np.clip(u, -10.0, 10.0)) + d)
    return controller, float(np.max(np.abs(np.diff(deltas[20:]))))


def test_skipped_samples_in_a_restart_do_not_trip_the_supervisor(monkeypatch):
    """
    The catch-up's parabola keeps the gaps' artefacts below delta_step_floor (1 V).

    Bridged by chords, the same run's gaps spike delta by up to 6 V a step, and the
    spikes' peaks tripped the supervisor's growth test (at step 150 here): CI saw the
    DOB switched off at step 160 and 210 of a restart, and |y| 0.35 rad left by the
    PID alone.
    """
    chords, chords_jump = restart_with_gaps(0, monkeypatch)
    controller, jump = restart_with_gaps(QUADRATIC_GAP_MAX, monkeypatch)
    floor = controller.config.supervisor_delta_step_floor
    assert chords_jump > 2 * floor, \
        f'the scenario must jump past the floor with chords ({chords_jump:.3g} V), ' \
        'or it tests nothing'
    assert controller.supervisor.fault == 0, \
        f'the supervisor tripped: {controller.supervisor.reason} (largest jump {jump:.3g} V)'
    assert jump < 0.5 * floor, \
        f'|delta_k - delta_k-1| reached {jump:.3g} V after the gaps; chords gave ' \
        f'{chords_jump:.3g} V; delta_step_floor {floor:g} V'


def restart_with_gap_runs(drift, first_gap_at, gaps):
    """
    Return the supervisor fault of a restart after `drift` steps that misses a few runs.

    As :func:`restart_with_gaps`, but the controller answers every sample except
    runs of ``gap - 1`` skipped samples, one after another from `first_gap_at`
    (CI beside two CPU hogs: 13 then 7 while saturated, 55 steps in).
    """
    config = dataclasses.replace(ControllerConfig(), dob_input='applied', u_min=-10.0,
                                 u_max=10.0, anti_windup='back_calculation')
    plant = copy.deepcopy(drifted_plant(drift))
    controller = ServoController(config)
    answered_at = set(range(first_gap_at))
    k = first_gap_at
    for gap in gaps:
        k += gap
        answered_at.add(k)
    answered_at |= set(range(k + 1, 2000))
    u, answered = 0.0, None
    for k in range(drift, drift + 2000):
        j = k - drift
        y = plant.position()
        if j == 0:
            controller.settle_at(y)
        if j in answered_at:
            if answered is not None and k - answered[0] > 1:
                controller.step_skipped(k - answered[0] - 1, 0.0, answered[1], y, u)
            u, answered = controller.step(0.0, y, u).u, (k, y)
        plant.step(float(np.clip(u, -10.0, 10.0)) + 3.0 * math.sin(2.0 * math.pi * k * 1e-3))
    return controller.supervisor.fault


@functools.lru_cache(maxsize=None)
def drifted_plant(drift):
    """Return the paper's plant after `drift` open-loop steps (u = 0) of the 3 V, 1 Hz sine."""
    plant = Plant(TransferFunction(P_NUM, P_DEN), 1e-3)
    for k in range(drift):
        plant.step(3.0 * math.sin(2.0 * math.pi * k * 1e-3))
    return plant


def test_the_path_across_gaps_is_not_judged_for_growth(monkeypatch):
    """
    Growth is judged on measured samples only: short gaps of a saturated restart pass.

    A restarted controller beside two CPU hogs skipped 13 then 7 samples while it
    brought the servo back from -5 rad, and the kinks of the path across them tripped
    the DOB off at step 70 (then 0.35 rad with the PID alone). Over a grid of drifts,
    gap starts and gap runs none trips; judged on every step, as before, some do (else
    the grid tests nothing).
    """
    grid = [(drift, at, gaps) for drift in (4500, 5500) for at in (55, 70)
            for gaps in ((13, 7), (13, 7, 5), (10, 10, 10), (5, 5, 5, 5))]
    tripped = [case for case in grid if restart_with_gap_runs(*case)]
    assert not tripped, f'restarts with gaps tripped the supervisor: {tripped}'
    observe = Supervisor.observe
    monkeypatch.setattr(Supervisor, 'observe',
                        lambda self, *args, measured=True, **kw: observe(self, *args, **kw))
    judged = [case for case in grid if restart_with_gap_runs(*case)]
    assert judged, 'judged on every step, no restart of the grid trips: it tests nothing'


def steady_loops(starts):
    """
    Yield ``(start, caught_up, twin, y)`` of the paper's loop at each of `starts`.

    The paper's servo under its 3 V, 1 Hz disturbance, held at 0 by the applied DOB
    (``dob.input: applied``, limits +-10 V, back-calculation), run once; at each start
    copies of its two identical controllers and the last measured y (rad): the state
    a run of `start` steps ends in.
    """
    config = dataclasses.replace(ControllerConfig(), dob_input='applied', u_min=-10.0,
                                 u_max=10.0, anti_windup='back_calculation')
    plant = Plant(TransferFunction(P_NUM, P_DEN), 1e-3)
    caught_up, twin = ServoController(config), ServoController(config)
    u = y = 0.0
    wanted = sorted(starts)
    for k in range(wanted[-1] + 1):
        if k in wanted:
            yield k, *copy.deepcopy((caught_up, twin)), y
        if k == wanted[-1]:
            return
        y = plant.position()
        u_next = caught_up.step(0.0, y, u).u
        twin.step(0.0, y, u)
        plant.step(u + 3.0 * math.sin(2.0 * math.pi * k * 1e-3))
        u = u_next


def stall_after_a_steady_loop(loop, skipped=342, y_after=0.2275, applied=0.0):
    """
    Return the supervisor faults of (caught up, twin) after a stall of a steady loop.

    `loop` is one of :func:`steady_loops`; then the controller misses `skipped`
    samples while the servo drifts to `y_after` (rad) with `applied` (V), as a
    controller beside two CPU hogs did for 343 ms in a restart test. The caught-up
    controller bridges the stall (``step_skipped``); its twin answers the same
    samples of the chord as measured.
    """
    _, caught_up, twin, y = loop
    caught_up.step_skipped(skipped, 0.0, y, y_after, applied)
    for i in range(1, skipped + 1):
        twin.step(0.0, y + (y_after - y) * i / (skipped + 1), applied)
    return caught_up.supervisor.fault, twin.supervisor.fault


def test_a_stall_is_not_judged_with_the_windows_before_it():
    """
    The made-up samples across a stall neither trip the supervisor nor add to its windows.

    With the sine disturbance, |delta_k - delta_k-1| grows from window to window below
    the floor at some phases; the chord's kink at the start of a stall then completed a
    run of growing windows above the floor, and the DOB was switched off at the stall's
    first sample (CI beside two CPU hogs: 343 samples, then 0.34 rad with the PID alone).
    Over one period of the disturbance no bridged stall trips, while a twin that answers
    the same samples as measured does at some phases (else the sweep tests nothing).
    """
    faults = {loop[0]: stall_after_a_steady_loop(loop)
              for loop in steady_loops(range(1000, 2000, 20))}
    tripped = [start for start, (bridged, _) in faults.items() if bridged]
    assert not tripped, f'bridged stalls tripped the supervisor after {tripped} steps'
    judged = [start for start, (_, twin) in faults.items() if twin]
    assert judged, 'no twin that answered the chord as measured tripped: the sweep tests nothing'
