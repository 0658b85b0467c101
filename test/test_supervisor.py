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
The controller's supervisor (issue 10, requirement 4), offline.

The unstable loop is the paper's commanded-input DOB with 3 steps of command
delay on the sine-disturbance experiment (spectral radius 1.0676 with the real
plant, ``core.stability``). The trip step is recomputed here from the raw
run's delta with numpy (the windows of the growth test), independently of the
detector's loop.
"""

import dataclasses
import json
import math

from dob_servo.core.config import CONTROLLER_VARIANTS, EXPERIMENTS, paper_experiment
from dob_servo.core.controller import ControllerConfig, ServoController
from dob_servo.core.errors import ConfigError
from dob_servo.core.simulate import simulate
from dob_servo.core.stability import sampled_loop_spectral_radius
from dob_servo.core.supervisor import DOB_OFF, HOLD, NO_FAULT, Supervisor, SupervisorLimits
import numpy as np
import pytest

DOB = paper_experiment('sine_disturbance', 'pid_dob')
DELAYED = dataclasses.replace(DOB, delay_steps=3)
RAW = dataclasses.replace(
    DELAYED, controller=DELAYED.controller.with_changes(supervisor_enabled=False))
LIMITS = SupervisorLimits()


def expected_trip_step(delta, limits=LIMITS):
    """Return the step the growth test of |delta_k - delta_k-1| trips at (numpy windows)."""
    steps = np.abs(np.diff(delta))  # steps[j] belongs to step j + 1
    n = steps.size // limits.window
    peaks = steps[:n * limits.window].reshape(n, limits.window).max(axis=1)
    growing = np.concatenate(([False], peaks[1:] > limits.growth_ratio * peaks[:-1]))
    for j in range(n):
        run = growing[max(0, j - limits.growth_windows + 1):j + 1]
        if run.size == limits.growth_windows and run.all() and peaks[j] > limits.delta_step_floor:
            return (j + 1) * limits.window  # the last sample of window j is step (j+1) W
    return None


def test_commanded_dob_with_three_steps_of_delay_is_caught():
    raw = simulate(RAW)
    assert np.max(np.abs(raw.y)) > 1e3, \
        f'without the supervisor the loop should diverge, |y| max {np.max(np.abs(raw.y)):.3g}'
    assert sampled_loop_spectral_radius(RAW.controller, 3, RAW.plant.model()) > 1.06, \
        'the 3-step commanded loop should be unstable'
    result = simulate(DELAYED)
    for name in ('y', 'u', 'delta', 'u_r', 'i'):
        assert np.all(np.isfinite(getattr(result, name))), f'non-finite {name} with the supervisor'
    worst = float(np.max(np.abs(result.y)))
    assert worst < 1.0, f'|y| reached {worst:.3g} rad with the supervisor'
    faults = result.supervisor_fault
    trip = int(np.argmax(faults > 0))
    assert faults[trip] == DOB_OFF and np.all(faults[trip:] == DOB_OFF), \
        f'expected a latched DOB_OFF from step {trip}, got codes {np.unique(faults[trip:])}'
    expected = expected_trip_step(raw.delta)
    assert trip == expected, f'tripped at step {trip}, the growth windows say {expected}'
    assert 0.05 <= result.t[trip] <= 0.1, f'trip at t={result.t[trip]} s, expected early'
    # Until the trip the supervisor changes nothing: the run is the raw one, bit for bit.
    np.testing.assert_array_equal(result.u[:trip + 1], raw.u[:trip + 1],
                                  err_msg='the supervisor changed u before it tripped')
    assert np.all(result.dob_enabled[:trip + 1] == 1.0) and \
        np.all(result.dob_enabled[trip + 1:] == 0.0), 'the DOB must compensate until the trip'
    # Afterwards the PID alone holds the disturbance: its amplitude at 3 steps (0.3424 rad,
    # docs/DELAY.md) within 1 %.
    late = result.y[result.t >= 4.0]
    np.testing.assert_allclose((late.max() - late.min()) / 2.0, 0.3424, rtol=0.01,
                               err_msg='after the trip the loop should be the PID alone')


def test_the_trip_is_bumpless():
    """At the trip |u_k+1 - u_k| is a PID step, not the estimate delta_k (5.3 V here)."""
    result = simulate(DELAYED)
    k = int(np.argmax(result.supervisor_fault > 0))
    jump = abs(result.u[k + 1] - result.u[k])
    delta = abs(result.delta[k])
    assert delta > 2.0, f'delta at the trip {delta:.3g} V: too small to show a bump'
    # Without the bumpless switch u would jump by delta; the PID-alone increments right
    # after the trip are at most 0.062 V.
    assert jump <= 0.02 * delta, f'bump at the trip: {jump:.3g} V against delta {delta:.3g} V'
    after = np.max(np.abs(np.diff(result.u[k + 1:k + 12])))
    assert jump <= 2.0 * after, f'bump {jump:.3g} V against the next increments {after:.3g} V'


@pytest.mark.parametrize('experiment', EXPERIMENTS)
@pytest.mark.parametrize('variant', CONTROLLER_VARIANTS)
def test_paper_experiments_never_trip(experiment, variant):
    config = paper_experiment(experiment, variant)
    result = simulate(config)
    tripped = result.t[result.supervisor_fault > 0]
    assert not tripped.size, f'{experiment}/{variant}: the supervisor tripped at t={tripped[:1]}'
    raw = simulate(dataclasses.replace(
        config, controller=config.controller.with_changes(supervisor_enabled=False)))
    for name in ('y', 'u', 'delta'):
        np.testing.assert_array_equal(getattr(result, name), getattr(raw, name),
                                      err_msg=f'{experiment}/{variant}: the supervisor changed '
                                      f'{name}')


def test_rearm_brings_the_dob_back_bumplessly():
    trip_at = {}

    def on_step(k, loop):
        controller = loop.controller
        if controller.supervisor.fault and 'first' not in trip_at:
            trip_at['first'] = k
        if k == 500:
            assert controller.rearm(), 'rearm found no latched fault'
            assert controller.supervisor.fault == NO_FAULT, 'rearm left the latch set'
    result = simulate(DELAYED, steps=2000, on_step=on_step)
    assert trip_at['first'] < 500, f'no trip before the re-arm ({trip_at})'
    assert result.dob_enabled[500] == 1.0 and result.supervisor_fault[500] == NO_FAULT, \
        'after rearm the DOB must compensate again'
    # Bumpless, exactly: beyond its Euler step the integral took over delta_499 (the DOB's
    # estimate coming back into use), so u = u_r - delta continues.
    ki_dt = DELAYED.controller.ki * DELAYED.plant.sample_time
    absorbed = result.i[500] - result.i[499] - ki_dt * result.error[499]
    np.testing.assert_allclose(absorbed, result.delta[499], rtol=0, atol=1e-9,
                               err_msg='the integral did not take over the estimate at re-arm')
    assert abs(result.delta[499]) > 0.1, 'the estimate at re-arm is too small to show a bump'
    # The delay is still there, so the DOB diverges again and is caught again.
    again = np.flatnonzero(result.supervisor_fault[500:])
    assert again.size and np.all(np.isfinite(result.y)) and np.max(np.abs(result.y)) < 1.0, \
        'the re-armed DOB should trip again, with |y| < 1 rad'


def test_hold_on_a_non_finite_input():
    controller = ServoController()
    controller.step(0.0, 0.0)
    out = controller.step(0.0, math.nan)
    assert out.u == 0.0 and out.supervisor_fault == HOLD, \
        f'a NaN position must hold 0 V, got u={out.u}, fault {out.supervisor_fault}'
    out = controller.step(0.0, 0.1)
    assert out.u == 0.0 and math.isfinite(out.delta), f'held command {out.u}, delta {out.delta}'
    assert controller.rearm() and controller.step(0.0, 0.1).supervisor_fault == NO_FAULT, \
        'rearm must clear the hold'


def test_hold_when_the_command_runs_away_with_the_dob_off():
    supervisor = Supervisor(SupervisorLimits(command_limit=10.0))
    supervisor.latch(DOB_OFF, 'test')
    assert supervisor.observe(1, 0.001, 0.0, 9.9, 0.0, False) == (NO_FAULT, ''), \
        '|u| below the command limit must not trip'
    fault, reason = supervisor.observe(2, 0.002, 0.0, -10.5, 0.0, False)
    assert fault == HOLD and 'command_limit 10' in reason and '10.5' in reason, \
        f'expected a hold naming the bound and the value, got {fault}, {reason!r}'


def test_error_growth_with_the_dob_off_holds():
    supervisor = Supervisor(SupervisorLimits(window=10, growth_ratio=1.1, growth_windows=4,
                                             error_floor=0.5))
    supervisor.latch(DOB_OFF, 'test')
    # |y - r| growing by 1.2 per 10-step window: from 0.1 rad, 0.5 rad is passed after 9
    # windows; the 4-window run is complete by then, so the trip comes when the floor is.
    error = 0.1 * 1.2 ** (np.arange(200) / 10.0)
    faults = [supervisor.observe(k, k * 1e-3, 0.0, 1.0, e, False)[0] for k, e in enumerate(error)]
    k = faults.index(HOLD)
    window_peak = error[k]
    assert window_peak > 0.5 and error[k - 10] <= 0.5, \
        f'hold at step {k} (|e| {window_peak:.3g}): expected the first window above 0.5 rad'


def test_limits_are_checked_and_the_stability_check_ignores_the_supervisor():
    with pytest.raises(ConfigError, match='growth_ratio'):
        ControllerConfig(supervisor_growth_ratio=1.0).validate()
    with pytest.raises(ConfigError, match='window'):
        ControllerConfig(supervisor_window=0).validate()
    on, off = ControllerConfig(), ControllerConfig(supervisor_enabled=False)
    assert not on.linear().supervisor_enabled, 'the linear loop must not contain the supervisor'
    assert sampled_loop_spectral_radius(on, 3, DOB.plant.model()) == \
        sampled_loop_spectral_radius(off, 3, DOB.plant.model()), 'the supervisor changed Phi'


def test_simulate_command_reports_a_trip(tmp_path):
    """A delta_limit of 2 V trips the 3 V sine: near t = asin(2/3) / (2 pi) = 0.116 s."""
    from dob_servo.cli import simulate_main
    params = tmp_path / 'limit.yaml'
    params.write_text('/controller:\n  ros__parameters:\n    supervisor.delta_limit: 2.0\n',
                      encoding='utf-8')
    out = tmp_path / 'run.json'
    code = simulate_main(['sine_disturbance', '--controller', 'pid_dob', '--params-file',
                          str(params), '--json', str(out)])
    assert code == 0, f'dob-servo simulate exited {code}'
    row = json.loads(out.read_text(encoding='utf-8'))[0]
    assert row['supervisor_fault'] == DOB_OFF, f'no trip reported: {row}'
    expected = math.asin(2.0 / 3.0) / (2.0 * math.pi)
    assert expected < row['supervisor_trip_t'] <= expected + 0.005, \
        f"trip at {row['supervisor_trip_t']} s, |d| passes 2 V at {expected:.4f} s"


def test_restarted_windows_judge_growth_after_the_stall_only():
    """
    Growth windows restart after a stall: growth_windows more growing windows are needed.

    |delta_k - delta_k-1| grows 1.5x per window from 2 V: 6 windows trip. A restart
    after 4 forgets them; the 2 after it must grow on their own, and do not trip.
    """
    limits = SupervisorLimits()
    n = limits.window

    def feed(supervisor, peaks, start=0, delta=0.0):
        """Feed windows whose |delta difference| peaks at each of `peaks` (V)."""
        step, fault = start, NO_FAULT
        for peak in peaks:
            for _ in range(n):
                delta += peak  # a steady difference of `peak` per step
                fault, _ = supervisor.observe(step, step * 1e-3, delta, 0.0, 0.0, True)
                step += 1
                if fault != NO_FAULT:
                    return fault, step, delta
        return fault, step, delta

    # Differences start at the second sample: the windows lag the groups by one sample.
    growing = [2.0 * 1.5 ** i for i in range(limits.growth_windows + 2)]
    straight = Supervisor(limits)
    fault, _, _ = feed(straight, growing)
    assert fault == DOB_OFF, f'{growing} V per step did not trip without a restart'
    restarted = Supervisor(limits)
    fault, step, delta = feed(restarted, growing[:limits.growth_windows])
    assert fault == NO_FAULT, 'tripped before the stall'
    restarted.restart_windows()
    fault, _, _ = feed(restarted, growing[limits.growth_windows:], step, delta)
    assert fault == NO_FAULT, \
        f'a window after the stall tripped on growth judged across it: {restarted.reason}'
