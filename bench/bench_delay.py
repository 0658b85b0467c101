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
Delay robustness of the DOB, offline: attenuation of the 1 Hz disturbance against delay.

The paper's sine-disturbance experiment (amplitude 3 V at 1 Hz, 8 s, PID
10/40/0.2, Q of eq. 13 with tau = 1 ms, 1 kHz) is run by the offline
simulator with a command delay of 0..10 steps, for PID alone and for the DOB
in three forms: ``commanded`` (the paper's structure), ``applied`` (estimate
from the applied input) and ``applied`` with the prediction over the delay
(``dob_prediction_steps`` = D). The attenuation is the PID-alone amplitude of
y over the DOB amplitude at the same delay (sine fits over t >= 4 s,
``core.metrics.fit_sine``); a diverged run is reported as 0. The spectral
radius of each sampled loop with the real plant P comes from
``core.stability``. Random delays of 0..5 steps are run with five seeds.

These are offline numbers: deterministic, the same on every host.
Run: ``python bench/bench_delay.py`` (inside the .venv); writes
``bench/results/delay.json``, whose tables ``bench/tables.py`` makes.
"""

import argparse
import dataclasses
import json
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

FREQUENCY_HZ = 1.0
T_MIN = 4.0
STRUCTURES = {
    'commanded': lambda delay: {'dob_input': 'commanded'},
    'applied': lambda delay: {'dob_input': 'applied'},
    'applied_predicted': lambda delay: {'dob_input': 'applied', 'dob_prediction_steps': delay},
}


def measure(max_delay, seeds, random_bound):
    """Return the results dict: rows per constant delay and the random-delay runs."""
    from dob_servo.core.config import paper_experiment
    from dob_servo.core.simulate import steady_sine_amplitude
    from dob_servo.core.stability import sampled_loop_spectral_radius
    pid = paper_experiment('sine_disturbance', 'pid')
    dob = paper_experiment('sine_disturbance', 'pid_dob')
    # The raw DOB structures: the supervisor would switch a divergent one off.
    dob = dataclasses.replace(dob, controller=dob.controller.with_changes(
        supervisor_enabled=False))
    plant = dob.plant.model()

    def ratio(amplitude_pid, amplitude):
        return amplitude_pid / amplitude if math.isfinite(amplitude) else 0.0

    rows = []
    for delay in range(max_delay + 1):
        amplitude_pid = steady_sine_amplitude(dataclasses.replace(pid, delay_steps=delay),
                                              FREQUENCY_HZ, T_MIN)
        row = {'delay_steps': delay, 'pid_amplitude_rad': amplitude_pid}
        for name, changes in STRUCTURES.items():
            controller = dataclasses.replace(dob.controller, **changes(delay))
            experiment = dataclasses.replace(dob, controller=controller, delay_steps=delay)
            amplitude = steady_sine_amplitude(experiment, FREQUENCY_HZ, T_MIN)
            row[name] = {
                'amplitude_rad': amplitude, 'attenuation': ratio(amplitude_pid, amplitude),
                'spectral_radius': sampled_loop_spectral_radius(controller, delay, plant)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    random_runs = []
    for seed in seeds:
        for name in ('applied', 'commanded'):
            controller = dataclasses.replace(dob.controller, dob_input=name)
            runs = [dataclasses.replace(base, random_delay=random_bound, delay_seed=seed)
                    for base in (pid, dataclasses.replace(dob, controller=controller))]
            amplitude_pid, amplitude = (steady_sine_amplitude(run, FREQUENCY_HZ, T_MIN)
                                        for run in runs)
            random_runs.append({'seed': seed, 'structure': name, 'max_delay_steps': random_bound,
                                'amplitude_rad': amplitude,
                                'attenuation': ratio(amplitude_pid, amplitude)})
    return {'experiment': 'sine_disturbance', 'frequency_hz': FREQUENCY_HZ,
            'fit_after_s': T_MIN, 'constant_delay': rows, 'random_delay': random_runs,
            'note': 'offline simulator: deterministic, independent of the host'}


def main():
    """Measure and write bench/results/delay.json."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--max-delay', type=int, default=10)
    parser.add_argument('--random-bound', type=int, default=5)
    parser.add_argument('--seeds', type=int, nargs='*', default=[0, 1, 2, 3, 4])
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'delay.json'))
    args = parser.parse_args()
    from provenance import provenance, write_result_json
    results = {'provenance': provenance(),
               **measure(args.max_delay, args.seeds, args.random_bound)}
    write_result_json(args.output, results, 'bench_delay')


if __name__ == '__main__':
    main()
