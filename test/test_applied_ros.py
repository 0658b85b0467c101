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
The delay-tolerant DOB and the stability check in the nodes (issue 10, requirements 1 and 5).

Real processes over DDS (``ros_helpers``). The joint state's ``effort[0]`` is
the command the plant applied over the last step, and the controller's
``dob.input: applied`` estimates from it; the reference values are the
controller's own published commands and the offline simulator on the same
params files. The unstable design is N = 3, r = 2, tau = 0.5 ms at 1 kHz
(spectral radius 1.1521 of the sampled nominal loop, ``core.stability``).
"""

from dob_servo.core.config import experiment_files
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

import ros_helpers
from ros_helpers import FIELD, Loop, PATIENCE, PLANT

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
APPLIED = {'dob.input': 'applied'}


def run_loop(probe, workdir, overrides, extra_args=None):
    """Run sine_disturbance/pid_dob with `overrides`; return (loop, controller states)."""
    # The plant starts once the probe's /joint_states and /servo/plant_state readers are
    # matched too (the controller's and the probe's: 2; the probe's: 1), so none is lost.
    extra_args = dict(extra_args or {})
    extra_args['plant'] = ['-p', 'wait_for_subscribers:=2', '-p', 'wait_for_state_subscribers:=1',
                           *extra_args.get('plant', ())]
    loop = Loop(probe, workdir, 'sine_disturbance', 'pid_dob', overrides=overrides,
                extra_args=extra_args)
    realtime = overrides.get('controller', {}).get('mode') == 'realtime'
    try:
        if realtime:
            loop.start()
            code = loop.nodes['plant'].wait(PATIENCE)
            assert code == 0, f'plant exit {code}:\n{loop.logs()}'
            states = loop.finish_answered()
        else:
            states = loop.run()
    finally:
        loop.stop()
        loop.close()
    return loop, states


def _diagnosis(states):
    """Where a realtime run went wrong: the supervisor, the gaps and the largest |delta|."""
    t = states[:, FIELD['t']]
    fault = states[:, FIELD['supervisor_fault']]
    tripped = t[fault > 0]
    gaps = np.diff(np.rint(t * 1e3).astype(int))
    largest = int(gaps.max()) if gaps.size else 0
    delta = float(np.max(np.abs(states[:, FIELD['delta']])))
    return (f'{len(states)} states to t = {t[-1]:.3f} s; supervisor fault {int(fault.max())}'
            + (f' from t = {tripped[0]:.3f} s' if tripped.size else '')
            + f'; largest gap {largest} steps; max |delta| {delta:.3g} V')


def test_unstable_design_stops_the_controller_at_start_up(tmp_path):
    files = [a for f in experiment_files('sine_disturbance', 'pid_dob')
             for a in ('--params-file', str(f))]
    code, out, err = ros_helpers.run_executable(
        ros_helpers.BIN / 'controller', ['--ros-args', *files, '-p', 'dob.order:=3',
                                         '-p', 'dob.relative_degree:=2', '-p', 'dob.tau:=0.0005'],
        timeout=PATIENCE)
    text = out + err
    assert code == 2, f'controller exit {code} for an unstable design, expected 2:\n{text}'
    assert 'Traceback' not in text, f'the controller printed a traceback:\n{text}'
    errors = [line for line in err.splitlines() if '[controller] error:' in line]
    assert len(errors) == 1 and 'spectral radius 1.1521' in errors[0], \
        f'expected one error line naming the spectral radius:\n{text}'


def test_lockstep_applied_input_is_the_last_command(probe, plant_topics, tmp_path):
    """effort[0] of joint state k + 1 is the controller's u_k, bit for bit; = the simulator."""
    loop, states = run_loop(probe, tmp_path, {'plant': {'duration': 1.0}, 'controller': APPLIED})
    n = len(states)
    probe.wait_for(lambda: len(plant_topics.joint_states) >= n
                   and len(plant_topics.plant_states) >= n, PATIENCE,
                   f'{n} joint and plant states')
    efforts = plant_topics.efforts()
    u = states[:, FIELD['u']]
    assert sorted(efforts) == list(range(n)), f'joint state steps {sorted(efforts)[:5]}...'
    assert efforts[0] == 0.0, f'joint state 0 reports {efforts[0]} V applied, nothing was'
    np.testing.assert_array_equal(
        [efforts[k + 1] for k in range(n - 1)], u[:-1],
        err_msg='joint state k + 1 must report the command u_k of /servo/controller_state')
    rows = plant_topics.rows()
    np.testing.assert_array_equal(rows[:, PLANT['u']], u,
                                  err_msg='plant state u is not the command of its step')
    np.testing.assert_array_equal(rows[:, PLANT['command_t']], rows[:, PLANT['t']],
                                  err_msg='lockstep applies the command stamped t_k at step k')
    result = simulate(loop.experiment())
    assert loop.experiment().controller.dob_input == 'applied'
    for name in ('y', 'delta', 'u'):
        worst = float(np.max(np.abs(states[:, FIELD[name]] - getattr(result, name))))
        assert worst <= 1e-9, f'{name} differs from the offline applied DOB by {worst:.3e}'


def test_realtime_applied_dob_stays_bounded(probe, plant_topics, tmp_path):
    """Realtime, dob.input applied: |y| < 0.1 rad after 0.5 s; effort[0] = last step's u."""
    # Both nodes in realtime, as run_experiment.sh runs them: a lockstep controller
    # answers every queued joint state and falls behind a realtime plant (now exit 2).
    controller = dict(APPLIED, mode='realtime', realtime_priority=60)
    _, states = run_loop(probe, tmp_path, {'plant': {'duration': 1.0}, 'controller': controller},
                         extra_args={'plant': ['-p', 'mode:=realtime']})
    t, y = states[:, FIELD['t']], states[:, FIELD['y']]
    assert np.all(np.isfinite(y)), 'non-finite y in a realtime run'
    late = t >= 0.5
    assert late.any(), f'no controller state after 0.5 s (last t {t[-1]})'
    worst = float(np.max(np.abs(y[late])))
    assert worst < 0.1, (
        f'|y| reached {worst:.3g} rad after 0.5 s with the applied DOB '
        f'({_diagnosis(states)})')
    probe.wait_for(lambda: len(plant_topics.plant_states) >= len(states), PATIENCE,
                   'the plant states')
    rows = plant_topics.rows()
    efforts = plant_topics.efforts()
    steps = np.rint(rows[:, PLANT['t']] * 1e3).astype(int)
    reported = [(efforts[k + 1], u) for k, u in zip(steps, rows[:, PLANT['u']])
                if k + 1 in efforts]
    assert len(reported) >= len(rows) - 1, 'joint states missing'
    got, applied = np.array(reported).T
    np.testing.assert_array_equal(got, applied, err_msg='joint state k + 1 must report the '
                                  'input the plant applied over step k')
    command_t = rows[:, PLANT['command_t']]
    stamped = np.isfinite(command_t)
    assert np.all(command_t[stamped] <= rows[stamped, PLANT['t']] + 1e-12), \
        'a command applied before its stamp'
