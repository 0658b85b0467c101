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
import math
import os
import re
import subprocess

from dob_servo.bag.series import load_run
import numpy as np
import pytest

import ros_helpers
from ros_helpers import CpuHogs, PATIENCE, REPO

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
#: Steps of the 4-s run at 1 kHz.
STEPS = 4000
#: Periods of command age beyond the host's own round trip (p99 of the plant's
#: self-check, in periods, rounded up) the composed loop may reach at p99 idle.
COMPOSED_AGE_MARGIN = 2
#: The answered share of joint states must reach this fraction of what the host's
#: round trip allows (1 where the median round trip is under a period, dt / round
#: trip where it is longer: one answer per round trip).
ANSWERED_SHARE = 0.5


#: Joint states of the run's end that may miss the controller (the plant ends first).
UNSEEN_AT_END = 20


def controller_summary(log):
    """Return (steps, skipped_joint_states) from the controller's closing summary."""
    match = re.search(
        r"\[controller\] (\d+) steps; faults \{[^}]*'skipped_joint_states': (\d+)", log)
    assert match, f'no controller summary with skipped_joint_states in the log:\n{log}'
    return int(match.group(1)), int(match.group(2))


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
    stats = json.loads(stats_file.read_text(encoding='utf-8'))
    round_trip = stats['self_check']['round_trip']
    period_ms = 1.0
    seen, skipped = controller_summary(log)
    # Every joint state seen is answered (a controller state in the bag) or skipped and counted.
    assert seen >= STEPS - UNSEEN_AT_END, \
        f'the controller saw {seen} of {STEPS} joint states:\n{said}'
    assert t.size + skipped == seen, (
        f'{t.size} controller states + {skipped} skipped joint states != {seen} seen:\n{said}')
    allowed = min(1.0, period_ms / round_trip['round_trip_p50_ms'])
    assert t.size >= ANSWERED_SHARE * allowed * STEPS, (
        f"{t.size} of {STEPS} joint states answered; the host's round trip "
        f"{round_trip['round_trip_p50_ms']:.3f} ms (median, same run) allows "
        f'{allowed:.0%}, the test asks {ANSWERED_SHARE:.0%} of that:\n{said}')
    assert np.all(np.isfinite(y)), 'non-finite y in a composed realtime run'
    worst = float(np.max(np.abs(y[t >= 1.0])))
    assert worst < 0.1, \
        f'|y| reached {worst:.3g} rad past 1 s in the composed realtime loop:\n{said}'
    age = stats['command_age_p99_periods']
    if hogs:
        print(f'two CPU hogs: command age p99 {age} periods')
        return
    bound = math.ceil(round_trip['round_trip_p99_ms'] / period_ms) + COMPOSED_AGE_MARGIN
    load = os.getloadavg()[0]
    assert age <= bound, (
        f'command age p99 {age} periods > {bound} (the self-check round trip p99 '
        f"{round_trip['round_trip_p99_ms']:.3f} ms + {COMPOSED_AGE_MARGIN}; counts "
        f"{stats['command_age_counts']}, load average {load:.1f}):\n{said}")
