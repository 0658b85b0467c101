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
The timing of each run: the realtime plant's statistics from the bag, and whether they hold.

A realtime run's bag holds the plant's start-up self-check and end-of-run
statistics (:mod:`dob_servo.bag.plant_stats`). :func:`timing_section` reports
them and flags the run as untrustworthy by the rule of
:func:`dob_servo.core.timing_rules.timing_verdict` (more than 1 % of the periods
missed, or a command age p99 beyond what the design tolerates). A lockstep run
needs none (its timing is exact); a bag without the record (an older recorder,
or a plant that did not finish) is reported as such and not flagged.
"""

from dob_servo.core.timing_rules import MISSED_PERCENT_LIMIT, timing_verdict
from dob_servo.core.timing_rules import tolerated_command_age

__all__ = ['RULE', 'timing_section', 'timing_text']

#: The rule, in the report's words.
RULE = (f'a realtime run is flagged when more than {MISSED_PERCENT_LIMIT:g} % of its periods '
        'were missed or its command age p99 exceeds what its design tolerates (the '
        'commanded DOB 1 period: it diverges from 2; PID and the applied-input DOB 3)')

_RUN_FIELDS = ('missed_periods', 'missed_percent', 'command_age_p50_periods',
               'command_age_p99_periods', 'command_age_max_periods', 'period_error_p99_ms',
               'steps_without_command', 'scheduling', 'cpu_latency')


def _recorded(run, node, name, default=None):
    nodes = run.parameters.nodes if run.parameters is not None else {}
    return nodes.get(node, {}).get(name, default)


def timing_section(run):
    """
    Return the timing of a run (a JSON-able dict).

    Returns
    -------
    dict
        ``mode`` (``lockstep``, ``realtime`` or ``unknown``), ``recorded`` (the bag
        holds the plant's statistics), ``note``, ``untrustworthy`` (the reasons;
        empty: trustworthy or nothing to judge), and for a realtime run with
        statistics ``run`` (missed periods, command age, period error),
        ``self_check`` (host, timer floor, round trip, CPU latency request) and
        ``tolerated_command_age`` (periods).

    """
    stats = run.plant_stats or {}
    mode = _recorded(run, '/plant', 'mode') or stats.get('run', {}).get('mode') or \
        ('realtime' if stats else 'unknown')
    section = {'mode': mode, 'recorded': bool(stats), 'untrustworthy': []}
    if not stats:
        section['note'] = {'lockstep': 'lockstep: exact',
                           'realtime': 'realtime, no statistics in the bag (an older recorder, '
                                       'or the plant did not finish)'}.get(
                                           mode, 'no timing statistics in the bag')
        return section
    check = stats.get('self_check') or stats.get('run', {}).get('self_check') or {}
    trip = check.get('round_trip') or {}
    floor = check.get('timer_floor') or {}
    section['self_check'] = {
        'host': check.get('host'), 'cpu_latency_held': check.get('cpu_latency_held'),
        'timer_floor_p99_ms': floor.get('period_error_p99_ms'),
        'round_trip_p50_ms': trip.get('round_trip_p50_ms'),
        'round_trip_p99_ms': trip.get('round_trip_p99_ms'),
        'round_trip_pairs': trip.get('pairs'), 'problems': check.get('problems', [])}
    dob_input = _recorded(run, '/controller', 'dob.input', 'commanded')
    section['tolerated_command_age'] = tolerated_command_age(run.dob, dob_input)
    if 'run' not in stats:
        section['note'] = 'the plant did not finish: no end-of-run statistics'
        section['untrustworthy'] = ['no end-of-run statistics (the plant did not finish)']
        return section
    section['run'] = {name: stats['run'].get(name) for name in _RUN_FIELDS}
    section['untrustworthy'] = timing_verdict(stats['run'], run.dob, dob_input)
    section['note'] = ('realtime: UNTRUSTWORTHY' if section['untrustworthy']
                       else 'realtime: within the rule')
    return section


def timing_text(section):
    """Return one line on a run's timing for the report (statistics, flag and reasons)."""
    run = section.get('run')
    if run is None:
        return section['note'] + (': ' + '; '.join(section['untrustworthy'])
                                  if section['untrustworthy'] else '')
    check = section['self_check']
    host = check.get('host') or {}

    def number(value, unit='', digits=3):
        return 'n/a' if value is None else f'{value:.{digits}g}{unit}'

    text = (f"missed {run['missed_periods']} periods ({number(run['missed_percent'], ' %')}), "
            f"command age p50/p99/max {number(run['command_age_p50_periods'])}/"
            f"{number(run['command_age_p99_periods'])}/{number(run['command_age_max_periods'])}"
            f" periods (tolerated {section['tolerated_command_age']}), round trip "
            f"{number(check['round_trip_p50_ms'], ' ms')} median, timer floor p99 "
            f"{number(check['timer_floor_p99_ms'], ' ms')}, CPU latency request "
            f"{'held' if check['cpu_latency_held'] else 'not held'}; host "
            f"{host.get('host', '?')}, {host.get('nproc', '?')} CPUs, load "
            f"{host.get('load_average', '?')}")
    if section['untrustworthy']:
        return '**UNTRUSTWORTHY** (' + '; '.join(section['untrustworthy']) + '): ' + text
    return text
