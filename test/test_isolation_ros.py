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
Isolation that cannot fail silently, and determinism under load (issue 12, req. 2 and 6).

- ``scripts/domain.sh``: two default runs hold different domains (a lock per
  domain), an explicit domain another run holds is warned about.
- Two ``scripts/run_experiment.sh`` runs on one explicit domain: the nodes see
  the second writer of their topics and stop (exit code 4) naming it; no run
  exits 0 with samples other than the offline simulator's.
- Two default runs at once pick different domains, say which, and both record
  the offline simulator's samples.
- Two lockstep runs beside two CPU-bound processes record bit-identical samples,
  equal to the offline simulator's.
"""

import os
from pathlib import Path
import re
import signal
import subprocess

from dob_servo.bag.series import load_run
from dob_servo.core.config import paper_experiment
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

from ros_helpers import CpuHogs, node_env, REPO

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
DOMAIN_SH = REPO / 'scripts' / 'domain.sh'
#: The explicit domain two runs share in the cross-talk test.
SHARED_DOMAIN = 131
#: The domains the default runs of these tests pick from (DOB_SERVO_DOMAINS).
DEFAULT_DOMAINS = '132-139'
#: Steps of a short run (1 ms each), and the tolerance against the simulator.
STEPS = 1000
TOL = 1e-9
COMPARED = ('y', 'u', 'delta', 'r')
SCRIPT_TIMEOUT = 240.0


def script_env(lock_dir, domain=None, record=True, steps=STEPS):
    """
    Return the environment of a run_experiment.sh run.

    ``domain`` None removes ROS_DOMAIN_ID (the script then picks one of
    DEFAULT_DOMAINS); the domain locks live under `lock_dir`.
    """
    env = node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={steps / 1000}',
                   DOB_SERVO_DOMAINS=DEFAULT_DOMAINS, XDG_RUNTIME_DIR=str(lock_dir),
                   DOB_SERVO_RECORD='1' if record else '0')
    env.pop('DOB_SERVO_DOMAIN_LOCK', None)
    if domain is None:
        env.pop('ROS_DOMAIN_ID', None)
    else:
        env['ROS_DOMAIN_ID'] = str(domain)
    return env


def start_run(out, env, experiment='sine_disturbance', variant='pid', namespace=None):
    """Start scripts/run_experiment.sh (lockstep) in its own session; return the Popen."""
    options = ['--namespace', namespace] if namespace else []
    return subprocess.Popen(['bash', str(RUN_EXPERIMENT), *options, experiment, variant, str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True)


def finish(proc):
    """Wait for a run; return (code, stdout, stderr); kill its session if it hangs."""
    try:
        out, err = proc.communicate(timeout=SCRIPT_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f'run_experiment.sh did not end in {SCRIPT_TIMEOUT} s:\n'
                             f'{out}\n{err}') from None
    return proc.returncode, out, err


def recorded(bag):
    """Return the controller-state and plant-state columns of a recorded bag."""
    run = load_run(str(bag))
    return run.controller, run.plant


def log_of(out):
    """
    Return the nodes' output of a run_experiment.sh run (OUT.log), '' if there is none.

    A run refused at start-up removes the log it created and says the node's
    error lines on its standard error instead.
    """
    log = Path(f'{out}.log')
    return log.read_text(encoding='utf-8') if log.exists() else ''


def assert_simulator_samples(bag, what, experiment='sine_disturbance', variant='pid',
                             steps=STEPS):
    """Assert the bag's controller states equal the offline simulator's first `steps`."""
    controller, _ = recorded(bag)
    sim = simulate(paper_experiment(experiment, variant), steps=steps)
    assert np.ptp(sim.u) > 0.1, f'{what}: the reference run does not move u'
    for name in COMPARED:
        np.testing.assert_allclose(controller[name], getattr(sim, name), rtol=0, atol=TOL,
                                   err_msg=f'{what}: {name} differs from the offline simulator')


def said_domain(stdout):
    """Return the domain a run said it used (its start line), or None."""
    found = re.search(r'domain (\d+), log ', stdout)
    return int(found.group(1)) if found else None


# -- scripts/domain.sh, without ROS ---------------------------------------------------------
NEST = """source "$DOMAIN_SH"
step=$1; shift
case ${step%%:*} in
  fresh) unset ROS_DOMAIN_ID DOB_SERVO_DOMAIN_LOCK ;;
  other) unset DOB_SERVO_DOMAIN_LOCK ;;
