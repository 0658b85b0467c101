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
Tests of dob_servo.core.pid: C(s) = Kp + Ki/s + Kd s/(Tf s + 1) in discrete form.

References are independent: python-control discretises the integral by
forward Euler (``sample_system(..., 'euler')``) and the filtered derivative by
Tustin (``'bilinear'``); Tf = 0 is the closed-form backward difference
Kd (z - 1) / (dt z). The 1 kHz closed loop with the paper's plant P is compared
with python-control's continuous loop for the ideal C(s) = 10 + 40/s + 0.2 s,
and the anti-windup strategies with the equations of the AntiWindup docstring.
"""

import math

import control
from dob_servo.core.config import ExperimentConfig, PlantConfig
from dob_servo.core.controller import ControllerConfig
from dob_servo.core.errors import ConfigError
from dob_servo.core.pid import AntiWindup, Pid, PidGains
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

DT = 1e-3
KP, KI, KD, TF = 10.0, 40.0, 0.2, 1e-4
P_NUM = [15.985, 18.75]
P_DEN = [0.239, 10.107, 0.634, 0.00677]


def discrete_pid_reference(kp, ki, kd, tf, dt):
    """Return the three discrete parts (P, I, D) of the PID as python-control systems."""
    integral = control.sample_system(control.tf([ki], [1.0, 0.0]), dt, 'euler')
    if tf > 0.0:
        derivative = control.sample_system(control.tf([kd, 0.0], [tf, 1.0]), dt, 'bilinear')
    else:
        derivative = control.tf([kd, -kd], [dt, 0.0], dt)
    return control.tf([kp], [1.0], dt), integral, derivative


def response(system, u):
    """Return the output of a discrete python-control system to the samples `u`."""
    t = np.arange(len(u)) * system.dt
    return control.forced_response(system, t, u).outputs


def run_pid(pid, r, y):
    """Run `pid` unsaturated over set-points `r` and measurements `y`; return the PidTerms."""
    terms = []
    for rk, yk in zip(r, y):
        term = pid.compute(rk, yk)
        pid.advance(term, term.u_r, term.u_r)
        terms.append(term)
    return terms


def loop(controller, steps, reference=None, disturbance=None, on_step=None):
    """Run the paper's plant P in closed loop with `controller` (a ControllerConfig)."""
    experiment = ExperimentConfig(
        plant=PlantConfig(num=tuple(P_NUM), den=tuple(P_DEN), sample_time=DT),
        controller=controller,
        reference=reference or {'profile': 'step', 'amplitude': 1.0},
        disturbance=disturbance or {'profile': 'none'})
    return simulate(experiment, steps=steps, on_step=on_step)


@pytest.mark.parametrize('tf', [TF, 5e-3, 0.0])
@pytest.mark.parametrize('derivative_on', ['error', 'measurement'])
def test_pid_equals_independent_discretisation(tf, derivative_on):
    """P, I, D over random r, y equal Kp e, forward-Euler Ki/s e and Tustin Kd s/(Tf s+1)."""
    rng = np.random.default_rng(11)
    n = 400
    r = rng.normal(size=n)
    y = rng.normal(size=n)
    e = r - y
    terms = run_pid(Pid(PidGains(KP, KI, KD, tf), DT, derivative_on=derivative_on), r, y)
    part_p, part_i, part_d = discrete_pid_reference(KP, KI, KD, tf, DT)
    d_input = e if derivative_on == 'error' else -y
    expected = {'p': response(part_p, e), 'i': response(part_i, e),
                'd': response(part_d, d_input)}
    for name, reference in expected.items():
        got = np.array([getattr(term, name) for term in terms])
        scale = max(np.max(np.abs(reference)), 1.0)
        np.testing.assert_allclose(
            got, reference, rtol=0.0, atol=1e-11 * scale,
            err_msg=f'{name} term (Tf={tf}, derivative on {derivative_on}) differs from the '
                    'python-control discretisation')
    total = np.array([term.u_r for term in terms])
    np.testing.assert_allclose(total, expected['p'] + expected['i'] + expected['d'], rtol=0.0,
                               atol=1e-11 * np.max(np.abs(total)),
                               err_msg='u_r is not P + I + D')


