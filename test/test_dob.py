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
Tests of dob_servo.core.dob: delta = Q Pn^-1 y - Q u, u = u_r - delta (Fig. 2, eq. 13).

With P = Pn the continuous estimate is delta = Q d, so a constant input
disturbance is recovered exactly in steady state. The discrete estimate is
checked against filters discretised independently (closed-form Tustin
substitution, run by :func:`scipy.signal.lfilter`) within a rounding bound
derived from the filters' l1 gains, and the closed-loop d -> y
response against the continuous prediction of dob_servo.core.loops.
"""

import math

from dob_servo.core import loops, paper
from dob_servo.core.config import ExperimentConfig, PlantConfig
from dob_servo.core.controller import ControllerConfig, ServoController
from dob_servo.core.dob import DisturbanceObserver
from dob_servo.core.errors import ConfigError
from dob_servo.core.paper import paper_q
from dob_servo.core.plant import Plant
from dob_servo.core.qfilter import umeno_hori
from dob_servo.core.simulate import simulate
from dob_servo.core.xferfcn import TransferFunction
import numpy as np
import pytest
from scipy import signal

DT = 1e-3
PN_NUM = (1.53,)
PN_DEN = (0.0254, 1.0, 0.0)
P_NUM = (15.985, 18.75)
P_DEN = (0.239, 10.107, 0.634, 0.00677)
TAU = 1e-3


def run_loop(steps, plant=(P_NUM, P_DEN), reference=None, disturbance=None, on_step=None,
             **controller):
    """Run the offline loop with a plant (num, den) and ControllerConfig settings."""
    experiment = ExperimentConfig(
        plant=PlantConfig(num=plant[0], den=plant[1], sample_time=DT),
        controller=ControllerConfig(**controller),
        reference=reference or {'profile': 'none'},
        disturbance=disturbance or {'profile': 'none'})
    return simulate(experiment, steps=steps, on_step=on_step)


def tustin(num, den, dt):
    """
    Return (b, a) of num(s)/den(s) with s = (2/dt)(z-1)/(z+1) substituted in closed form.

    Coefficients in descending powers of z, a[0] = 1. The substitution is done
    term by term on exact (z-1)^i (z+1)^(n-i) products, so a zero at s = 0 stays
    an exact zero at z = 1 (scipy's state-space route loses it to rounding:
    its Q/Pn numerator sums to ~3e-9 instead of 0, a CPU-dependent DC leak).
    """
    c = 2.0 / dt
    n = max(len(num), len(den)) - 1

    def substitute(poly):
        out = np.zeros(n + 1)
        for power, coef in enumerate(np.asarray(poly, float)[::-1]):
            term = np.array([coef * c ** power])
            for _ in range(power):
                term = np.convolve(term, [1.0, -1.0])
            for _ in range(n - power):
                term = np.convolve(term, [1.0, 1.0])
            out += term
        return out

    b, a = substitute(num), substitute(den)
    return b / a[0], a / a[0]


def estimate_paths(tau=TAU):
    """Return the (b, a) of the y path Q/Pn and of the u path Q of the estimate."""
    q_num, q_den = [1.0], [tau * tau, 2.0 * tau, 1.0]
    return (tustin(np.polymul(q_num, PN_DEN), np.polymul(q_den, PN_NUM), DT),
            tustin(q_num, q_den, DT))


def independent_estimate(y, u, tau=TAU):
    """Return delta[k] = (Q/Pn) y - Q u by closed-form Tustin and scipy's lfilter (zero state)."""
    (b_y, a_y), (b_u, a_u) = estimate_paths(tau)
    return signal.lfilter(b_y, a_y, y) - signal.lfilter(b_u, a_u, u)


def rounding_bound(y, u, tau=TAU):
    """
    Bound on the difference of two double-precision evaluations of the estimate.

    Each evaluation of an order-n filter rounds 2n + 1 products a step; the
    rounding propagates with at most the filter's l1 gain ||h||_1 (the
    worst-case gain from input to output). So each side is within
    (2n + 1) eps ||h||_1 max|input| per path, and two sides differ by at most
    twice that. ||h||_1 of Q/Pn is ~2e4 (it differentiates twice at 1/tau),
    which is why a bare relative tolerance holds on one CPU only.
    """
    (b_y, a_y), (b_u, a_u) = estimate_paths(tau)
    impulse = np.zeros(500)
    impulse[0] = 1.0
    gain_y = np.sum(np.abs(signal.lfilter(b_y, a_y, impulse)))
    gain_u = np.sum(np.abs(signal.lfilter(b_u, a_u, impulse)))
    order = len(a_y) - 1
    eps = np.finfo(float).eps
    return 2.0 * (2 * order + 1) * eps * (gain_y * np.max(np.abs(y)) + gain_u * np.max(np.abs(u)))


