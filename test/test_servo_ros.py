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
The composed loop ``servo`` in realtime: four nodes in one process, control path by direct call.

The run goes through ``scripts/run_experiment.sh --composed`` with the
recorder (real processes over DDS) and is read back from its bag and the
plant's ``stats_file``. Composed lockstep against the offline simulator and the
runtime parameters of the composed /controller: ``test_nodes_ros.py``.
"""

import json
import os
import subprocess

from dob_servo.bag.series import load_run
import numpy as np
import pytest

import ros_helpers
from ros_helpers import CpuHogs, PATIENCE, REPO

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
#: Periods of command age the composed realtime loop may reach at p99 on an idle host:
#: 0 is the answer within the period; a busy host delays some answers by a period or two.
COMPOSED_AGE_P99 = 3


@pytest.mark.parametrize('hogs', [0, pytest.param(2, marks=pytest.mark.stress)],
                         ids=['idle', 'two CPU hogs'])
def test_composed_realtime_with_recorder_stays_bounded_and_answers_in_time(tmp_path, hogs):
    """
    run_experiment.sh --composed ... realtime: |y| < 0.1 rad past 1 s, command age p99.

    Idle and with two CPU-bound processes of the test competing for both CPUs
    (killed by their PIDs); the command age bound holds on the idle host only.
    """
    override = tmp_path / 'short.yaml'
    override.write_text('/plant:\n  ros__parameters:\n    duration: 4.0\n', encoding='utf-8')
    stats_file = tmp_path / 'plant_stats.json'
    bag = tmp_path / 'bag'
    env = ros_helpers.node_env(DOB_SERVO_PLANT_ARGS=f'-p stats_file:={stats_file}')
    with CpuHogs(hogs):
        result = subprocess.run(
            ['bash', str(REPO / 'scripts' / 'run_experiment.sh'), '--composed', '--params-file',
             str(override), 'sine_disturbance', 'pid_dob', str(bag), 'realtime'],
            env=env, capture_output=True, text=True, timeout=4 * PATIENCE)
    log = (tmp_path / 'bag.log').read_text(encoding='utf-8', errors='replace') \
        if (tmp_path / 'bag.log').exists() else ''
    assert result.returncode == 0, \
        f'run_experiment.sh --composed failed:\n{result.stdout}{result.stderr}\n{log}'
    assert 'composed' in result.stdout, f'not a composed run:\n{result.stdout}'
    said = '\n'.join(line for line in log.splitlines()
                     if 'supervisor' in line or 'faults' in line or 'self-check' in line)
    run = load_run(bag)
    t, y = np.asarray(run.controller['t']), np.asarray(run.controller['y'])
    assert t.size > 3000, f'{t.size} controller states in the bag of a 4-s run:\n{said}'
    assert np.all(np.isfinite(y)), 'non-finite y in a composed realtime run'
    worst = float(np.max(np.abs(y[t >= 1.0])))
    assert worst < 0.1, \
        f'|y| reached {worst:.3g} rad past 1 s in the composed realtime loop:\n{said}'
    stats = json.loads(stats_file.read_text(encoding='utf-8'))
    if hogs:
        print(f"two CPU hogs: command age p99 {stats['command_age_p99_periods']} periods")
        return
    age = stats['command_age_p99_periods']
    load = os.getloadavg()[0]
    assert age <= COMPOSED_AGE_P99, (
        f'command age p99 {age} periods > {COMPOSED_AGE_P99} (counts '
        f"{stats['command_age_counts']}, load average {load:.1f}):\n{said}")
