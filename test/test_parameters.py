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
Tests of the parameter tables (``dob_servo.core.param_tables``) and what is made of them.

The tables against the core configs they map onto, ``--help`` of every
executable (a real process from the venv's bin, in an empty directory: exit 0,
every parameter named, nothing created, no ROS node started), the generated
``docs/PARAMETERS.md`` and the unknown-name check of ``dob-servo simulate``.
The paper's values are typed in from its section 3 (C(s) = 10 + 40/s + 0.2 s,
tau = 1 ms, Pn = 1.53 / (0.0254 s^2 + s)).
"""

import dataclasses
from pathlib import Path
import subprocess
import textwrap

from dob_servo.core.config import (controller_config_from_params, experiment_from_files,
                                   PlantConfig, unknown_names)
import dob_servo.core.controller as core_controller
from dob_servo.core.controller import ControllerConfig
from dob_servo.core.errors import ConfigError
from dob_servo.core.param_tables import (CONTROLLER_PARAMETERS, NODE_PARAMETERS,
                                         parameters_markdown, PLANT_PARAMETERS, SOURCE_PARAMETERS)
import dob_servo.core.settings as core_settings
from dob_servo.core.stability import check_design_stability, DEFAULT_GAIN_MARGIN
import pytest

REPO = Path(__file__).resolve().parent.parent
BIN = REPO / '.venv' / 'bin'
EXECUTABLES = ('plant', 'controller', 'reference', 'disturbance', 'recorder', 'player')


def init_fields(config_class):
    """Return the names of a dataclass's constructor fields."""
    return {f.name for f in dataclasses.fields(config_class) if f.init}


@pytest.mark.parametrize('table, config_class', [(CONTROLLER_PARAMETERS, ControllerConfig),
                                                 (PLANT_PARAMETERS, PlantConfig)],
                         ids=['controller', 'plant'])
def test_every_config_field_has_one_parameter(table, config_class):
    mapped = [p.field for p in table if p.field]
    assert sorted(mapped) == sorted(init_fields(config_class)), \
        f'{config_class.__name__}: table fields {sorted(mapped)}'


@pytest.mark.parametrize('node', sorted(NODE_PARAMETERS))
def test_tables_are_well_formed(node):
    names = [p.name for p in NODE_PARAMETERS[node]]
    assert len(names) == len(set(names)), f'{node}: duplicate names in {names}'
    for p in NODE_PARAMETERS[node]:
        assert p.description, f'{node}.{p.name}: no description'
        assert not p.choices or p.default in p.choices, \
            f'{node}.{p.name}: default {p.default!r} not in {p.choices}'
        if p.minimum is not None:
            assert p.default >= p.minimum, f'{node}.{p.name}: default below minimum'
        if p.maximum is not None:
            assert p.default <= p.maximum, f'{node}.{p.name}: default above maximum'


def test_controller_defaults_are_the_papers_design():
    defaults = {p.name: p.default for p in CONTROLLER_PARAMETERS}
    paper = {'kp': 10.0, 'ki': 40.0, 'kd': 0.2, 'dob.tau': 0.001, 'dob.order': 2,
             'dob.relative_degree': 2, 'nominal.num': [1.53], 'nominal.den': [0.0254, 1.0, 0.0],
             'sample_time': 0.001}
    for name, value in paper.items():
        assert defaults[name] == value, f'{name}: default {defaults[name]} != paper {value}'
    config = controller_config_from_params(defaults)
    assert config == ControllerConfig(), f'table defaults give {config}'


def test_source_fields_are_profile_settings():
    fields = {p.field for p in SOURCE_PARAMETERS if p.field}
    assert fields == {'profile', 'amplitude', 'frequency_hz', 'start_time', 'offset', 'seed',
                      'phase', 'end_frequency_hz', 'duration', 'hold_time', 'components'}, \
        f'source fields {sorted(fields)}'


def test_validated_config_builds_q_once(monkeypatch):
    """On-set candidate, stability check, staging and bumpless apply: Q(s) built once."""
    calls = []
    original = core_settings.umeno_hori
    monkeypatch.setattr(core_settings, 'umeno_hori',
                        lambda *args: calls.append(args) or original(*args))
    controller = core_controller.ServoController(ControllerConfig())
    controller.step(0.1, 0.0)
    calls.clear()
    candidate = controller_config_from_params({'dob.tau': 0.002}, base=controller.config)
    check_design_stability(candidate, 0, DEFAULT_GAIN_MARGIN)
    controller.reconfigure(candidate)
    controller.step(0.1, 0.0)
    assert len(calls) == 1, f'Q built {len(calls)} times for one change: {calls}'
    assert controller.config.dob_tau == 0.002, 'the change was not applied'


def run(args, cwd):
    """Run a command; return (exit code, stdout + stderr)."""
    result = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                            timeout=60)
    return result.returncode, result.stdout + result.stderr


HELP_CASES = [(executable, flag) for flag in ('--help', '-h') for executable in EXECUTABLES]
#: The composed loop: the tables of its four nodes.
SERVO_HELP_CASES = [('servo', flag) for flag in ('--help', '-h')]
SERVO_NODES = ('plant', 'controller', 'reference', 'disturbance')
DOB_SERVO_HELP_CASES = [(['bag', '--help'], 'usage'), (['bag', 'info', '--help'], 'usage'),
                        (['bag', 'recover', '--help'], 'usage'), (['params', '--help'], 'usage'),
                        (['params', 'controller'], 'dob.tau'), (['--help'], 'params')]


