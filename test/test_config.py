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
Tests of dob_servo.core.config: ROS 2 params files and the paper's experiments.

Params files are written to a temporary directory. The merge rules are those
of rcl (checked with rclpy on Jazzy): within and across ``--params-file``
arguments a later value replaces an earlier one, and sections apply in the
order they first appear, so a ``/**`` section after a node's own section
overrides it. The paper's values are typed in from its section 3 and 4.
"""

import math
import textwrap

from dob_servo.core.config import (experiment_files, load_params_file, merge_params_files,
                                   paper_experiment, PlantConfig)
from dob_servo.core.errors import ConfigError
from dob_servo.core.signals import make_profile
import pytest

# The paper, section 3: P(s), Pn(s), C(s) = 10 + 40/s + 0.2 s, eq. (13) with tau = 1 ms.
PAPER_P = ((15.985, 18.75), (0.239, 10.107, 0.634, 0.00677))
PAPER_PN = ((1.53,), (0.0254, 1.0, 0.0))
PAPER_GAINS = (10.0, 40.0, 0.2)
PAPER_TAU = 0.001
#: Section 4: reference and disturbance of Figs. 4, 5-6 and 7 (amplitude, frequency Hz, start s).
PAPER_SIGNALS = {
    'step_disturbance': ({'profile': 'step', 'amplitude': 1.0, 'start_time': 0.0},
                         {'profile': 'step', 'amplitude': 0.5, 'start_time': 4.0}),
    'sine_disturbance': ({'profile': 'none'},
                         {'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0}),
    'sine_tracking': ({'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': 1.0},
                      {'profile': 'sine', 'amplitude': 5.0, 'frequency_hz': 2.0 * math.pi}),
}


def write(tmp_path, name, text):
    """Write a dedented params file and return its path."""
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip(), encoding='utf-8')
    return path


def test_nested_and_dotted_keys_flatten_alike(tmp_path):
    """``dob: {tau: ..}`` and ``dob.tau`` are the same parameter; leading '/' is dropped."""
    path = write(tmp_path, 'a.yaml', """
        /controller:
          ros__parameters:
            kp: 3.0
            dob:
              tau: 0.002
              enabled: false
            nominal.num: [1.0]
        plant:
          ros__parameters:
            model: {num: [1.0], den: [1.0, 1.0, 0.0]}
        """)
    params = load_params_file(path)
    assert params == {
        'controller': {'kp': 3.0, 'dob.tau': 0.002, 'dob.enabled': False, 'nominal.num': [1.0]},
        'plant': {'model.num': [1.0], 'model.den': [1.0, 1.0, 0.0]},
    }, f'flattened parameters {params}'


def test_wildcard_and_file_order(tmp_path):
    """'/**' reaches every node; later files and later sections override earlier ones."""
    first = write(tmp_path, 'first.yaml', """
        /**:
          ros__parameters:
            sample_time: 0.002
            duration: 3.0
        /plant:
          ros__parameters:
            duration: 5.0
            substeps: 2
        /controller:
          ros__parameters:
            kp: 1.0
        """)
    second = write(tmp_path, 'second.yaml', """
        /controller:
          ros__parameters:
            kp: 2.0
        /**:
          ros__parameters:
            substeps: 4
        """)
    merged = merge_params_files([first, second])
    assert set(merged) == {'plant', 'controller', 'reference', 'disturbance'}, \
        f'nodes {sorted(merged)}'
    for node in merged:
        assert merged[node]['sample_time'] == 0.002, f'{node} misses the wildcard sample_time'
    assert merged['plant']['duration'] == 5.0, 'own section after /** overrides it'
    assert merged['controller']['duration'] == 3.0, 'wildcard value for other nodes'
    assert merged['controller']['kp'] == 2.0, 'a later file overrides an earlier one'
    assert merged['plant']['substeps'] == 2, \
        "'/**' first appeared before /plant, so /plant applies after it (rcl order)"
    plant_first = write(tmp_path, 'plant_first.yaml', """
        /plant:
          ros__parameters:
            substeps: 2
            duration: 5.0
        /**:
          ros__parameters:
            duration: 1.0
        """)
    assert merge_params_files([plant_first])['plant']['duration'] == 1.0, \
        "a '/**' section after the node's own overrides it (rcl order)"
    assert merge_params_files([plant_first, second])['plant']['substeps'] == 4, \
        "a later file's '/**' overrides a node section that appeared first"


def test_plant_config_from_merged_files(tmp_path):
    """PlantConfig.from_params reads the flattened names and their defaults."""
    path = write(tmp_path, 'plant.yaml', """
        /plant:
          ros__parameters:
            model: {num: [2.0], den: [1.0, 3.0]}
            noise: {stddev: 0.01, seed: 4}
            encoder: {counts_per_rev: 4096}
            duration: 2.0
        """)
    config = PlantConfig.from_params(merge_params_files([path])['plant'])
    assert (config.num, config.den) == ((2.0,), (1.0, 3.0)), f'model {config.num}/{config.den}'
    assert (config.noise_stddev, config.noise_seed, config.encoder_counts_per_rev,
            config.duration, config.sample_time) == (0.01, 4, 4096, 2.0, 1e-3), \
        f'plant settings {config}'
    assert config.steps() == 2000, f'{config.steps()} steps for 2 s at 1 ms'


def test_malformed_yaml_names_file_and_line(tmp_path):
    """A YAML syntax error raises ConfigError with the file path and the 1-based line."""
    path = write(tmp_path, 'broken.yaml', """
        /plant:
          ros__parameters:
            duration: 2.0
            model.num: [1.0, 2.0
            substeps: 1
        """)
    with pytest.raises(ConfigError) as info:
        load_params_file(path)
    message = str(info.value)
    assert str(path) in message, f'message {message!r} should name the file'
    assert 'line 5' in message, f'message {message!r} should give line 5 (the unclosed list)'


def test_missing_file(tmp_path):
    """A missing params file raises ConfigError naming it."""
    path = tmp_path / 'nowhere.yaml'
    with pytest.raises(ConfigError) as info:
        load_params_file(path)
    assert str(path) in str(info.value), f'message {info.value} should name the file'


@pytest.mark.parametrize('text', [
    '/plant:\n  duration: 2.0\n',
    '/plant:\n  ros__params:\n    duration: 2.0\n',
    '/plant: 3\n',
])
def test_section_without_ros_parameters(tmp_path, text):
    """A node section without ros__parameters raises ConfigError naming the section."""
    path = write(tmp_path, 'bad.yaml', text)
    with pytest.raises(ConfigError) as info:
        load_params_file(path)
    assert 'ros__parameters' in str(info.value) and "'/plant'" in str(info.value), \
        f'message {info.value} should name the section and ros__parameters'


def test_top_level_must_be_a_mapping(tmp_path):
    """A list at the top raises ConfigError; an empty file has no parameters."""
    with pytest.raises(ConfigError, match='map node names'):
        load_params_file(write(tmp_path, 'list.yaml', '- a\n- b\n'))
    assert load_params_file(write(tmp_path, 'empty.yaml', '')) == {}, 'empty file'


@pytest.mark.parametrize('experiment', sorted(PAPER_SIGNALS))
@pytest.mark.parametrize('variant', ['pid', 'pid_dob'])
def test_paper_experiment_values(experiment, variant):
    """Every experiment/variant carries exactly the paper's P, Pn, C, Q and signals."""
    config = paper_experiment(experiment, variant)
    plant, c = config.plant, config.controller
    assert (plant.num, plant.den) == PAPER_P, f'P(s) = {plant.num}/{plant.den}'
    assert (c.nominal_num, c.nominal_den) == PAPER_PN, f'Pn(s) = {c.nominal_num}/{c.nominal_den}'
    assert (c.kp, c.ki, c.kd) == PAPER_GAINS, f'C(s) gains {(c.kp, c.ki, c.kd)}'
    assert (c.dob_tau, c.dob_order, c.dob_relative_degree) == (PAPER_TAU, 2, 2), \
        f'Q filter tau={c.dob_tau}, N={c.dob_order}, r={c.dob_relative_degree}'
    q = c.q_filter()
    assert list(q.num) == [1.0] and list(q.den) == pytest.approx([1e-6, 2e-3, 1.0], rel=1e-12), \
        f'eq. (13): Q = {q}'
    assert c.dob_enabled is (variant == 'pid_dob'), f'{variant}: dob_enabled={c.dob_enabled}'
    assert plant.duration == 8.0 and plant.sample_time == c.sample_time == 0.001, \
        'an 8 s run at 1 kHz'
    assert (c.u_min, c.u_max) == (-math.inf, math.inf), 'the paper simulates without limits'
    reference, disturbance = PAPER_SIGNALS[experiment]
    for name, got, expected in (('reference', config.reference, reference),
                                ('disturbance', config.disturbance, disturbance)):
        assert {k: got.get(k) for k in expected} == expected, \
            f'{experiment} {name}: {got}, paper {expected}'
    assert config.name == f'{experiment}/{variant}', f'name {config.name}'


def test_paper_step_disturbance_profile_values():
    """Fig. 4: the disturbance is 0 before 4 s and 0.5 from 4 s on; the set-point is 1."""
    config = paper_experiment('step_disturbance', 'pid_dob')
    d = make_profile(config.disturbance)
    r = make_profile(config.reference)
    assert (d(3.999), d(4.0), d(8.0)) == (0.0, 0.5, 0.5), 'disturbance 0.5 at 4 s'
    assert (r(0.0), r(5.0)) == (1.0, 1.0), 'unit step set-point at 0 s'


def test_unknown_experiment_or_variant():
    """Unknown names raise ConfigError."""
    with pytest.raises(ConfigError, match='unknown controller'):
        experiment_files('sine_disturbance', 'lqr')
    with pytest.raises(ConfigError, match='no such params file'):
        experiment_files('ramp_disturbance', 'pid')
