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
The tables of README.md, docs/PERFORMANCE.md and docs/DELAY.md are bench/tables.py's.

A committed table that differs from what the script makes from bench/results/*.json
fails here, and so does a plausibility rule that lets a broken run through: each rule
is given a run that breaks it (numbers of the withdrawn netns rows among them) and
must refuse it, naming the numbers, and a good run must pass every rule.
"""

import copy
import pathlib
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'bench'))

import tables  # noqa: E402, I100

#: The offline applied-input DOB amplitude at zero delay (rad), bench/results/delay.json.
DOB_ZERO_DELAY = 0.005027156779285047


def good_run(controller):
    """Return a plausible run of `controller` at 0 ms (the fields bench_netem.py keeps)."""
    amplitude = {'pid': 0.340, 'pid_dob': 0.00514}[controller]
    offline = {'pid': 0.33983, 'pid_dob': DOB_ZERO_DELAY}[controller]
    return {'amplitude_rad': amplitude, 'fit_residual_rad': 1e-4, 'max_abs_y_rad': 0.4,
            'disturbance_amplitude_V': 2.99, 'disturbance_expected_V': 3.0,
            'plant_states': 8000, 'steps': 8000, 'steps_expected': 8000,
            'plant_faults': {'watchdog': 0}, 'controller_faults': {'saturated_steps': 0},
            'offline_amplitude_rad': offline, 'offline_delay_steps': 0}


def test_committed_tables_are_what_the_script_makes():
    """Every generated table in the docs equals the script's output from the JSON."""
    stale = [str(pathlib.Path(path).relative_to(REPO))
             for path, (committed, made) in tables.generate().items() if committed != made]
    assert stale == [], f'{stale} stale: run `python bench/tables.py` and commit the result'


def test_check_exits_zero_on_the_committed_docs():
    """``python bench/tables.py --check`` (the documented command) passes on the commit."""
    proc = subprocess.run([sys.executable, str(REPO / 'bench' / 'tables.py'), '--check'],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, f'tables.py --check: {proc.returncode}\n{proc.stderr}'


@pytest.mark.parametrize('controller', ['pid', 'pid_dob'])
def test_a_plausible_run_passes_every_rule(controller):
    problems = tables.run_problems(good_run(controller), controller, DOB_ZERO_DELAY)
    assert problems == [], f'a plausible {controller} run was refused: {problems}'


BROKEN = [
    # (name, controller, changes, words the reason must contain)
    ('disturbance too small', 'pid_dob', {'disturbance_amplitude_V': 0.94},
     ['did not reach the plant', '0.94 V']),
    ('disturbance 5.1 % too large', 'pid', {'disturbance_amplitude_V': 3.153},
     ['did not reach the plant', '3.153 V']),
    ('plant states missing', 'pid', {'plant_states': 5954}, ['states are missing', '5954']),
    ('steps short of the experiment', 'pid_dob', {'plant_states': 7990, 'steps': 7990},
     ['states are missing', '7990', '8000 expected']),
    ('PID alone 0.1072 rad at 11 steps (the 5-ms row)', 'pid',
     {'amplitude_rad': 0.1072, 'offline_amplitude_rad': 0.349, 'offline_delay_steps': 11},
     ['PID alone 0.1072 rad', 'offline 0.349 rad', '11 steps']),
    ('PID alone 21 % high', 'pid', {'amplitude_rad': 1.21 * 0.33983}, ['outside +-20 %']),
    ('DOB 0.001471 rad at 0 ms (the 230x row)', 'pid_dob', {'amplitude_rad': 0.001471},
     ['0.001471 rad', 'more than 10 % better', '0.005027']),
    ('a sanity field absent', 'pid', {'disturbance_amplitude_V': None},
     ['no sanity field disturbance_amplitude_V']),
    ('a bag without states after 4 s', 'pid_dob',
     {'sanity_error': 'periods must be a positive integer, got -3'},
     ['no sanity fields', 'got -3']),
]


@pytest.mark.parametrize('name, controller, changes, words', BROKEN,
                         ids=[case[0] for case in BROKEN])
def test_each_rule_refuses_its_broken_run(name, controller, changes, words):
    run = good_run(controller)
    for key, value in changes.items():
        if value is None:
            del run[key]
        else:
            run[key] = value
    problems = tables.run_problems(run, controller, DOB_ZERO_DELAY)
    assert len(problems) == 1, f'{name}: expected one broken rule, got {problems}'
    for word in words:
        assert word in problems[0], f'{name}: {word!r} not in the reason {problems[0]!r}'


def test_rule_edges_are_inclusive():
    """Exactly 5 % off the disturbance, exactly 20 % off offline, exactly 10 % better pass."""
    pid = dict(good_run('pid'), disturbance_amplitude_V=2.85,
               amplitude_rad=0.8 * 0.33983)
    assert tables.run_problems(pid, 'pid', DOB_ZERO_DELAY) == [], 'edges must pass (pid)'
    dob = dict(good_run('pid_dob'), amplitude_rad=0.9 * DOB_ZERO_DELAY)
    assert tables.run_problems(dob, 'pid_dob', DOB_ZERO_DELAY) == [], 'edge must pass (dob)'


def test_a_cell_with_one_broken_run_or_two_repeats_is_refused_by_name():
    runs = {'pid': [good_run('pid') for _ in range(3)],
            'pid_dob': [good_run('pid_dob') for _ in range(3)]}
    tables.refuse_implausible('netem.json, 0 ms one way', runs, DOB_ZERO_DELAY)
    broken = copy.deepcopy(runs)
    broken['pid_dob'][1]['amplitude_rad'] = 0.001471
    with pytest.raises(tables.FigureRefused, match=r'netem.json, 0 ms one way: pid_dob run 1: '
                                                   r'DOB 0.001471 rad'):
        tables.refuse_implausible('netem.json, 0 ms one way', broken, DOB_ZERO_DELAY)
    short = copy.deepcopy(runs)
    short['pid'].pop()
    with pytest.raises(tables.FigureRefused, match='pid: 2 repeats, at least 3 needed'):
        tables.refuse_implausible('netem.json, 0 ms one way', short, DOB_ZERO_DELAY)


def test_provenance_is_required():
    meta = {'host': 'vm', 'kernel': '6.18', 'cpu_model': 'AMD EPYC', 'date': '2026-12-18',
            'commit': 'a' * 40}
    assert tables.check_provenance('x.json', {'provenance': meta}) == meta, 'complete'
    with pytest.raises(tables.FigureRefused, match='x.json: no provenance'):
        tables.check_provenance('x.json', {})
    with pytest.raises(tables.FigureRefused, match='x.json: provenance lacks cpu_model'):
        tables.check_provenance('x.json', {'provenance': {k: v for k, v in meta.items()
                                                          if k != 'cpu_model'}})
    with pytest.raises(tables.FigureRefused, match='commit is null'):
        tables.check_provenance('x.json', {'provenance': dict(meta, commit=None)})
    legacy = dict(meta, commit=None, recorded=False)
    assert tables.check_provenance('x.json', {'provenance': legacy}) == legacy, \
        'a file that says it predates the provenance may leave fields null'


def test_markers_must_be_there_once():
    text = 'a\n<!-- generated by bench/tables.py: t -->\nold\n<!-- end generated: t -->\nb\n'
    assert tables.replace_between_markers(text, 't', 'new') == \
        'a\n<!-- generated by bench/tables.py: t -->\nnew\n<!-- end generated: t -->\nb\n', \
        'only the lines between the markers change'
    with pytest.raises(tables.FigureRefused, match='table u: needs one line'):
        tables.replace_between_markers(text, 'u', 'new')


def test_median_range():
    assert tables.median_range([3, 1, 2, 10]) == {'median': 2.5, 'min': 1.0, 'max': 10.0,
                                                  'n': 4}, 'median of an even count'
