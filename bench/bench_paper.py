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
The paper's result, offline and continuous: the README's table, as bench/results/paper.json.

For the paper's three experiments (``config/experiments/``), PID and PID + DOB, the
offline simulator (``core.simulate``, the same core the nodes run; lockstep runs over
ROS give the same samples) gives: the peak of y of the unit step (before the
disturbance at 4 s), the amplitude of y at 1 Hz under the 3-V sine disturbance
(``core.metrics.fit_sine``, whole periods after 4 s) and the RMS of r - y after 4 s of
the sine tracking. The continuous prediction (``core.timeresp`` on the paper's
continuous loops) gives the step peaks and the 1-Hz amplitudes. Deterministic: the same
on every host. Run inside the .venv: ``python bench/bench_paper.py``; ``bench/tables.py``
makes the table.
"""

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

__all__ = ['continuous', 'main', 'offline']

FREQUENCY_HZ = 1.0
T_AFTER = 4.0  # s: the sine fit and the tracking RMS use t >= this
DISTURBANCE_V = 3.0


def offline(experiment, controller):
    """Return the offline metrics of one paper run (see the module docstring)."""
    import numpy as np
    from dob_servo.core import metrics
    from dob_servo.core.config import paper_experiment
    from dob_servo.core.simulate import simulate
    result = simulate(paper_experiment(experiment, controller))
    t, y, r = result.t, result.y, result.r
    if experiment == 'step_disturbance':
        value, _ = metrics.peak(t, y, t_step=0.0, t_end=T_AFTER, initial=0.0, final=1.0)
        return {'peak_y': value}
    if experiment == 'sine_disturbance':
        fit = metrics.fit_sine(t, y, FREQUENCY_HZ, t_min=T_AFTER)
        return {'amplitude_rad': fit.amplitude, 'fit_residual_rad': fit.residual_rms}
    after = t >= T_AFTER
    return {'rms_error_after_4s': metrics.rms(t[after], (r - y)[after]),
            'max_abs_error': float(np.max(np.abs(r - y)))}


def continuous():
    """Return the continuous predictions: step peaks, 1-Hz amplitudes and their ratio."""
    from dob_servo.core import paper, timeresp
    without, with_dob = paper.paper_closed_loops()
    amplitudes = [timeresp.sine_amplitude(loop.t_yd, DISTURBANCE_V, FREQUENCY_HZ)
                  for loop in (without, with_dob)]
    return {'pid_peak_y': timeresp.step_peak(without.t_ry).peak,
            'pid_dob_peak_y': timeresp.step_peak(with_dob.t_ry).peak,
            'pid_amplitude_rad': amplitudes[0], 'pid_dob_amplitude_rad': amplitudes[1],
            'attenuation': amplitudes[0] / amplitudes[1]}


def main():
    """Compute and write bench/results/paper.json."""
    from provenance import provenance, write_result_json
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'paper.json'))
    args = parser.parse_args()
    predicted = continuous()
    experiments = {}
    for experiment in ('step_disturbance', 'sine_disturbance', 'sine_tracking'):
        experiments[experiment] = {controller: offline(experiment, controller)
                                   for controller in ('pid', 'pid_dob')}
    sine = experiments['sine_disturbance']
    sine['attenuation'] = sine['pid']['amplitude_rad'] / sine['pid_dob']['amplitude_rad']
    sine['continuous'] = {key: predicted[key] for key in
                          ('pid_amplitude_rad', 'pid_dob_amplitude_rad', 'attenuation')}
    experiments['step_disturbance']['continuous'] = {
        key: predicted[key] for key in ('pid_peak_y', 'pid_dob_peak_y')}
    results = {'benchmark': "the paper's result: offline simulator and continuous prediction",
               'provenance': provenance(), 'note': 'deterministic, the same on every host',
               'experiments': experiments}
    write_result_json(args.output, results, 'bench_paper')


if __name__ == '__main__':
    main()
