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
Several axes side by side: ``run_experiment.sh --namespace`` (issue 20, req. 1).

Two lockstep runs in one explicit domain at the same time, in namespaces
``/axis1`` and ``/axis2`` with different tau. Each records its own topics
(``/axisN/...``, its own ``/axisN/clock``), neither sees the other as a second
writer, and each bag equals its own offline run to 1e-9.
"""

import subprocess

from dob_servo.bag.reader import BagReader
from dob_servo.bag.series import load_run
from dob_servo.core.config import experiment_files, experiment_from_files
from dob_servo.core.simulate import simulate
from dob_servo.wire import topics
import numpy as np
import pytest

from test_isolation_ros import finish, log_of, RUN_EXPERIMENT, script_env

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: The explicit domain both axes share.
DOMAIN = 138
STEPS = 1000
TOL = 1e-9
COMPARED = ('y', 'u', 'delta', 'r')
TAUS = {'axis1': 0.001, 'axis2': 0.002}
EXPERIMENT, VARIANT = 'sine_disturbance', 'pid_dob'


def start_axis(tmp_path, namespace, env):
    """Start one namespaced lockstep run with its own tau; return (Popen, bag, params file)."""
    params = tmp_path / f'{namespace}.yaml'
    params.write_text(f'/**/controller:\n  ros__parameters:\n    dob.tau: {TAUS[namespace]}\n',
                      encoding='utf-8')
    bag = tmp_path / namespace
    proc = subprocess.Popen(
        ['bash', str(RUN_EXPERIMENT), '--namespace', namespace, '--params-file', str(params),
         EXPERIMENT, VARIANT, str(bag)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
        text=True, start_new_session=True)
    return proc, bag, params


def test_two_namespaced_lockstep_axes_in_one_domain_each_equal_their_offline_run(tmp_path):
    env = script_env(tmp_path, domain=DOMAIN)
    started = {ns: start_axis(tmp_path, ns, env) for ns in TAUS}
    results = {ns: finish(proc) for ns, (proc, _, _) in started.items()}
    for ns, (code, out, err) in results.items():
        bag = started[ns][1]
        assert code == 0, f'{ns} failed (code {code}):\n{out}\n{err}\n{log_of(bag)}'
        said = log_of(bag) + err
        assert 'error: a second writer' not in said and 'another writer of' not in said, \
            f'{ns} named the other namespace as a second writer:\n{said}'
    for ns, (_, bag, params) in started.items():
        with BagReader(str(bag)) as reader:
            names = set(reader.topics)
        own = {f'/{ns}{name}' for name in (topics.JOINT_STATES, topics.COMMAND,
                                           topics.CONTROLLER_STATE, topics.PLANT_STATE,
                                           topics.CLOCK)}
        assert own <= names, f'{ns}: the bag lacks {sorted(own - names)} (it has {sorted(names)})'
        strays = sorted(n for n in names if not n.startswith(f'/{ns}/'))
        assert not strays, f'{ns}: the bag holds topics outside /{ns}: {strays}'
        run = load_run(str(bag))
        assert run.namespace == f'/{ns}', f'{ns}: the bag read as namespace {run.namespace!r}'
        config = experiment_from_files(experiment_files(EXPERIMENT, VARIANT) + [params])
        assert config.controller.dob_tau == TAUS[ns], \
            f'{ns}: the offline run has tau {config.controller.dob_tau}, not {TAUS[ns]}'
        sim = simulate(config, steps=STEPS)
        states = run.controller['y'].size
        assert states == STEPS, f'{ns}: {states} controller states, wanted {STEPS}'
        for name in COMPARED:
            np.testing.assert_allclose(
                run.controller[name], getattr(sim, name), rtol=0, atol=TOL,
                err_msg=f'{ns} (tau {TAUS[ns]} s): {name} differs from its offline run')
    first, second = (load_run(str(started[ns][1])).controller['delta'] for ns in TAUS)
    assert np.max(np.abs(first - second)) > 1e-3, \
        'the two axes recorded the same delta: tau did not reach one of them'