@pytest.fixture(scope='module')
def help_runs(tmp_path_factory):
    """
    Run every help command once, all at the same time, each in an empty directory.

    Returns ``{case: (exit code, stdout + stderr, files left in its directory)}``; the
    processes are the real executables, only started side by side.
    """
    commands = {case: [BIN / case[0], case[1]] for case in HELP_CASES + SERVO_HELP_CASES}
    commands.update({tuple(args): [BIN / 'dob-servo', *args] for args, _ in DOB_SERVO_HELP_CASES})
    started = {}
    for case, args in commands.items():
        cwd = tmp_path_factory.mktemp('help')
        started[case] = (cwd, subprocess.Popen([str(a) for a in args], cwd=cwd, text=True,
                                               stdout=subprocess.PIPE,
                                               stderr=subprocess.STDOUT))
    runs = {}
    for case, (cwd, proc) in started.items():
        # A guard against a hang, not a timing: 22 imports of rclpy, numpy and scipy at
        # once on a 2-core host shared with others took over 60 s (load average 40).
        out, _ = proc.communicate(timeout=300)
        runs[case] = (proc.returncode, out, sorted(cwd.iterdir()))
    return runs


@pytest.mark.parametrize('executable, flag', HELP_CASES)
def test_help_prints_the_table_without_starting_ros(executable, flag, help_runs):
    code, text, files = help_runs[(executable, flag)]
    assert code == 0, f'{executable} {flag} exited {code}:\n{text}'
    assert text.startswith(f'usage: {executable}'), f'{executable}: no usage line:\n{text}'
    missing = [p.name for p in NODE_PARAMETERS[executable] if p.name not in text]
    assert missing == [], f'{executable} {flag} does not name {missing}:\n{text}'
    assert files == [], f'{executable} {flag} created {files}'
    # A started node logs "[INFO] [<time>] [<name>]: ..." (rclpy); help must not get there.
    assert '[INFO]' not in text and f'[{executable}]' not in text, \
        f'{executable} {flag} started a ROS node:\n{text}'


@pytest.mark.parametrize('executable, flag', SERVO_HELP_CASES)
def test_servo_help_prints_every_node_table_without_starting_ros(executable, flag, help_runs):
    code, text, files = help_runs[(executable, flag)]
    assert code == 0, f'servo {flag} exited {code}:\n{text}'
    assert text.startswith('usage: servo'), f'servo: no usage line:\n{text}'
    for node in SERVO_NODES:
        section = text.split(f'parameters of /{node} ', 1)
        assert len(section) == 2, f'servo {flag} has no table of /{node}:\n{text}'
        missing = [p.name for p in NODE_PARAMETERS[node] if p.name not in section[1]]
        assert missing == [], f'servo {flag}: the /{node} table lacks {missing}'
    assert files == [], f'servo {flag} created {files}'
    assert '[INFO]' not in text and '[servo]' not in text, \
        f'servo {flag} started a ROS node:\n{text}'


@pytest.mark.parametrize('args, word', DOB_SERVO_HELP_CASES)
def test_dob_servo_help(args, word, help_runs):
    code, text, files = help_runs[tuple(args)]
    assert code == 0 and word in text, f'dob-servo {args} exited {code}:\n{text}'
    assert files == [], f'dob-servo {args} created files'


def test_parameters_doc_is_generated_from_the_tables():
    committed = (REPO / 'docs' / 'PARAMETERS.md').read_text(encoding='utf-8')
    assert committed == parameters_markdown(), \
        'docs/PARAMETERS.md is stale: run `dob-servo params --markdown > docs/PARAMETERS.md`'
    code, text = run([BIN / 'dob-servo', 'params', '--markdown'], REPO)
    assert code == 0 and text == committed, 'dob-servo params --markdown differs from the doc'


TYPOS = textwrap.dedent("""\
    /controller:
      ros__parameters:
        kp_typo: 3.0
    /controler:
      ros__parameters:
        kp: 3.0
    """)


def test_unknown_names_are_found():
    sections = {'controller': {'kp_typo': 3.0, 'kp': 1.0, 'use_sim_time': True},
                'controler': {'kp': 3.0}, '**': {'use_sim_time': True, 'bogus': 1},
                'plant': {'kp': 1.0}}
    found = unknown_names(sections, ('controller',))
    assert len(found) == 3, f'found {found}'
    for word in ('kp_typo', '/controler', 'bogus'):
        assert any(word in text for text in found), f'{word} not reported: {found}'
    assert any('plant' in text for text in unknown_names(sections)), 'plant kp not reported'


def test_experiment_rejects_unknown_names(tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text(TYPOS, encoding='utf-8')
    with pytest.raises(ConfigError, match='kp_typo'):
        experiment_from_files([path])


def test_simulate_exits_non_zero_naming_the_unknown_key(tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text(TYPOS, encoding='utf-8')
    code, text = run([BIN / 'dob-servo', 'simulate', 'step_disturbance', '--controller', 'pid',
                      '--params-file', path], tmp_path)
    assert code != 0, f'simulate accepted unknown names:\n{text}'
    assert 'kp_typo' in text and '/controler' in text, f'message does not name them:\n{text}'
