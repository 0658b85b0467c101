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
A fault is never an exit 0 (issue 19 req 2): scripts/run_experiment.sh on a run that trips.

The paper's DOB with 3 steps of command delay at the plant diverges, and the
controller's supervisor switches it off. The run goes on (PID alone) and
ends, but the script must exit with ``EXIT_RUN_FAULT`` (5), and its last line
must name the fault, the node and the time of the trip, which the bag's
``/servo/controller_state`` shows independently (its first step with
``supervisor_fault`` set).
"""

import re
import subprocess

from dob_servo.bag.series import load_states
from dob_servo.runtime.node import EXIT_RUN_FAULT
from dob_servo.wire.topics import CONTROLLER_STATE_FIELDS
import numpy as np
import pytest

from ros_helpers import node_env, PATIENCE, REPO

#: Every test runs the servo nodes as processes for seconds.
pytestmark = [pytest.mark.ros, pytest.mark.slow]
LAST_LINE = re.compile(r'^run_experiment\.sh: fault \(exit 5\): node (\w+) at t=([0-9.]+) s: '
                       r'(.*)$')


def test_supervisor_trip_is_exit_5_naming_fault_node_and_time(tmp_path):
    params = tmp_path / 'delay3.yaml'
    params.write_text('/plant:\n  ros__parameters:\n    duration: 1.5\n    command_delay: 3\n')
    bag = tmp_path / 'run'
    done = subprocess.run(['bash', str(REPO / 'scripts' / 'run_experiment.sh'),
                           '--params-file', str(params), 'sine_disturbance', 'pid_dob',
                           str(bag)], env=node_env(), capture_output=True, text=True,
                          timeout=PATIENCE * 4)
    log = (tmp_path / 'run.log').read_text(encoding='utf-8')
    assert done.returncode == EXIT_RUN_FAULT, \
        f'exit {done.returncode} after a supervisor trip, wanted {EXIT_RUN_FAULT}:\n' \
        f'{done.stdout}\n{done.stderr}\n{log}'
    last = done.stderr.strip().splitlines()[-1]
    match = LAST_LINE.match(last)
    assert match, f'the last line does not name fault, node and time: {last!r}'
    node, t_line, what = match.group(1), float(match.group(2)), match.group(3)
    assert node == 'controller' and 'DOB switched off' in what, \
        f'the last line names {node!r}: {what!r}, wanted the controller\'s DOB switch-off'
    states = load_states(str(bag)).controller
    tripped = np.flatnonzero(states['supervisor_fault'] > 0)
    assert tripped.size, f'no supervisor fault in the bag: {CONTROLLER_STATE_FIELDS}'
    t_bag = float(states['t'][tripped[0]])
    assert abs(t_line - t_bag) <= 0.5e-3, \
        f'the last line says t={t_line} s, the bag\'s first tripped state is at {t_bag} s'
    assert (bag / 'metadata.yaml').is_file(), 'the bag of the faulty run is not finalised'