def test_derivative_filter_coefficients_closed_form():
    """The Tustin derivative has pole (2Tf - dt)/(2Tf + dt) and first sample 2 Kd/(2Tf + dt)."""
    tf, dt = 2e-3, 1e-3
    pid = Pid(PidGains(0.0, 0.0, 1.0, tf), dt)
    terms = run_pid(pid, [1.0, 1.0, 1.0], [0.0, 0.0, 0.0])
    gain = 2.0 / (2.0 * tf + dt)
    pole = (2.0 * tf - dt) / (2.0 * tf + dt)
    expected = [gain, pole * gain, pole * pole * gain]
    np.testing.assert_allclose([t.d for t in terms], expected, rtol=1e-14,
                               err_msg='filtered derivative of a unit step: gain, pole^k')
    raw = run_pid(Pid(PidGains(0.0, 0.0, 1.0, 0.0), dt), [1.0, 1.0], [0.0, 0.0])
    np.testing.assert_allclose([t.d for t in raw], [1.0 / dt, 0.0], rtol=1e-14,
                               err_msg='Tf = 0: backward difference (e[k] - e[k-1]) / dt')


def test_compute_is_pure():
    """compute() leaves the integral and derivative state unchanged."""
    pid = Pid(PidGains(KP, KI, KD, TF), DT)
    run_pid(pid, [1.0, 0.5], [0.0, 0.1])
    first = pid.compute(0.3, 0.2)
    second = pid.compute(0.3, 0.2)
    assert first == second, f'compute() is not repeatable: {first} vs {second}'
    assert pid.integral == pytest.approx(KI * DT * 1.4, rel=1e-14), \
        f'integral {pid.integral} V != Ki dt (1 + 0.4)'


def test_closed_loop_matches_ideal_pid_prediction():
    """
    1 kHz closed loop with P and Tf = 0.1 ms follows the continuous loop with the ideal C(s).

    The exact reference is the sampled-data loop (python-control, ZOH plant and
    the discrete PID): equal to 1e-8. Against the continuous ideal loop the
    error is bounded by half a sample of the fastest slope (the ZOH's mean
    delay dt/2): measured 3.5e-3 rad against a bound of 6.7e-3 rad.
    """
    n = 4000
    run = loop(ControllerConfig(dob_enabled=False), n)
    t = np.arange(n) * DT
    s = control.tf('s')
    plant = control.tf(P_NUM, P_DEN)
    ideal = control.feedback((KP + KI / s + KD * s) * plant)
    continuous = control.step_response(ideal, t).outputs
    bound = 0.5 * DT * np.max(np.abs(np.gradient(continuous, t)))
    error = np.max(np.abs(run.y - continuous))
    assert error < bound, \
        f'max |y - y_ideal| = {error:.3g} rad exceeds dt/2 * max slope = {bound:.3g} rad'
    assert np.max(run.y) == pytest.approx(np.max(continuous), rel=3e-3), \
        f'step peak {np.max(run.y)} vs ideal {np.max(continuous)}'
    assert run.y[-1] == pytest.approx(1.0, abs=1e-3), f'final value {run.y[-1]} != 1'
    part_p, part_i, part_d = discrete_pid_reference(KP, KI, KD, TF, DT)
    plant_d = control.ss(control.sample_system(plant, DT, 'zoh'))
    sampled = control.feedback(control.ss(part_p + part_i + part_d) * plant_d)
    y_sampled = response(sampled, np.ones(n))
    np.testing.assert_allclose(run.y, y_sampled, rtol=0.0, atol=1e-8,
                               err_msg='closed loop differs from the python-control '
                                       'sampled-data loop')


