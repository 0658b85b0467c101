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
The host check: timer-floor and round-trip statistics, the plant's warning, the report's flag.

Reference values are worked by hand from the definitions (missed periods
sum(max(round(period / dt) - 1, 0)), percentiles of numpy's linear rule over
values chosen so that it is exact). The report's flag is checked on synthetic
bags (offline simulator results) carrying good and bad plant statistics.
"""

import json

from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.core.timing_rules import host_stall, period_problems, round_trip_statistics
from dob_servo.core.timing_rules import timer_floor_statistics, timing_verdict, witness_saw
from dob_servo.report import cli
from dob_servo.report.synthetic import write_result_bag
from dob_servo.runtime.host_probe import timer_floor_in_thread
import pytest

DT_NS = 1_000_000


def test_timer_floor_statistics_by_hand():
    periods = [DT_NS] * 97 + [3 * DT_NS, 1_400_000, 1_600_000]
    stats = timer_floor_statistics(periods, DT_NS)
    # round(3) - 1 = 2, round(1.4) - 1 = 0, round(1.6) - 1 = 1.
    assert stats['missed_periods'] == 3, f'missed: {stats}'
    assert stats['missed_percent'] == pytest.approx(3.0), f'missed %: {stats}'
    assert stats['period_error_max_ms'] == pytest.approx(2.0), f'max: {stats}'
    assert stats['period_error_p50_ms'] == pytest.approx(0.0), f'p50: {stats}'
    assert stats['periods'] == 100, f'periods: {stats}'


def test_a_stall_is_the_hosts_only_when_a_witness_saw_it():
    ms = 1_000_000
    # A stall 100..200 ms; gaps as stall_probe prints them: [end_ns, length_ms].
    start, end = 100 * ms, 200 * ms
    assert witness_saw([[190 * ms, 80.0]], start, end), '80 of 100 ms covered: seen'
    assert witness_saw([[150 * ms, 50.0]], start, end), 'exactly half covered: seen'
    assert not witness_saw([[149 * ms, 49.0]], start, end), '49 of 100 ms: not seen'
    # Two gaps of 30 ms inside and one outside: 60 ms of 100 covered.
    assert witness_saw([[130 * ms, 30.0], [200 * ms, 30.0], [400 * ms, 100.0]], start, end), \
        'gaps add up: 60 of 100 ms'
    # A gap longer than the stall covers only the stall's span.
    assert witness_saw([[500 * ms, 450.0]], start, end), 'a gap around the stall'
    assert not witness_saw([[100 * ms, 60.0]], start, end), 'a gap that ends at the start'
    assert not witness_saw([[190 * ms, 80.0]], start, start), 'an empty span is never seen'
    assert host_stall({0: [], 1: [[190 * ms, 80.0]]}, start, end), 'one witness is enough'
    assert not host_stall({0: [[130 * ms, 30.0]], 1: [[200 * ms, 30.0]]}, start, end), \
        'each witness covers 30 %: shares of different witnesses do not add'
    assert not host_stall({}, start, end), 'no witness, no host stall'


def test_round_trip_statistics_by_hand():
    stats = round_trip_statistics([1_000_000, 2_000_000, 3_000_000])
    assert stats == pytest.approx({'pairs': 3, 'round_trip_p50_ms': 2.0,
                                   'round_trip_p99_ms': 2.98, 'round_trip_max_ms': 3.0}), \
        f'round trip: {stats}'
    assert round_trip_statistics([]) == {'pairs': 0}, 'no pairs: no percentiles'


def test_warning_names_the_round_trip_and_the_age():
    floor = timer_floor_statistics([DT_NS] * 200, DT_NS)
    slow = round_trip_statistics([1_170_000] * 100)
    problems = period_problems(floor, slow, DT_NS)
    assert len(problems) == 1, f'one problem expected: {problems}'
    assert 'round trip to the controller 1.17 ms' in problems[0], problems[0]
    assert 'longer than the 1.00 ms period' in problems[0], problems[0]
    assert 'at least 2 periods old' in problems[0], problems[0]
    fast = round_trip_statistics([400_000] * 100)
    assert period_problems(floor, fast, DT_NS) == [], 'a 0.4 ms round trip meets 1 ms'
    assert 'unknown' in ' '.join(period_problems(floor, {'pairs': 0}, DT_NS)), \
        'no pair measured must be said'
    stalled = timer_floor_statistics([DT_NS] * 98 + [5 * DT_NS] * 2, DT_NS)
    assert 'timer floor' in ' '.join(period_problems(stalled, fast, DT_NS)), \
        'a timer floor p99 at the period must be said'


@pytest.mark.parametrize('stats, dob, dob_input, flagged', [
    ({'missed_percent': 0.05, 'command_age_p99_periods': 1.0}, True, 'commanded', False),
    ({'missed_percent': 0.05, 'command_age_p99_periods': 2.0}, True, 'commanded', True),
    ({'missed_percent': 0.05, 'command_age_p99_periods': 2.0}, True, 'applied', False),
    ({'missed_percent': 0.05, 'command_age_p99_periods': 4.0}, True, 'applied', True),
    ({'missed_percent': 0.05, 'command_age_p99_periods': 3.0}, False, 'commanded', False),
    ({'missed_percent': 1.5, 'command_age_p99_periods': 1.0}, True, 'applied', True),
    ({'steps': 100}, True, 'applied', True),  # no command ever arrived
])
def test_timing_verdict(stats, dob, dob_input, flagged):
    reasons = timing_verdict(stats, dob, dob_input)
    assert bool(reasons) == flagged, f'{stats}, dob={dob} {dob_input}: {reasons}'


def test_timer_floor_burst_runs_the_asked_periods():
    stats = timer_floor_in_thread(20, DT_NS)
    assert stats['periods'] == 20, f'burst: {stats}'
    assert stats['scheduling'], f'no scheduling named: {stats}'


def _stats(age_p99, missed_percent):
    check = {'host': {'host': 'testhost', 'nproc': 2, 'load_average': [0.5, 0.5, 0.5]},
             'timer_floor': {'periods': 200, 'period_error_p99_ms': 0.03},
             'round_trip': {'pairs': 200, 'round_trip_p50_ms': 0.4, 'round_trip_p99_ms': 0.8},
             'cpu_latency_held': True, 'problems': []}
    run = {'mode': 'realtime', 'steps': 8000, 'missed_periods': int(80 * missed_percent),
           'missed_percent': missed_percent, 'command_age_p50_periods': 1.0,
           'command_age_p99_periods': age_p99, 'command_age_max_periods': 9,
           'period_error_p99_ms': 0.05, 'steps_without_command': 0, 'self_check': check}
    return {'self_check': check, 'run': run}


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Write a pid and a pid_dob run of sine_disturbance; the pid_dob bag with bad timing."""
    work = tmp_path_factory.mktemp('timing')
    paths = {}
    for variant, stats in (('pid', _stats(1.0, 0.05)), ('pid_dob', _stats(5.0, 2.0)),
                           ('plain', None)):
        result = simulate(paper_experiment('sine_disturbance',
                                           'pid' if variant == 'plain' else variant))
        paths[variant] = work / variant
        write_result_bag(result, str(paths[variant]), plant_stats=stats)
    return work, paths