def test_closed_form_tustin_matches_scipy():
    """The closed-form substitution equals scipy's cont2discrete (bilinear) to 1e-12 of sum|b|."""
    q_num, q_den = [1.0], [TAU * TAU, 2.0 * TAU, 1.0]
    for num, den in ((np.polymul(q_num, PN_DEN), np.polymul(q_den, PN_NUM)), (q_num, q_den)):
        b, a = tustin(num, den, DT)
        b_ref, a_ref, _ = signal.cont2discrete((num, den), DT, method='bilinear')
        np.testing.assert_allclose(b, b_ref.ravel(), rtol=0.0, atol=1e-12 * np.sum(np.abs(b)),
                                   err_msg=f'numerator of {num}/{den}')
        np.testing.assert_allclose(a, a_ref, rtol=0.0, atol=1e-12 * np.sum(np.abs(a)),
                                   err_msg=f'denominator of {num}/{den}')
    (b_y, _), _ = estimate_paths()
    assert np.sum(b_y) == 0.0, f'Q/Pn has a zero at s = 0; sum(b) = {np.sum(b_y)}'


@pytest.fixture(scope='module')
def nominal_runs():
    """P = Pn, unit step set-point, with and without a 0.7 V input step at 1 s, DOB on/off."""
    runs = {}
    for enabled in (True, False):
        for d in (0.0, 0.7):
            disturbance = {'profile': 'step', 'amplitude': d, 'start_time': 1.0}
            runs[enabled, d] = run_loop(3000, (PN_NUM, PN_DEN), {'profile': 'step',
                                                                 'amplitude': 1.0},
                                        disturbance, dob_enabled=enabled)
    return runs


@pytest.mark.parametrize('enabled', [True, False])
def test_estimate_converges_to_constant_disturbance(nominal_runs, enabled):
    """
    P = Pn: delta -> d (measured 3e-11 V off after 2 s), whether compensating or not.

    Before the disturbance delta is only the discretisation mismatch (ZOH plant,
    Tustin inverse) excited by the 386 V derivative kick of the set-point step:
    ~40 V for a sample, 2e-5 V by 1 s.
    """
    run = nominal_runs[enabled, 0.7]
    assert run.delta[-1] == pytest.approx(0.7, abs=1e-8), \
        f'enabled={enabled}: final estimate {run.delta[-1]} V, disturbance 0.7 V'
    assert abs(run.delta[990]) < 1e-4, \
        f'enabled={enabled}: estimate {run.delta[990]} V at 0.99 s without disturbance'


def test_output_unaffected_by_disturbance_with_dob(nominal_runs):
    """
    With the DOB, y's steady state and the PID integral ignore d; the transient is small.

    Without the DOB the integral must take the disturbance over (I -> -d) and the
    output deviates by 54 mrad; with it the deviation peaks at 1.2 mrad.
    """
    with_d, without_d = nominal_runs[True, 0.7], nominal_runs[True, 0.0]
    assert abs(with_d.y[-1] - without_d.y[-1]) < 1e-8, \
        f'steady y moved by {with_d.y[-1] - without_d.y[-1]} rad under d'
    assert abs(with_d.i[-1] - without_d.i[-1]) < 1e-6, \
        f'with the DOB the integral moved by {with_d.i[-1] - without_d.i[-1]} V'
    pid_only = nominal_runs[False, 0.7]
    assert pid_only.i[-1] == pytest.approx(-0.7, abs=1e-5), \
        f'PID alone: integral {pid_only.i[-1]} V should cancel d = 0.7 V'
    deviation_dob = np.max(np.abs(with_d.y - without_d.y))
    deviation_pid = np.max(np.abs(pid_only.y - nominal_runs[False, 0.0].y))
    assert deviation_dob < deviation_pid / 20.0, \
        f'transient deviation with DOB {deviation_dob} rad, PID alone {deviation_pid} rad'


