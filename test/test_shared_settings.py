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
One truth for shared settings (issue 10, requirement 6), without ROS.

``SampleTimeCheck`` against plant stamps written as the plant writes them
(k * dt_ns, integers), with skipped samples; strict mode of ``run_node``,
which stops before ``rclpy.init`` (so it runs in-process here).
"""

from dob_servo.core.errors import ConfigError
from dob_servo.core.timebase import dt_to_ns, LockstepCheck, SampleTimeCheck
from dob_servo.nodes.controller import ControllerNode
from dob_servo.runtime import node as runtime_node
import numpy as np
import pytest

from test_parameters import TYPOS


def feed(check, dt, steps):
    """Feed the stamps of `steps` (step indices) of a plant at `dt` (s)."""
    for k in steps:
        check.observe(k * dt_to_ns(dt))


@pytest.mark.parametrize('steps', [range(30), [0, 1, 3, 4, 7, 8, 9, 12, 13, 14, 20, 21]])
def test_agreeing_sample_time_is_accepted_with_skipped_samples(steps):
    """Equal dt: accepted after 10 intervals, skipped samples (2 dt, 3 dt, 6 dt) included."""
    check = SampleTimeCheck('controller', 0.001, '/joint_states')
    feed(check, 0.001, steps)
    assert check.done and check.smallest == 1_000_000, \
        f'done {check.done}, smallest interval {check.smallest} ns'


@pytest.mark.parametrize('node_dt, plant_dt, steps_seen', [(0.002, 0.001, 2), (0.001, 0.002, 11),
                                                           (0.0005, 0.001, 11)])
def test_disagreeing_sample_time_names_both(node_dt, plant_dt, steps_seen):
    """A faster plant is refused at its first interval; a slower one after 10; both named."""
    check = SampleTimeCheck('controller', node_dt, '/joint_states')
    with pytest.raises(ConfigError) as info:
        feed(check, plant_dt, range(30))
    message = str(info.value)
    assert f'controller sample_time {node_dt:g} s but /joint_states stamps advance by ' \
        f'{plant_dt:g} s' in message, f'message {message!r}'
    assert check.seen == steps_seen - 1, f'refused after {check.seen} intervals'


def test_skipped_samples_do_not_hide_a_faster_plant():
    """Plant at 0.5 ms seen only every other step (1 ms) but once at 0.5 ms: refused."""
    check = SampleTimeCheck('reference', 0.001, '/joint_states')
    with pytest.raises(ConfigError, match='advance by 0.0005 s'):
        feed(check, 0.0005, [0, 2, 4, 6, 7, 9, 11])


def test_a_new_run_restarts_the_interval():
    """Stamps that go back (a new run) are not an interval; the check goes on from there."""
    check = SampleTimeCheck('controller', 0.001, '/joint_states')
    feed(check, 0.001, [0, 1, 2, 0, 1, 2, 3, 4, 5, 6, 7, 8])
    assert check.done and check.smallest == 1_000_000, f'smallest {check.smallest}'


DT_NS = 1_000_000


def jittered_stamps(period, count, jitter, seed, skip_every=0):
    """Return hardware-like stamps (ns): k * period plus uniform jitter of +-`jitter` periods."""
    rng = np.random.default_rng(seed)
    ks = [k for k in range(count) if not skip_every or k % skip_every]
    return [round((k + rng.uniform(-jitter, jitter)) * period * 1e9) for k in ks]


@pytest.mark.parametrize('skip_every', [0, 10])
def test_jittered_stamps_with_the_right_mean_period_are_accepted(skip_every):
    """Stamps jittered by +-20 % of 1 ms (one in ten skipped): the mean period is 1 ms."""
    check = SampleTimeCheck('controller', 0.001, '/joint_states', intervals=200, jittered=True)
    stamps = jittered_stamps(0.001, 400, 0.2, seed=7, skip_every=skip_every)
    intervals = np.diff(stamps)
    assert intervals.min() < 0.7e6 and intervals.max() > 1.3e6, \
        f'the stamps must jitter past the smallest-interval rule: {intervals.min()}'
    for ns in stamps:
        check.observe(ns)
    assert check.done, 'the check did not decide within 400 stamps'
    with pytest.raises(ConfigError, match='advance by'):
        strict = SampleTimeCheck('controller', 0.001, '/joint_states', intervals=200)
        for ns in stamps:
            strict.observe(ns)


@pytest.mark.parametrize('plant_dt', [0.0005, 0.002, 0.00106])
def test_jittered_stamps_of_another_period_are_refused(plant_dt):
    """Periods of 0.5, 2 and 1.06 ms, stamps jittered by +-0.2 ms, against 1 ms: refused."""
    check = SampleTimeCheck('controller', 0.001, '/joint_states', intervals=200, jittered=True)
    with pytest.raises(ConfigError, match=r'advance by .* on average'):
        for ns in jittered_stamps(plant_dt, 400, 0.2 * 0.001 / plant_dt, seed=3):
            check.observe(ns)


def test_a_plant_that_waits_passes_the_lockstep_check():
    """Joint state k + 1 sent 0.1 ms after command k, for 1000 steps: never refused."""
    check = LockstepCheck('controller', 0.001)
    wall = 10**18
    for k in range(1000):
        check.joint_state_sent(k * DT_NS, wall)
        wall += 200_000
        check.command_sent(k * DT_NS, wall)
        wall += 100_000
    assert check.early == 0, f'{check.early} joint states counted as early'


def test_a_plant_that_does_not_wait_is_refused_at_the_limit():
    """Joint states sent 1 ms apart, answered 1.5 ms apart: the 10th early one is refused."""
    check = LockstepCheck('controller', 0.001)
    start = 10**18
    with pytest.raises(ConfigError) as info:
        for k in range(100):
            check.joint_state_sent(k * DT_NS, start + k * DT_NS)
            check.command_sent(k * DT_NS, start + k * 1_500_000 + 100_000)
    message = str(info.value)
    # Joint state k (k >= 1) was sent at k ms, command k - 1 at 1.5 (k - 1) + 0.1 ms:
    # early from k = 3 on (0.6 ms); the 10th early one is k = 12, sent 4.6 ms early.
    assert check.early == 10 and 'up to 4.6 ms before' in message and 't=0.012 s' in message, \
        f'early {check.early}, message {message!r}'
    assert 'set mode:=realtime on the controller too' in message, f'message {message!r}'


def test_the_lockstep_check_ignores_what_it_cannot_pair():
    """A joint state of another step than the last command + 1, or no source time: skipped."""
    check = LockstepCheck('controller', 0.001, limit=1)
    check.joint_state_sent(0, 5)
    check.command_sent(0, 100)
    check.joint_state_sent(2 * DT_NS, 50)   # a step skipped: not command 0's successor
    check.joint_state_sent(DT_NS, 0)        # no source time (the middleware gave none)
    assert check.early == 0, f'{check.early} counted'
    with pytest.raises(ConfigError):
        check.joint_state_sent(DT_NS, 99)


@pytest.mark.parametrize('how', ['flag', 'environment'])
def test_strict_mode_makes_unknown_names_an_error(tmp_path, capsys, monkeypatch, how):
    """--strict or DOB_SERVO_STRICT=1: exit 2 before ROS starts, naming every unknown name."""
    path = tmp_path / 'typo.yaml'
    path.write_text(TYPOS, encoding='utf-8')
    args = ['controller', '--ros-args', '--params-file', str(path)]
    if how == 'flag':
        args.insert(1, '--strict')
        monkeypatch.delenv(runtime_node.STRICT_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(runtime_node.STRICT_VARIABLE, '1')
    code = runtime_node.run_node(ControllerNode, args)
    err = capsys.readouterr().err
    assert code == 2, f'exit {code} in strict mode:\n{err}'
    lines = [line for line in err.splitlines() if line.startswith('[controller] error:')]
    assert len(lines) == 1, f'expected one error line:\n{err}'
    for word in ("'kp_typo'", "'/controler'", str(path), 'strict'):
        assert word in lines[0], f'the error does not name {word}:\n{err}'


def test_strict_mode_needs_the_flag_before_the_ros_args(monkeypatch):
    """--strict counts only before --ros-args; the variable only when it is 1."""
    monkeypatch.delenv(runtime_node.STRICT_VARIABLE, raising=False)
    strict = runtime_node.strict_mode
    assert strict(['controller', '--strict', '--ros-args']), 'flag before --ros-args'
    assert not strict(['controller', '--ros-args', '--strict']), 'flag after --ros-args'
    assert not strict(['controller']), 'no flag, no variable'
    monkeypatch.setenv(runtime_node.STRICT_VARIABLE, '0')
    assert not strict(['controller']), 'DOB_SERVO_STRICT=0'


def test_a_node_section_value_hidden_by_the_wildcard_is_refused(tmp_path):
    """
    sample_time in /controller of a file after paper.yaml never applies (its /** comes later).

    rclpy applies sections in the order they first appear (checked on Jazzy: a
    later file's /controller value loses to an earlier file's trailing /**), so
    the simulator refuses it and the node warns (exit 2 under strict), naming both.
    """
    from dob_servo.core.config import (config_dir, experiment_from_files, merge_params_files,
                                       overridden_names)
    paper_yaml = config_dir() / 'paper.yaml'
    mine = tmp_path / 'mine.yaml'
    mine.write_text('/controller:\n  ros__parameters:\n    sample_time: 0.002\n',
                    encoding='utf-8')
    assert merge_params_files([paper_yaml, mine])['controller']['sample_time'] == 0.001, \
        'the merge must follow rcl: /** (first seen after /controller) applies last'
    found = overridden_names([paper_yaml, mine])
    assert len(found) == 1 and '0.002' in found[0] and '0.001' in found[0] \
        and str(mine) in found[0], f'found {found}'
    with pytest.raises(ConfigError, match='overridden by /'):
        experiment_from_files([paper_yaml, mine])
    wildcard = tmp_path / 'wildcard.yaml'
    wildcard.write_text('/**:\n  ros__parameters:\n    sample_time: 0.002\n', encoding='utf-8')
    experiment = experiment_from_files([paper_yaml, wildcard])
    assert experiment.plant.sample_time == experiment.controller.sample_time == 0.002, \
        'a /** section of your own file sets every node'
    args = ['controller', '--strict', '--ros-args', '--params-file', str(paper_yaml),
            '--params-file', str(mine)]
    assert runtime_node.run_node(ControllerNode, args) == 2, 'strict: exit 2'
    assert runtime_node.params_file_warnings(args, ['controller']) == found, 'node warning'