def test_report_flags_bad_timing(bags):
    work, paths = bags
    out = work / 'report'
    assert cli.main([str(paths['pid']), str(paths['pid_dob']), '--out', str(out)]) == 0
    data = json.loads((out / 'report.json').read_text())
    timing = {s['label']: s['timing'] for s in data['runs']}
    assert timing['pid']['untrustworthy'] == [], f"good timing flagged: {timing['pid']}"
    reasons = ' '.join(timing['pid_dob']['untrustworthy'])
    assert '2.00 % of the periods missed' in reasons, f'missed not flagged: {reasons}'
    assert 'command age p99 5 periods, above the 1' in reasons, f'age not flagged: {reasons}'
    (entry,) = [c for c in data['comparisons'] if 'untrustworthy' in c]
    assert list(entry['untrustworthy']) == ['pid_dob'], f'comparison: {entry}'
    text = (out / 'report.md').read_text()
    assert '## Realtime timing' in text, 'no timing section'
    assert '**Untrustworthy timing:** `pid_dob`' in text, 'comparison not flagged in report.md'
    assert 'round trip 0.4 ms median' in text and 'host testhost, 2 CPUs' in text, \
        'statistics not shown in report.md'
    assert text.count('UNTRUSTWORTHY') >= 2, 'flag missing in the timing section or runs table'


def test_report_without_statistics(bags):
    work, paths = bags
    out = work / 'plain_report'
    assert cli.main([str(paths['plain']), '--out', str(out)]) == 0
    data = json.loads((out / 'report.json').read_text())
    timing = data['runs'][0]['timing']
    assert timing == {'mode': 'unknown', 'recorded': False, 'untrustworthy': [],
                      'note': 'no timing statistics in the bag'}, f'timing: {timing}'
    assert '## Realtime timing' not in (out / 'report.md').read_text(), \
        'a timing section without statistics'
