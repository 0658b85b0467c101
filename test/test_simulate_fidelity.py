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
Fidelity of the offline 1 kHz simulator against the continuous-time prediction.

The continuous predictions use the same derivative filter time constant Tf as
the simulated controller (``derivative_filter_time`` of config/paper.yaml,
0.1 ms), so the only differences are the sampling and the Tustin DOB. The
paper's experiments are run from the same params files as the nodes.
"""

from dob_servo.core import loops, metrics, paper, timeresp
from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
import pytest

VARIANTS = ('pid', 'pid_dob')


def prediction_loop(experiment):
    """Continuous closed loop with the experiment's Tf, with the DOB iff it is enabled."""
    c = experiment.controller
    models = paper.paper_models(tau=c.dob_tau, derivative_tf=c.derivative_filter_time)
    controller = loops.pid_controller(c.kp, c.ki, c.kd, c.derivative_filter_time)
    if c.dob_enabled:
        return loops.closed_loop(models.plant, controller, models.nominal, models.q)
    return loops.closed_loop(models.plant, controller)


@pytest.fixture(scope='module')
def sine_runs():
    """Run the sine-disturbance experiment (Figs. 5-6) for both controllers."""
    return {v: (paper_experiment('sine_disturbance', v),
                simulate(paper_experiment('sine_disturbance', v))) for v in VARIANTS}


def test_sine_disturbance_attenuated_at_least_50x(sine_runs):
    """The DOB cuts the steady 1 Hz output amplitude by >= 50x against PID alone."""
    amplitudes = {}
    for variant, (experiment, run) in sine_runs.items():
        assert experiment.controller.sample_time == pytest.approx(1e-3), 'a 1 kHz run'
        fit = metrics.fit_sine(run.t, run.y, 1.0, t_min=4.0)
        amplitudes[variant] = fit.amplitude
        assert fit.residual_rms < 1e-3 * fit.amplitude, \
            f'{variant}: output is not a steady 1 Hz sine after 4 s (residual {fit.residual_rms})'
    ratio, ratio_db = metrics.attenuation(amplitudes['pid'], amplitudes['pid_dob'])
    assert ratio >= 50.0, \
        f'DOB attenuation {ratio:.1f}x ({ratio_db:.1f} dB) < 50x; amplitudes {amplitudes}'


def test_sine_amplitudes_match_continuous_prediction(sine_runs):
    """Each steady amplitude is within 1 % of 3 |T_yd(j 2 pi)| (same Tf)."""
    for variant, (experiment, run) in sine_runs.items():
        d = experiment.disturbance
        predicted = timeresp.sine_amplitude(prediction_loop(experiment).t_yd, d['amplitude'],
                                            d['frequency_hz'])
        fit = metrics.fit_sine(run.t, run.y, d['frequency_hz'], t_min=4.0)
        assert fit.amplitude == pytest.approx(predicted, rel=0.01), \
            f'{variant}: simulated amplitude {fit.amplitude}, continuous {predicted}'


@pytest.mark.parametrize('variant', VARIANTS)
def test_step_peak_within_1_percent_of_prediction(variant):
    """Step peak (Fig. 4 run, before the 4 s disturbance) within 1 % of the continuous peak."""
    experiment = paper_experiment('step_disturbance', variant)
    run = simulate(experiment)
    predicted = timeresp.step_peak(prediction_loop(experiment).t_ry)
    peak, peak_time = metrics.peak(run.t, run.y, t_end=3.9, initial=0.0, final=1.0)
    assert peak == pytest.approx(predicted.peak, rel=0.01), \
        f'{variant}: simulated peak {peak}, continuous {predicted.peak}'
    assert peak_time == pytest.approx(predicted.peak_time, abs=3e-3), \
        f'{variant}: simulated peak time {peak_time} s, continuous {predicted.peak_time} s'
