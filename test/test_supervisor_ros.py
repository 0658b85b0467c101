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
The plant's lockstep command delay and the controller's supervisor, in the nodes.

Real processes over DDS (``ros_helpers``). The plant's ``command_delay`` is the
core ``CommandDelay`` of the offline simulator, so a delayed lockstep run
equals ``simulate`` with the same delay to 1e-9 (``Loop.experiment`` reads the
delay from the same params files). The unstable loop is the paper's
commanded-input DOB with 3 steps of delay (spectral radius 1.0676).
"""

import re

from dob_servo.core.simulate import simulate
from dob_servo.wire.topics import CONTROLLER_STATE_FIELDS
import numpy as np
import pytest

from ros_helpers import FIELD, Loop, PATIENCE

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
TOL = 1e-9


def assert_equal_to(states, result, what):
    """Assert every controller-state field equals the simulator's to TOL."""
    assert len(states) == len(result.t), f'{what}: {len(states)} states, {len(result.t)} steps'
    for name in CONTROLLER_STATE_FIELDS:
        worst = float(np.max(np.abs(states[:, FIELD[name]] - getattr(result, name))))
        assert worst <= TOL, f'{what}: {name} differs from the offline simulator by {worst:.3e}'


def run_lockstep(probe, tmp_path, overrides):
    """Run the sine-disturbance loop with `overrides`; return (states, its experiment)."""
    loop = Loop(probe, tmp_path, 'sine_disturbance', 'pid_dob', overrides=overrides)
    try:
        states = loop.run()
    finally:
        loop.stop()
        loop.close()
    return states, loop.experiment()


def test_lockstep_command_delay_equals_the_simulator(probe, tmp_path):
    """command_delay 2 with the applied DOB = simulate(delay_steps=2), to 1e-9."""
    states, experiment = run_lockstep(probe, tmp_path, {
        'plant': {'duration': 1.0, 'command_delay': 2}, 'controller': {'dob.input': 'applied'}})
    assert experiment.delay_steps == 2 and experiment.controller.dob_input == 'applied', \
        f'the params files give delay {experiment.delay_steps}, {experiment.controller.dob_input}'
    result = simulate(experiment)
    assert_equal_to(states, result, 'lockstep, command_delay 2, applied DOB')
    # The delay is really there: without it the run differs.
    undelayed = simulate(experiment.__class__(**{**experiment.__dict__, 'delay_steps': 0}))
    assert np.max(np.abs(undelayed.u - states[:, FIELD['u']])) > 1e-3, \
        'the delayed run equals the undelayed one: the plant did not delay'


def test_lockstep_noise_and_encoder_equal_the_simulator(probe, tmp_path):
    """The plant node quantises as the core does: noise 1e-4 rad, 4096 counts = simulate."""
    states, experiment = run_lockstep(probe, tmp_path, {
        'plant': {'duration': 1.0, 'noise.stddev': 1e-4, 'noise.seed': 3,
                  'encoder.counts_per_rev': 4096}})
    assert (experiment.plant.noise_stddev, experiment.plant.encoder_counts_per_rev) == \
        (1e-4, 4096), f'the params files give {experiment.plant}'
    result = simulate(experiment)
    assert_equal_to(states, result, 'lockstep, noise 1e-4 rad and 4096 counts')
    counts = states[:, FIELD['y']] / (2.0 * np.pi / 4096)
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6, \
        'the controller saw positions that are not whole encoder counts'
    assert not np.any(states[:, FIELD['supervisor_fault']]), 'the supervisor tripped on noise'


def test_supervisor_trips_in_lockstep_and_dob_enabled_rearms(probe, tmp_path):
    loop = Loop(probe, tmp_path, 'sine_disturbance', 'pid_dob',
                overrides={'plant': {'duration': 1.5, 'command_delay': 3}}).start()
    plant, controller = loop.nodes['plant'], loop.nodes['controller']
    try:
        def tripped():
            rows = probe.states()
            return rows.size and np.any(rows[:, FIELD['supervisor_fault']] > 0) \
                and len(rows) >= 300
        probe.wait_for(tripped, PATIENCE, 'a supervisor trip and 300 states', [plant])
        results = probe.set_parameters({'dob.enabled': True})
        assert results[0].successful, f'dob.enabled:=true rejected: {results[0].reason}'
        assert plant.wait(PATIENCE) == 0, f'plant failed:\n{loop.logs()}'
        states = loop.finish()
        codes = loop.stop()
        out = controller.output()
    finally:
        loop.stop()
        loop.close()
    assert codes['controller'] == 0 and 'Traceback' not in out, \
        f'controller exit {codes['controller']}:\n{out}'
    fault, y = states[:, FIELD['supervisor_fault']], states[:, FIELD['y']]
    assert np.all(np.isfinite(states)), 'non-finite controller state'
    assert np.max(np.abs(y)) < 1.0, f'|y| reached {np.max(np.abs(y)):.3g} rad'
    trips = [int(k) for k in np.flatnonzero(np.diff(fault) > 0) + 1]
    clears = [int(k) for k in np.flatnonzero(np.diff(fault) < 0) + 1]
    assert len(clears) == 1 and trips and trips[0] < clears[0], \
        f'supervisor_fault rises at {trips}, falls at {clears}: expected trip, re-arm'
    rearm = clears[0]
    assert trips[0] == 70 and fault[trips[0]] == 1.0, \
        f'first trip at step {trips[0]} (code {fault[trips[0]]}), the simulator trips at 70'
    assert states[rearm, FIELD['dob_enabled']] == 1.0, 'the DOB is not back on after re-arm'
    # The delay is still there, so the re-armed DOB diverges and is caught again.
    assert len(trips) == 2 and trips[1] > rearm, f'trips at {trips}, re-arm at {rearm}'
    errors = [line for line in out.splitlines()
              if 'supervisor: DOB switched off' in line and '[ERROR]' in line]
    assert len(errors) == 2 and 'delta_step_floor' in errors[0] and 't=0.070 s' in errors[0], \
        f'expected two error lines naming the bound and t:\n{out}'
    assert re.search(r're-armed at t=[\d.]+ s by dob.enabled', out), f'no re-arm line:\n{out}'
    assert "'supervisor_dob_off': 2" in out, f'the closing summary does not count 2 trips:\n{out}'

    def on_step(k, sim_loop):
        if k == rearm:
            sim_loop.controller.rearm()
    assert_equal_to(states, simulate(loop.experiment(), on_step=on_step),
                    f'supervisor run re-armed at step {rearm}')
