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
Params-file mistakes are loud where the user looks (issue 19 req 4), over real nodes.

scripts/run_experiment.sh refuses, before anything starts or is written, a
misspelt name (unless ``--lenient``, which runs with the warning in OUT.log),
a value of the wrong type and malformed YAML: exit 2, naming the mistake on
the terminal, no OUT and no OUT.log left. A node that stops at start-up (a
command range without 0 V) has its own error line printed, and the run
leaves nothing but what was there before. The controller node itself refuses
a wrong type at start-up (a params file after config/paper.yaml, which rcl
alone would silently drop) and on a runtime set, with the same words.
"""

import subprocess

import pytest

from ros_helpers import BIN, node_env, NodeProcess, PATIENCE, REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow]
SCRIPT = REPO / 'scripts' / 'run_experiment.sh'
#: The words of a wrong type, at start-up and on a runtime set.
KP_WORDS = "kp has the wrong type: got a string ('eight'), wants a double"
SHORT_RUN = '/plant:\n  ros__parameters:\n    duration: 0.3\n'


def run_script(tmp_path, text, *options, out='run'):
    """Run run_experiment.sh with a params file of `text`; return (process, OUT)."""
    params = tmp_path / 'mine.yaml'
    params.write_text(text)
    bag = tmp_path / out
    done = subprocess.run(['bash', str(SCRIPT), *options, '--params-file', str(params),
                           'step_disturbance', 'pid_dob', str(bag)], env=node_env(),
                          capture_output=True, text=True, timeout=PATIENCE * 4)
    return done, bag


def assert_refused(done, bag, words):
    """Exit 2, `words` on the terminal, no OUT, no OUT.log."""
    assert done.returncode == 2, f'exit {done.returncode}, wanted 2:\n{done.stderr}'
    assert words in done.stderr, f'the terminal does not say {words!r}:\n{done.stderr}'
    log = bag.parent / f'{bag.name}.log'
    assert not bag.exists() and not log.exists(), \
        f'a refused run left output behind: {sorted(p.name for p in bag.parent.iterdir())}'


@pytest.mark.parametrize('text, words', [
    ('/controller:\n  ros__parameters:\n    dob.tua: 0.002\n',
     "unknown parameter 'dob.tua' for node 'controller'"),
    ('/controller:\n  ros__parameters:\n    kp: "eight"\n', KP_WORDS),
    ('/controller:\n  ros__parameters:\n    kp: [1.0\n', 'malformed YAML at line'),
], ids=['misspelt', 'wrong-type', 'malformed'])
def test_script_refuses_params_mistakes_before_any_output(tmp_path, text, words):
    done, bag = run_script(tmp_path, text)
    assert_refused(done, bag, words)


def test_lenient_keeps_the_warning(tmp_path):
    done, bag = run_script(tmp_path, SHORT_RUN + '/controller:\n  ros__parameters:\n'
                           '    dob.tua: 0.002\n', '--lenient')
    log = (tmp_path / 'run.log').read_text(encoding='utf-8')
    assert done.returncode == 0, f'--lenient run failed ({done.returncode}):\n{done.stderr}'
    assert '[controller] warning:' in log and "'dob.tua'" in log, \
        f'the warning naming dob.tua is not in the log:\n{log}'


def test_node_stopping_at_start_up_prints_its_error_and_leaves_nothing(tmp_path):
    (tmp_path / 'run').mkdir()  # the user's empty OUT: it stays, empty
    done, bag = run_script(tmp_path, '/controller:\n  ros__parameters:\n    u_min: 5.0\n')
    assert done.returncode == 2, f'exit {done.returncode}, wanted 2:\n{done.stderr}'
    assert 'node controller stopped at start-up (exit 2)' in done.stderr \
        and '[controller] error:' in done.stderr and 'must contain 0 V' in done.stderr, \
        f"the terminal lacks the controller's own error line:\n{done.stderr}"
    assert bag.is_dir() and not any(bag.iterdir()), \
        f'OUT was not left as it was (empty): {list(bag.iterdir()) if bag.exists() else None}'
    assert not (tmp_path / 'run.log').exists(), 'the refused run left OUT.log behind'


def test_controller_refuses_a_wrong_type_at_start_up_and_at_runtime(probe, tmp_path):
    params = tmp_path / 'kp.yaml'
    params.write_text('/controller:\n  ros__parameters:\n    kp: "eight"\n')
    config = REPO / 'config'
    base = ['--params-file', str(config / 'paper.yaml'), '--params-file',
            str(config / 'controllers' / 'pid.yaml')]
    refused = NodeProcess('refused', BIN / 'controller', base + ['--params-file', str(params)],
                          tmp_path)
    try:
        code = refused.wait(PATIENCE)
        out = refused.output()
    finally:
        refused.close()
    assert code == 2 and KP_WORDS in out and 'Traceback' not in out, \
        f'start-up with kp "eight": exit {code}, wanted 2 naming it:\n{out}'
    controller = NodeProcess('controller', BIN / 'controller', base, tmp_path)
    try:
        result = probe.set_parameters({'kp': 'eight'})[0]
        kp = probe.get_parameters(['kp'])['kp']
    finally:
        controller.stop()
        controller.close()
    assert not result.successful and result.reason == KP_WORDS, \
        f'runtime kp "eight": {result}, wanted refused with {KP_WORDS!r}'
    assert kp == 10.0, f'kp is {kp!r} after the refused set'