@pytest.mark.parametrize('enabled', [True, False])
def test_estimate_equals_independent_tustin_filters(enabled):
    """delta[k] of the loop equals closed-form Tustin Q/Pn on y minus Q on u, to rounding."""
    run = run_loop(2000, reference={'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': 1.0},
                   disturbance={'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0},
                   dob_enabled=enabled)
    expected = independent_estimate(run.y, run.u)
    bound = rounding_bound(run.y, run.u)
    np.testing.assert_allclose(run.delta, expected, rtol=0.0, atol=bound,
                               err_msg=f'enabled={enabled}: estimate differs from the '
                                       f'closed-form Tustin filters by more than the '
                                       f'rounding bound {bound:.3g} V')
    assert np.max(np.abs(run.delta)) > 1.0, 'estimate should see the 3 V disturbance'


def test_closed_form_solution_satisfies_implicit_equation():
    """Each step with the DOB on: u = u_r - delta to rounding (the Tustin D_u term included)."""
    run = run_loop(2000, reference={'profile': 'step', 'amplitude': 1.0},
                   disturbance={'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0})
    scale = np.max(np.abs(run.u_r))
    np.testing.assert_allclose(run.u, run.u_r - run.delta, rtol=0.0, atol=1e-12 * scale,
                               err_msg='u != u_r - delta')
    off = run_loop(200, reference={'profile': 'step', 'amplitude': 1.0}, dob_enabled=False)
    np.testing.assert_array_equal(off.u, off.u_r, err_msg='disabled DOB: u must be u_r')


def test_solve_is_pure_and_matches_direct_formula():
    """solve() does not move the filters and equals (u_r - dy + C_u x_u) / (1 - D_u)."""
    dob = DisturbanceObserver(TransferFunction(PN_NUM, PN_DEN), paper_q(TAU), DT)
    rng = np.random.default_rng(3)
    for y, u in rng.normal(size=(50, 2)):
        dob.commit(y, u)
    first, second = dob.solve(0.4, 0.3), dob.solve(0.4, 0.3)
    assert first == second, 'solve() changed the state'
    delta = dob.commit(0.3, first)
    assert first == pytest.approx(0.4 - delta, rel=1e-12), \
        f'u = {first} does not satisfy u = u_r - delta = {0.4 - delta}'
    assert dob.estimate == delta, 'estimate is the value commit() returned'
    assert dob.solve(0.4, 0.3, enabled=False) == 0.4, 'disabled: u = u_r'


def steady_phasor(t, x, frequency_hz, t_min):
    """Least-squares complex amplitude of x ~ Re(A exp(j w t)) + c over t >= t_min."""
    keep = t >= t_min
    w = 2.0 * math.pi * frequency_hz
    basis = np.column_stack((np.cos(w * t[keep]), -np.sin(w * t[keep]), np.ones(keep.sum())))
    coef, *_ = np.linalg.lstsq(basis, x[keep], rcond=None)
    return complex(coef[0], coef[1])


@pytest.mark.parametrize('frequency_hz', [1.0, 10.0])
def test_closed_loop_disturbance_response_matches_continuous(frequency_hz):
    """
    Y/D at 1 Hz and 10 Hz of the 1 kHz loop within 1 % (magnitude) and 5 mrad of T_yd(jw).

    The prediction is loops.closed_loop with the same Tf = 0.1 ms; the
    slowest closed-loop pole is -1.17 1/s, so the fit starts at 6 s.
    """
    d = {'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': frequency_hz}
    run = run_loop(10000, disturbance=d)
    measured = (steady_phasor(run.t, run.y, frequency_hz, 6.0)
                / steady_phasor(run.t, run.d, frequency_hz, 6.0))
    models = paper.paper_models(tau=TAU, derivative_tf=1e-4)
    loop = loops.closed_loop(models.plant, models.controller, models.nominal, models.q)
    predicted = complex(loop.t_yd.evaluate(2j * math.pi * frequency_hz))
    assert abs(measured) == pytest.approx(abs(predicted), rel=0.01), \
        f'{frequency_hz} Hz: |Y/D| {abs(measured):.5g} vs continuous {abs(predicted):.5g}'
    phase_error = abs(np.angle(measured / predicted))
    assert phase_error < 5e-3, \
        f'{frequency_hz} Hz: phase of Y/D off by {phase_error:.3g} rad'


def jump_ratio(u, change):
    """Return |du| at step `change` over the median |du| of the 20 steps each side."""
    du = np.abs(np.diff(u))
    neighbours = np.concatenate((du[change - 21:change - 1], du[change:change + 20]))
    return du[change - 1] / np.median(neighbours)


def reconfigure_at(schedule):
    """Return an on_step callback applying ``schedule[k]`` (settings dict) at step k."""
    def on_step(k, closed_loop):
        if k in schedule:
            controller = closed_loop.controller
            controller.reconfigure(controller.config.with_changes(**schedule[k]))
    return on_step


SINE_3V = {'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0}


def test_switching_the_dob_on_and_off_is_bumpless():
    """
    Turning the compensation off at 1.25 s and on at 2.75 s moves u like a normal step.

    A 3 V, 1 Hz disturbance makes delta ~ 3 V at the switches, so a switch
    without the integral correction would jump by |delta| (~100x the
    neighbouring increments of ~0.02 V); measured ratios are about 1.
    """
    run = run_loop(3000, disturbance=SINE_3V,
                   on_step=reconfigure_at({1250: {'dob_enabled': False},
                                           2750: {'dob_enabled': True}}))
    assert run.dob_enabled[1249] == 1.0 and run.dob_enabled[1250] == 0.0 \
        and run.dob_enabled[2750] == 1.0, 'the switches did not happen'
    for change in (1250, 2750):
        assert abs(run.delta[change - 1]) > 0.5, f'delta too small at {change} to test'
        ratio = jump_ratio(run.u, change)
        assert ratio < 3.0, \
            f'DOB switch at step {change}: |du| = {ratio:.3g}x the median neighbour'


@pytest.mark.parametrize('new_tau', [3e-3, 0.4e-3])
def test_changing_tau_mid_run_is_bumpless(new_tau):
    """A change of tau mid-run (filters warm-started on the history) does not kick u."""
    run = run_loop(3000, disturbance=SINE_3V, on_step=reconfigure_at({2000: {'dob_tau': new_tau}}))
    ratio = jump_ratio(run.u, 2000)
    assert ratio < 3.0, f'tau -> {new_tau}: |du| = {ratio:.3g}x the median neighbour'


def test_set_filter_warm_start_equals_a_fresh_run():
    """After set_filter(tau'), the filters equal a DOB built with tau' and fed the same data."""
    nominal = TransferFunction(PN_NUM, PN_DEN)
    rng = np.random.default_rng(5)
    data = np.cumsum(rng.normal(size=(400, 2)), axis=0) * 1e-2
    changed = DisturbanceObserver(nominal, paper_q(TAU), DT)
    fresh = DisturbanceObserver(nominal, paper_q(2e-3), DT)
    for y, u in data:
        changed.commit(y, u)
        fresh.commit(y, u)
    delta = changed.set_filter(paper_q(2e-3))
    assert delta == pytest.approx(fresh.estimate, rel=1e-12, abs=1e-14), \
        f'warm-started estimate {delta} vs fresh {fresh.estimate}'
    assert changed.estimate == delta, 'set_filter result becomes the estimate'
    for y, u in data[:20]:
        assert changed.commit(y, u) == pytest.approx(fresh.commit(y, u), rel=1e-12, abs=1e-14), \
            'filters diverge after the warm start'


def test_estimate_exposed_when_disabled():
    """With the compensation off, ControllerOutput.delta and dob.estimate still track d."""
    controller = ServoController(ControllerConfig(dob_enabled=False))
    plant = Plant(TransferFunction(PN_NUM, PN_DEN), DT)
    for k in range(2500):
        out = controller.step(0.0, plant.position())
        assert out.delta == controller.dob.estimate, f'step {k}: output and estimate differ'
        assert not out.dob_enabled and out.u == out.u_r, f'step {k}: compensation applied'
        plant.step(out.u + (0.5 if k >= 500 else 0.0))
    assert out.delta == pytest.approx(0.5, abs=1e-6), \
        f'disabled DOB estimate {out.delta} V, disturbance 0.5 V'


def test_realizability_is_enforced():
    """r(Q) < r(Pn) = 2 raises ConfigError in the DOB, set_filter and the config; DOB intact."""
    nominal = TransferFunction(PN_NUM, PN_DEN)
    improper = umeno_hori(3, 1, TAU)
    with pytest.raises(ConfigError, match='relative degree'):
        DisturbanceObserver(nominal, improper, DT)
    dob = DisturbanceObserver(nominal, paper_q(TAU), DT)
    for k in range(10):
        dob.commit(0.01 * k, 0.1)
    before = dob.solve(0.2, 0.1)
    with pytest.raises(ConfigError, match='improper'):
        dob.set_filter(improper)
    assert dob.q.relative_degree == 2 and dob.solve(0.2, 0.1) == before, \
        'a rejected filter changed the DOB'
    with pytest.raises(ConfigError, match='relative degree'):
        ControllerConfig(dob_order=2, dob_relative_degree=1).validate()


@pytest.mark.parametrize('y0', [12.0, -0.3])
def test_settle_at_starts_at_rest_away_from_zero(y0):
    """
    A DOB settled at y0 and fed y0 with no input estimates 0 for good (Q Pn^-1 has no DC gain).

    Without settling, the first sample is a step from 0 to y0, and the estimate
    spikes by thousands of volts per radian: the reason to settle a restart.
    """
    models = paper.paper_models()
    settled = DisturbanceObserver(models.nominal, paper_q(), 1e-3, dob_input='applied')
    settled.settle_at(y0)
    deltas = [settled.commit(y0, 0.0, 0.0) for _ in range(200)]
    np.testing.assert_allclose(deltas, 0.0, atol=1e-9 * abs(y0),
                               err_msg='a settled DOB at rest must estimate no disturbance')
    fresh = DisturbanceObserver(models.nominal, paper_q(), 1e-3, dob_input='applied')
    spike = abs(fresh.commit(y0, 0.0, 0.0))
    assert spike > 1000.0 * abs(y0), f'unsettled first estimate {spike:.3g} V for y0={y0}'