def test_output_limits():
    """Limits: u stays in [u_min, u_max], saturated flags clipped steps, u_r is the raw PID."""
    run = loop(ControllerConfig(dob_enabled=False, u_min=-0.7, u_max=1.2), 1500)
    assert np.max(run.u) == pytest.approx(1.2, abs=0.0), f'max u {np.max(run.u)} != u_max'
    assert np.min(run.u) >= -0.7, f'min u {np.min(run.u)} < u_min'
    clipped = np.clip(run.u_r, -0.7, 1.2)
    np.testing.assert_array_equal(run.u, clipped, err_msg='u is not clip(u_r, u_min, u_max)')
    np.testing.assert_array_equal(run.saturated.astype(bool), run.u_r != clipped,
                                  err_msg='saturated flag differs from u != u_r')
    assert run.saturated.sum() > 10, 'scenario should saturate for a while'
    pid = Pid(PidGains(1.0, 0.0, 0.0), DT, u_max=2.0)
    assert pid.saturate(5.0) == 2.0 and pid.saturate(-1e9) == -1e9, \
        'one-sided limits: only u_max clips'


def integral_increments(run):
    """Return I[k+1] - I[k] from a recorded run, shape (n-1,)."""
    return np.diff(run.i)


@pytest.fixture(scope='module')
def windup_runs():
    """Run a unit step with |u| <= 1 V (DOB off, derivative on measurement) per strategy."""
    runs = {}
    for strategy in AntiWindup:
        config = ControllerConfig(dob_enabled=False, u_min=-1.0, u_max=1.0,
                                  anti_windup=strategy.value, derivative_on='measurement')
        runs[strategy] = loop(config, 6000)
    return runs


def test_anti_windup_none_equation(windup_runs):
    """NONE: I[k+1] = I[k] + Ki e[k] dt, also while saturated."""
    run = windup_runs[AntiWindup.NONE]
    np.testing.assert_allclose(integral_increments(run), KI * run.error[:-1] * DT, rtol=1e-9,
                               atol=1e-15, err_msg='plain forward-Euler integral')


def test_anti_windup_back_calculation_equation(windup_runs):
    """BACK_CALCULATION: I += Ki e dt + (u_sat - u_unsat) dt / Tt with Tt = sqrt(Kd / Ki)."""
    run = windup_runs[AntiWindup.BACK_CALCULATION]
    tt = math.sqrt(KD / KI)
    expected = KI * run.error[:-1] * DT + (run.u[:-1] - run.u_r[:-1]) * DT / tt
    np.testing.assert_allclose(integral_increments(run), expected, rtol=1e-9, atol=1e-15,
                               err_msg='back-calculation increments')
    assert run.saturated.sum() > 100, 'the back-calculation branch must be exercised'


def test_anti_windup_conditional_integration_equation(windup_runs):
    """CONDITIONAL_INTEGRATION: no increment while saturated with e pushing further."""
    run = windup_runs[AntiWindup.CONDITIONAL_INTEGRATION]
    e, u_r = run.error[:-1], run.u_r[:-1]
    frozen = ((u_r > 1.0) & (e > 0.0)) | ((u_r < -1.0) & (e < 0.0))
    expected = np.where(frozen, 0.0, KI * e * DT)
    np.testing.assert_allclose(integral_increments(run), expected, rtol=1e-9, atol=1e-15,
                               err_msg='conditional integration increments')
    assert frozen.sum() > 100 and (~frozen).sum() > 100, 'both branches must be exercised'


def test_anti_windup_reduces_windup(windup_runs):
    """Integral growth and overshoot: none 11.6 V / 78 %, clamping 0.2 V / 6 %, back-calc 0."""
    stats = {s.value: (np.max(run.i), np.max(run.y)) for s, run in windup_runs.items()}
    i_none, peak_none = stats['none']
    assert i_none > 5.0 and peak_none > 1.5, f'scenario does not wind up: {stats}'
    for name in ('back_calculation', 'conditional_integration'):
        i_max, peak = stats[name]
        assert i_max < 0.05 * i_none, f'{name}: max integral {i_max} V not << {i_none} V'
        assert peak - 1.0 < 0.1 * (peak_none - 1.0), \
            f'{name}: overshoot {peak - 1.0} not << {peak_none - 1.0} without anti-windup'
        assert windup_runs[AntiWindup(name)].y[-1] == pytest.approx(1.0, abs=1e-3), \
            f'{name}: does not settle at the set-point'


