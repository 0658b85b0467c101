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
The realtime plant's statistics reach the bag and the report; lockstep bags stay without them.

``scripts/run_experiment.sh sine_disturbance pid_dob OUT realtime`` (2 s) with the
real nodes and the recorder: the bag holds the plant's self-check and run
statistics (``dob_servo.plant_stats``), equal to what the plant counted (its
steps, the 200-period timer floor, this host's name), the plant warned once
exactly when its self-check found the period cannot be met, and the report shows
the statistics and flags the run exactly when the rule says so. A lockstep run
of the same script has no such record.
"""

import json
import socket

from dob_servo.bag.plant_stats import read_plant_stats
from dob_servo.core.timing_rules import timing_verdict
from dob_servo.report import cli
from dob_servo.runtime.host_probe import TIMER_FLOOR_PERIODS
import pytest
from ros_helpers import REPO, run_executable, VENV

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
DURATION = 2.0


def _run(work, mode):
    bag = work / mode
    code, stdout, err = run_executable(
        'bash', [str(RUN_EXPERIMENT), 'sine_disturbance', 'pid_dob', str(bag), mode],
        timeout=300.0, DOB_SERVO_VENV=str(VENV), DOB_SERVO_PLANT_ARGS=f'-p duration:={DURATION}')
    log = (work / f'{mode}.log').read_text(encoding='utf-8', errors='replace')
    assert code == 0, f'run_experiment.sh ({mode}) failed ({code}):\n{stdout}\n{err}\n{log}'
    return bag, log


@pytest.fixture(scope='module')
def realtime_run(tmp_path_factory):
    """Record a 2-s realtime run; return (bag, log)."""
    return _run(tmp_path_factory.mktemp('stats'), 'realtime')


def test_bag_holds_the_plant_statistics(realtime_run):
    bag, log = realtime_run
    stats = read_plant_stats(str(bag))
    assert stats is not None, f'no dob_servo.plant_stats record in the bag:\n{log}'
    assert sorted(stats) == ['run', 'self_check'], f'kinds: {sorted(stats)}'
    run, check = stats['run'], stats['self_check']
    steps = int(round(DURATION / 0.001))
    assert run['steps'] == steps, f"steps {run['steps']} != {steps}"
    assert run['mode'] == 'realtime', f"mode {run['mode']}"
    for name in ('missed_periods', 'missed_percent', 'command_age_p99_periods'):
        assert name in run, f'{name} missing from the run statistics: {sorted(run)}'
    assert check['timer_floor']['periods'] == TIMER_FLOOR_PERIODS, f'floor: {check}'
    assert check['host']['host'] == socket.gethostname(), f"host: {check['host']}"
    assert check['round_trip']['pairs'] > 0, f"no round trip measured: {check['round_trip']}"
    assert run['self_check'] == check, 'the run statistics carry another self-check'
    warnings = log.count('period cannot be met on this host')
    assert warnings == (1 if check['problems'] else 0), \
        f"{warnings} warnings for problems {check['problems']}:\n{log}"


def test_report_shows_and_flags_by_the_rule(realtime_run, tmp_path):
    bag, _ = realtime_run
    assert cli.main([str(bag), '--out', str(tmp_path / 'r')]) == 0
    data = json.loads((tmp_path / 'r' / 'report.json').read_text())
    timing = data['runs'][0]['timing']
    stats = read_plant_stats(str(bag))['run']
    expected = timing_verdict(stats, True, 'applied')  # run_experiment.sh realtime: applied
    assert timing['untrustworthy'] == expected, f'report {timing}, rule {expected}'
    assert timing['run']['command_age_p99_periods'] == stats['command_age_p99_periods'], \
        f'report {timing}'
    assert '## Realtime timing' in (tmp_path / 'r' / 'report.md').read_text(), \
        'no timing section in report.md'


def test_lockstep_bag_has_no_statistics(tmp_path):
    bag, log = _run(tmp_path, 'lockstep')
    assert read_plant_stats(str(bag)) is None, f'a lockstep bag with plant statistics:\n{log}'
