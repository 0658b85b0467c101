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
The params files under config/ carry the paper's design of dob_servo.core.paper.

Each file is read with the package's own loader (``load_params_file``), one file
at a time, so that a value is checked where it is written.
"""

from dob_servo.core import paper
from dob_servo.core.config import config_dir, load_params_file, merge_params_files
import pytest

CONFIG = config_dir()

#: paper.yaml: node -> {parameter: value of the paper module}.
PAPER_YAML = {
    '**': {'sample_time': paper.PAPER_SAMPLE_TIME},
    'plant': {
        'model.num': list(paper.PAPER_PLANT_NUM),
        'model.den': list(paper.PAPER_PLANT_DEN),
        'duration': paper.PAPER_DURATION,
    },
    'controller': {
        'kp': paper.PAPER_KP,
        'ki': paper.PAPER_KI,
        'kd': paper.PAPER_KD,
        'derivative_filter_time': paper.SERVO_DERIVATIVE_FILTER_TIME,
        'dob.tau': paper.PAPER_TAU,
        'dob.order': paper.PAPER_ORDER,
        'dob.relative_degree': paper.PAPER_RELATIVE_DEGREE,
        'nominal.num': list(paper.PAPER_NOMINAL_NUM),
        'nominal.den': list(paper.PAPER_NOMINAL_DEN),
    },
}

#: Settings every node shares: written once, in paper.yaml's /** section.
SHARED = ('sample_time',)


def assert_values(path, params, expected):
    """Every expected key is in the file's section with exactly the paper's value."""
    for node, values in expected.items():
        section = params.get(node)
        assert section is not None, f'{path.name}: no /{node} section'
        for key, value in values.items():
            assert key in section, f'{path.name}: /{node} has no {key}'
            assert section[key] == value, \
                f'{path.name}: /{node} {key} = {section[key]!r}, the paper module has {value!r}'


def test_paper_yaml_is_the_paper_module():
    """config/paper.yaml: P(s), Pn(s), the PID gains, Q(s) of eq. (13) and dt."""
    path = CONFIG / 'paper.yaml'
    assert_values(path, load_params_file(path), PAPER_YAML)


def test_shared_settings_are_written_once():
    """sample_time is in /** only: no node section of any config file repeats it."""
    for path in sorted(CONFIG.rglob('*.yaml')):
        for node, params in load_params_file(path).items():
            if node == '**':
                continue
            repeated = sorted(set(SHARED) & set(params))
            assert not repeated, f'{path.name}: /{node} repeats {repeated} (set it in /**)'
    merged = merge_params_files([CONFIG / 'paper.yaml'])
    for node, params in merged.items():
        value = params.get('sample_time')
        assert value == paper.PAPER_SAMPLE_TIME, \
            f'/{node} does not get the paper sample time from /**: {value}'


@pytest.mark.parametrize('variant', sorted(paper.PAPER_CONTROLLERS))
def test_controller_files_are_the_paper_module(variant):
    """config/controllers/<variant>.yaml: the DOB compensates only for pid_dob."""
    path = CONFIG / 'controllers' / f'{variant}.yaml'
    expected = {'controller': {'dob.enabled': paper.PAPER_CONTROLLERS[variant]}}
    assert_values(path, load_params_file(path), expected)


def test_every_controller_file_is_a_paper_controller():
    """No params file of a controller that the paper module does not know."""
    names = sorted(p.stem for p in (CONFIG / 'controllers').glob('*.yaml'))
    assert names == sorted(paper.PAPER_CONTROLLERS), \
        f'config/controllers has {names}, the paper module {sorted(paper.PAPER_CONTROLLERS)}'


@pytest.mark.parametrize('experiment', sorted(paper.PAPER_EXPERIMENTS))
def test_experiment_files_are_the_paper_module(experiment):
    """config/experiments/<name>.yaml: duration and the two signals, key by key and no others."""
    path = CONFIG / 'experiments' / f'{experiment}.yaml'
    signals = paper.PAPER_EXPERIMENTS[experiment]
    params = load_params_file(path)
    expected = {'plant': {'duration': signals.duration}, 'reference': signals.reference,
                'disturbance': signals.disturbance}
    assert_values(path, params, expected)
    for node in ('reference', 'disturbance'):
        extra = sorted(set(params[node]) - set(expected[node]))
        assert not extra, f'{path.name}: /{node} has settings the paper module lacks: {extra}'


def test_every_experiment_file_is_a_paper_experiment():
    """No params file of an experiment that the paper module does not know."""
    names = sorted(p.stem for p in (CONFIG / 'experiments').glob('*.yaml'))
    assert names == sorted(paper.PAPER_EXPERIMENTS), \
        f'config/experiments has {names}, the paper module {sorted(paper.PAPER_EXPERIMENTS)}'