def test_anti_windup_sees_the_total_command():
    """advance() uses the u_unsat/u_sat it is given (they include the DOB term)."""
    pid = Pid(PidGains(KP, KI, 0.0), DT, u_min=-1.0, u_max=1.0, anti_windup='back_calculation',
              tracking_time=0.05)
    terms = pid.compute(0.1, 0.0)
    pid.advance(terms, 3.0, 1.0)
    expected = KI * 0.1 * DT + (1.0 - 3.0) * DT / 0.05
    assert pid.integral == pytest.approx(expected, rel=1e-14), \
        f'integral {pid.integral} != Ki e dt + (u_sat - u_unsat) dt / Tt = {expected}'
    clamp = Pid(PidGains(KP, KI, 0.0), DT, u_min=-1.0, u_max=1.0,
                anti_windup='conditional_integration')
    clamp.advance(clamp.compute(0.1, 0.0), 0.5 + 1.0, 1.0)
    assert clamp.integral == 0.0, 'clamping: saturated high with e > 0 must not integrate'
    clamp.advance(clamp.compute(-0.1, 0.0), 1.5, 1.0)
    assert clamp.integral == pytest.approx(-KI * 0.1 * DT, rel=1e-14), \
        'clamping: e < 0 unwinds from the upper limit'


def test_tracking_time_defaults():
    """Tt: explicit value; else sqrt(Kd/Ki); else Kp/Ki (Kd = 0); else dt."""
    assert Pid(PidGains(KP, KI, KD), DT).effective_tracking_time() == \
        pytest.approx(math.sqrt(KD / KI), rel=1e-15), 'Tt = sqrt(Kd/Ki) = sqrt(Ti Td)'
    assert Pid(PidGains(KP, KI, 0.0), DT).effective_tracking_time() == \
        pytest.approx(KP / KI, rel=1e-15), 'Tt = Ti = Kp/Ki without derivative'
    assert Pid(PidGains(KP, KI, KD), DT, tracking_time=0.3).effective_tracking_time() == 0.3, \
        'explicit tracking_time must be used'
    assert Pid(PidGains(KP, 0.0, KD), DT).effective_tracking_time() == DT, \
        'no integral: Tt falls back to dt'


def test_derivative_on_measurement_has_no_setpoint_kick():
    """A set-point step with y held kicks D by Kd 2/(2Tf+dt) on error, not at all on -y."""
    kicks = {}
    for mode in ('error', 'measurement'):
        pid = Pid(PidGains(KP, KI, KD, TF), DT, derivative_on=mode)
        run_pid(pid, [0.0] * 5, [0.2] * 5)
        step, hold = pid.compute(1.0, 0.2), pid.compute(0.0, 0.2)
        kicks[mode] = (step.d - hold.d, step.p - hold.p)
    assert kicks['error'][0] == pytest.approx(KD * 2.0 / (2.0 * TF + DT), rel=1e-12), \
        f"derivative kick on error {kicks['error'][0]} V"
    assert kicks['measurement'][0] == 0.0, \
        f"derivative on measurement kicked by {kicks['measurement'][0]} V"
    assert kicks['measurement'][1] == kicks['error'][1] == pytest.approx(KP), \
        'P acts on the error in both modes'


