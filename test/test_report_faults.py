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
A run whose supervisor tripped gets its own verdict line in the report (issue 19 req 2).

The six paper runs are simulated offline; the ``sine_disturbance/pid_dob`` one
is replaced by the same run with 3 steps of command delay, which the paper's
DOB does not tolerate: its supervisor switches the DOB off (the simulator's
``supervisor_fault`` array says at which step). The report must say so, with
that time, give the run's claims no verdict ("not applicable"), and withhold
the run's predicted values instead of comparing them with what it measured.
"""

import dataclasses
import json
import math
import os

from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.report import cli as report_cli
from dob_servo.report import synthetic
import numpy as np
import pytest

#: Steps of command delay that make the paper's DOB diverge (docs/DELAY.md: it tolerates 1).
TRIP_DELAY = 3


@pytest.fixture(scope='module')
def faulty_report(tmp_path_factory):
    """Write the paper bags with a tripped sine_disturbance/pid_dob; run the report on them."""
    out = tmp_path_factory.mktemp('paper_fault')
    synthetic.write_paper_bags(str(out))
    experiment = dataclasses.replace(paper_experiment('sine_disturbance', 'pid_dob'),
                                     delay_steps=TRIP_DELAY)
    result = simulate(experiment)
    bag = out / 'sine_disturbance' / 'pid_dob'
    for name in os.listdir(bag):
        os.remove(bag / name)
    os.rmdir(bag)
    synthetic.write_result_bag(result, str(bag))
    os.environ.setdefault('MPLBACKEND', 'Agg')
    code = report_cli.main(['--paper', str(out), '--out', str(out)])
    data = json.loads((out / 'report.json').read_text(encoding='utf-8'))
    return code, data, (out / 'report.md').read_text(encoding='utf-8'), result


def test_tripped_run_has_a_verdict_line_with_the_trip_time(faulty_report):
    code, data, text, result = faulty_report
    assert code == 0, f'report exit {code}'
    tripped = np.flatnonzero(result.supervisor_fault > 0)
    assert tripped.size and result.supervisor_fault.max() == 1.0, \
        f'the {TRIP_DELAY}-step delay did not switch the DOB off in the simulator'
    t_trip = float(result.t[tripped[0]])
    run = next(s for s in data['runs'] if s['label'] == 'sine_disturbance/pid_dob')
    assert run.get('supervisor', {}).get('fault') == 'DOB switched off', \
        f"the run section does not name the trip: {run.get('supervisor')}"
    assert abs(run['supervisor']['t'] - t_trip) < 0.5e-3, \
        f"trip at {run['supervisor']['t']} s in the report, {t_trip} s in the arrays"
    line = (f'DOB switched off at {t_trip:.3f} s: claims about the DOB do not apply to '
            'this run')
    assert line in text, f'report.md lacks the verdict line {line!r}'
    untouched = [s['label'] for s in data['runs'] if 'supervisor' in s]
    assert untouched == ['sine_disturbance/pid_dob'], \
        f'runs flagged as tripped: {untouched} (only sine_disturbance/pid_dob tripped)'


def test_tripped_run_is_not_compared_with_the_dob_prediction(faulty_report):
    _, data, text, _ = faulty_report
    run = next(s for s in data['runs'] if s['label'] == 'sine_disturbance/pid_dob')
    predicted = run['predicted']['disturbance']
    numbers = [v for v in (*predicted.values(), *predicted['periodic'].values())
               if not isinstance(v, (dict, list))]
    assert numbers and all(value == 'nan' for value in numbers), \
        f"predicted values of the tripped run are still given: {predicted}"
    sine_claims = [c for c in data['claims'] if c['experiment'] == 'sine_disturbance']
    assert sine_claims and all(c['verdict'] == 'not applicable' for c in sine_claims), \
        f"claims on the tripped run: {[(c['id'], c['verdict']) for c in sine_claims]}"
    assert all('DOB switched off at' in c['measured']['text'] for c in sine_claims), \
        'a claim on the tripped run does not say why it is not applicable'
    others = [c for c in data['claims']
              if c['experiment'] in ('step_disturbance', 'sine_tracking')]
    assert others and all(c['verdict'] in ('supported', 'not supported') for c in others), \
        f"claims on the runs that did not trip lost their verdict: {others}"
    healthy = next(s for s in data['runs'] if s['label'] == 'sine_disturbance/pid')
    amplitude = healthy['predicted']['disturbance']['periodic']['amplitude']
    assert isinstance(amplitude, float) and math.isfinite(amplitude), \
        f'the healthy PID run lost its prediction: {amplitude!r}'