esac
claim_domain "${step#*:}"
echo "${step#*:}=$ROS_DOMAIN_ID"
[ $# -eq 0 ] || bash "$0" "$@"
"""


def nested_claims(tmp_path, *steps, domain=None):
    """
    Claim a domain in nested shells, one per step; return (code, stdout, stderr).

    A step is ``MODE:NAME``: ``fresh`` a default run (no ROS_DOMAIN_ID, no lock
    passed on), ``other`` another run given the same ROS_DOMAIN_ID, ``same`` a
    child given its caller's domain and lock (as paper.sh passes them on).
    """
    script = tmp_path / 'nest.sh'
    script.write_text(NEST, encoding='utf-8')
    env = {'PATH': os.environ['PATH'], 'XDG_RUNTIME_DIR': str(tmp_path),
           'DOB_SERVO_DOMAINS': '132-133', 'DOMAIN_SH': str(DOMAIN_SH)}
    if domain is not None:
        env['ROS_DOMAIN_ID'] = str(domain)
    done = subprocess.run(['bash', str(script), *steps], env=env, capture_output=True,
                          text=True, timeout=30)
    return done.returncode, done.stdout, done.stderr


def test_default_runs_lock_different_domains(tmp_path):
    code, out, err = nested_claims(tmp_path, 'fresh:outer', 'fresh:inner', 'fresh:third')
    assert 'outer=132' in out and 'inner=133' in out, \
        f'a run holding 132 should push the next default run to 133:\n{out}\n{err}'
    assert 'outer: ROS_DOMAIN_ID 132 (free' in out, f'the run does not say its domain:\n{out}'
    assert code == 2 and 'every domain of 132-133 is in use' in err, \
        f'a third run with two domains should be refused (exit 2):\n{out}\n{err}'


def test_explicit_domain_held_by_another_run_is_warned(tmp_path):
    code, out, err = nested_claims(tmp_path, 'same:first', 'other:second', domain=SHARED_DOMAIN)
    assert code == 0 and f'second={SHARED_DOMAIN}' in out, f'claim failed:\n{out}\n{err}'
    assert f'second: WARNING: another dob_servo run uses ROS_DOMAIN_ID {SHARED_DOMAIN}' in err, \
        f'no warning for a domain another run holds:\n{err}'
    assert 'first: WARNING' not in err, f'the first run on a free domain warned:\n{err}'
    code, out, err = nested_claims(tmp_path, 'same:first', 'same:child', domain=SHARED_DOMAIN)
    assert code == 0 and 'WARNING' not in err, \
        f'a child given its caller\'s lock (paper.sh) should not warn:\n{err}'


# -- two runs at once over DDS ----------------------------------------------------------------
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('namespace', [None, 'axis1'], ids=['root', 'one namespace'])
def test_two_runs_on_one_explicit_domain_stop_naming_the_second_writer(tmp_path, namespace):
    outs = [tmp_path / f'run{i}' for i in range(2)]
    env = script_env(tmp_path, domain=SHARED_DOMAIN, steps=2 * STEPS)
    procs = [start_run(out, env, namespace=namespace) for out in outs]
    results = [finish(proc) for proc in procs]
    report = '\n'.join(f'--- run{i}: code {code}\n{out}\n{err}\n{log_of(outs[i])}'
                       for i, (code, out, err) in enumerate(results))
    codes = [code for code, _, _ in results]
    assert any(codes), f'both runs on one domain exited 0:\n{report}'
    named = re.compile(r'error: a second writer of (/\S+): \w+ \(namespace /[^)]*\) '
                       r'besides (this node )?\w+ \(namespace /[^)]*\)')
    failed = [i for i, code in enumerate(codes) if code]
    for i in failed:
        code, _, err = results[i]
        # Its own words first: a long report is cut short in CI's summary.
        assert named.search(log_of(outs[i])) or named.search(err), \
            f'run{i} failed (code {code}) without naming the second writer; it said:\n' \
            f'{err}\n{report}'
    for i, code in enumerate(codes):
        if code == 0:  # the other run stopped before this one's loop started: it must be right
            assert_simulator_samples(outs[i], f'run{i}, exit 0 beside a second run',
                                     steps=2 * STEPS)
    warned = [err for _, _, err in results if f'uses ROS_DOMAIN_ID {SHARED_DOMAIN}' in err]
    assert warned, f'neither run warned that the other holds domain {SHARED_DOMAIN}:\n{report}'


@pytest.mark.ros
@pytest.mark.slow
def test_two_default_runs_pick_different_domains_and_give_the_papers_samples(tmp_path):
    outs = [tmp_path / f'run{i}' for i in range(2)]
    env = script_env(tmp_path)
    procs = [start_run(out, env) for out in outs]
    results = [finish(proc) for proc in procs]
    for i, (code, out, err) in enumerate(results):
        assert code == 0, f'default run{i} failed (code {code}):\n{out}\n{err}'
    domains = [said_domain(out) for _, out, _ in results]
    assert None not in domains, f'a run did not say its domain: {[r[1] for r in results]}'
    assert domains[0] != domains[1], f'two default runs shared domain {domains[0]}'
    low, high = map(int, DEFAULT_DOMAINS.split('-'))
    assert all(low <= d <= high for d in domains), f'domains {domains} outside {DEFAULT_DOMAINS}'
    for i, out in enumerate(outs):
        assert_simulator_samples(out, f'default run{i} (domain {domains[i]})')


# -- requirement 6: determinism under load ----------------------------------------------------
@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.stress
def test_lockstep_runs_are_bit_identical_beside_two_cpu_hogs(tmp_path):
    outs = [tmp_path / f'run{i}' for i in range(2)]
    env = node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={STEPS / 1000}',
                   XDG_RUNTIME_DIR=str(tmp_path))
    env.pop('DOB_SERVO_DOMAIN_LOCK', None)
    with CpuHogs(2) as hogs:
        for out in outs:
            code, stdout, err = finish(start_run(out, env, 'step_disturbance', 'pid_dob'))
            assert code == 0, f'run {out.name} under load failed (code {code}):\n{stdout}\n{err}'
            assert hogs.alive(), 'a CPU hog ended during the run'
    (first_c, first_p), (second_c, second_p) = recorded(outs[0]), recorded(outs[1])
    for what, first, second in (('controller state', first_c, second_c),
                                ('plant state', first_p, second_p)):
        assert set(first) == set(second), f'{what}: fields {set(first)} vs {set(second)}'
        for name in sorted(set(first) - {'log_t'}):  # log_t: the recorder's wall clock
            assert first[name].size == STEPS, f'{what} {name}: {first[name].size} samples'
            np.testing.assert_array_equal(
                first[name], second[name],
                err_msg=f'{what} {name}: two lockstep runs under load differ')
    for out in outs:
        assert_simulator_samples(out, f'{out.name} under load', 'step_disturbance', 'pid_dob')