def jump_at_change(change_settings, dob, change=2500):
    """
    Return (|du| at a reconfigure at step `change`, median |du| of the 40 neighbours).

    Scenario: the paper's loop tracking a 1 Hz sine of 1 rad against a 1 Hz input
    disturbance of 3 V, so the error, its rate and the DOB estimate are all non-zero.
    """
    def on_step(k, closed_loop):
        if k == change:
            controller = closed_loop.controller
            controller.reconfigure(controller.config.with_changes(**change_settings))

    reference = {'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': 1.0}
    disturbance = {'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0}
    run = loop(ControllerConfig(dob_enabled=dob), change + 100, reference, disturbance, on_step)
    du = np.abs(np.diff(run.u))
    neighbours = np.concatenate((du[change - 21:change - 1], du[change:change + 20]))
    return du[change - 1], np.median(neighbours)


@pytest.mark.parametrize('dob', [False, True])
@pytest.mark.parametrize('change_settings', [
    {'kp': 25.0}, {'ki': 90.0}, {'kd': 0.05}, {'derivative_filter_time': 2e-3},
    {'kp': 4.0, 'ki': 10.0, 'kd': 0.5, 'derivative_filter_time': 5e-4}])
def test_gain_change_mid_run_is_bumpless(change_settings, dob):
    """
    Reconfiguring the gains mid-run moves u by no more than 2x its ordinary increments.

    Measured ratios 0.9-1.7 (the larger after a rise of Kp, whose later increments
    grow too). Swapping the gains without the integral correction jumps by
    Delta(Kp) e + Delta(Kd) rate, ~0.8 V or 35x here for Kd 0.2 -> 0.05.
    """
    jump, neighbours = jump_at_change(change_settings, dob)
    assert jump < 2.0 * neighbours, \
        f'{change_settings}, dob={dob}: |du| = {jump:.3g} V at the change, median ' \
        f'neighbour {neighbours:.3g} V'


def test_derivative_mode_change_mid_run_is_bumpless():
    """Switching derivative_on from error to measurement mid-run does not kick u."""
    jump, neighbours = jump_at_change({'derivative_on': 'measurement'}, False)
    assert jump < 2.0 * neighbours, \
        f'|du| = {jump:.3g} V at the switch, median neighbour {neighbours:.3g} V'


@pytest.mark.parametrize('name', ['kp', 'ki', 'kd', 'derivative_filter_time'])
@pytest.mark.parametrize('value', [-1.0, math.nan, math.inf, 'ten', None])
def test_bad_gains_raise_config_error(name, value):
    """Negative, NaN, infinite or non-numeric gains raise ConfigError naming the gain."""
    gains = {'kp': KP, 'ki': KI, 'kd': KD, 'derivative_filter_time': TF, name: value}
    with pytest.raises(ConfigError) as info:
        PidGains(**gains)
    assert name in str(info.value), f'message {str(info.value)!r} should name {name}'
    with pytest.raises(ConfigError) as info:
        ControllerConfig(**{name: value}).validate()
    assert name in str(info.value), f'config message {str(info.value)!r} should name {name}'


@pytest.mark.parametrize('u_min, u_max', [(1.0, 1.0), (2.0, -2.0), (math.nan, 1.0),
                                          (-1.0, math.nan), (math.inf, math.inf)])
def test_limits_must_be_ordered(u_min, u_max):
    """u_min >= u_max (or NaN) is rejected by Pid and ControllerConfig."""
    with pytest.raises(ConfigError, match='u_min must be < u_max'):
        Pid(PidGains(KP, KI, KD), DT, u_min=u_min, u_max=u_max)
    with pytest.raises(ConfigError, match='u_min must be < u_max'):
        ControllerConfig(u_min=u_min, u_max=u_max).validate()


@pytest.mark.parametrize('kwargs, fragment', [
    ({'anti_windup': 'clamp'}, 'anti-windup'),
    ({'derivative_on': 'output'}, 'derivative_on'),
    ({'tracking_time': -1.0}, 'tracking_time'),
    ({'tracking_time': math.nan}, 'tracking_time'),
])
def test_bad_pid_options_raise(kwargs, fragment):
    """Unknown strategies, derivative modes and bad tracking times raise ConfigError."""
    with pytest.raises(ConfigError) as info:
        Pid(PidGains(KP, KI, KD), DT, **kwargs)
    assert fragment in str(info.value), f'message {str(info.value)!r} should name {fragment}'
