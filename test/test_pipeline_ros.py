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
End to end over real DDS: scripts/run_experiment.sh records a bag, counts match, replay works.

- Issue 4 req 2 and 3: the bag of a lockstep run holds every message the nodes
  published (the plant's N steps give N joint states, clocks, plant states,
  commands and controller states; the look-ahead sources publish N + 1), and
  it equals the offline simulator.
- Issue 4 req 4: the disturbance recorded in a ``pid`` run is replayed by the
  ``player`` (``sync_to_clock``) into a new closed-loop ``pid_dob`` run, which
  then sees exactly the same input as the first.
"""

from pathlib import Path
import subprocess
import time

from dob_servo.bag.series import load_run
from dob_servo.core.config import load_params_file, paper_experiment
from dob_servo.core.simulate import simulate
import numpy as np
import pytest

from ros_helpers import BIN, node_env, NodeProcess, REPO

#: Every test runs the servo nodes as processes for seconds.
pytestmark = [pytest.mark.ros, pytest.mark.slow]
STEPS = 600


def run_script(experiment, variant, out):
    """Run scripts/run_experiment.sh for STEPS steps; return the completed process."""
    env = node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={STEPS / 1000}')
    return subprocess.run(['bash', str(REPO / 'scripts' / 'run_experiment.sh'), experiment,
                           variant, str(out)], env=env, capture_output=True, text=True,
                          timeout=240)


@pytest.fixture(scope='module')
def pid_run(tmp_path_factory):
    """Record a short sine_disturbance run with PID alone."""
    out = tmp_path_factory.mktemp('pipeline') / 'sine_disturbance' / 'pid'
    done = run_script('sine_disturbance', 'pid', out)
    assert done.returncode == 0, f'run_experiment.sh failed:\n{done.stdout}\n{done.stderr}'
    return out


def test_bag_holds_every_message_and_equals_simulator(pid_run):
    """Counts per topic are exact and the recorded samples equal the offline run."""
    run = load_run(str(pid_run))
    paper = load_params_file(REPO / 'config' / 'paper.yaml')
    every = paper['plant']['clock_every']
    lead = paper['disturbance']['lookahead_steps']
    assert paper['reference']['lookahead_steps'] == lead, 'the sources should lead alike'
    # /clock on every `every`-th step; a source publishes through the last clock + lead.
    last_clock = (STEPS - 1) // every * every
    expected = {'/clock': len(range(0, STEPS, every)), '/joint_states': STEPS,
                '/servo/plant_state': STEPS, '/servo/command': STEPS,
                '/servo/controller_state': STEPS,
                '/servo/reference': last_clock + lead + 1,
                '/servo/disturbance': last_clock + lead + 1}
    assert run.topics == expected, f'message counts {run.topics}, expected {expected}'
    assert (Path(pid_run) / 'metadata.yaml').is_file(), 'the bag has no metadata.yaml'
    sim = simulate(paper_experiment('sine_disturbance', 'pid'), steps=STEPS)
    for name in ('y', 'u', 'delta'):
        np.testing.assert_allclose(run.controller[name], getattr(sim, name), rtol=0,
                                   atol=1e-9, err_msg=f'{name}: bag differs from simulator')


def test_replayed_disturbance_drives_another_variant(pid_run, tmp_path):
    """A pid_dob run fed by the player sees the very same d as the recorded pid run."""
    config = REPO / 'config'
    params = ['--params-file', str(config / 'paper.yaml'),
              '--params-file', str(config / 'controllers' / 'pid_dob.yaml'),
              '--params-file', str(config / 'experiments' / 'sine_disturbance.yaml')]
    replay = tmp_path / 'replay'
    logs = tmp_path / 'logs'
    logs.mkdir()
    ready = tmp_path / 'recorder.ready'
    procs = [
        NodeProcess('recorder', BIN / 'recorder', params + [
            '-p', f'output:={replay}', '-p', 'use_sim_time:=true', '-p', f'ready_file:={ready}',
            '-p', 'ready_publishers:=4'], logs),
        NodeProcess('controller', BIN / 'controller', params, logs),
        NodeProcess('reference', BIN / 'reference', params, logs),
        NodeProcess('player', BIN / 'player', [
            '-p', f'bag:={pid_run}', '-p', "topics:=['/servo/disturbance']",
            '-p', 'sync_to_clock:=true', '-p', 'use_sim_time:=true',
            '-p', 'sync_lookahead:=0.02'], logs),  # paper.yaml: /clock every 10 steps
    ]
    try:
        # As run_experiment.sh: the recorder sees the other publishers first, then the
        # plant waits for every subscriber of its own topics (/clock: the time sources of
        # controller, reference, recorder and player, the recorder and the player).
        end = time.monotonic() + 60
        while not ready.exists():
            assert time.monotonic() < end, 'the recorder never saw the four publishers'
            assert all(p.poll() is None for p in procs), \
                'a node died:\n' + '\n'.join(p.output() for p in procs)
            time.sleep(0.05)
        plant = NodeProcess('plant', BIN / 'plant', params + [
            '-p', f'duration:={STEPS / 1000}', '-p', 'wait_for_subscribers:=2',
            '-p', 'wait_for_clock_subscribers:=6', '-p', 'wait_for_state_subscribers:=1'],
            logs)
        procs.append(plant)
        code = plant.wait(timeout=180)
        assert code == 0, f'plant exit code {code}:\n{plant.output()}'
    finally:
        for proc in procs:
            proc.stop()
            proc.close()
    recorded = load_run(str(pid_run))
    replayed = load_run(str(replay))
    np.testing.assert_array_equal(replayed.plant['disturbance'], recorded.plant['disturbance'],
                                  err_msg='the replayed run saw another disturbance')
    assert float(np.max(np.abs(replayed.plant['disturbance']))) > 2.0, \
        'the disturbance should be the 3 V sine, not zeros'
    sim = simulate(paper_experiment('sine_disturbance', 'pid_dob'), steps=STEPS)
    np.testing.assert_allclose(replayed.controller['y'], sim.y, rtol=0, atol=1e-9,
                               err_msg='the replayed pid_dob run differs from the simulator')
