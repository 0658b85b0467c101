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
Realtime under load, with the recorder (issue 10 req 3, issue 11 req 6, separate processes).

``scripts/run_experiment.sh sine_disturbance CONTROLLER OUT realtime`` (the five
real processes, the recorder included; 8 s), idle and with two CPU-bound
processes of this test competing for both CPUs. Every run stays bounded and
finite, the DOB runs keep |y| < 0.1 rad past the first second, and the PID run
made under the same load is attenuated at least 10x at 1 Hz by the DOB. The
references: the offline simulator's PID amplitude (``core.simulate``, no delay),
which a bounded realtime PID run must come close to, and the DOB's own bound.
"""

from pathlib import Path

from dob_servo.bag.series import load_run
from dob_servo.core.config import paper_experiment
from dob_servo.core.metrics import fit_sine
from dob_servo.core.simulate import steady_sine_amplitude
import numpy as np
import pytest

from ros_helpers import CpuHogs, REPO, run_executable

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
#: Longest a run may take, start-up and teardown on a loaded host included (s).
SCRIPT_TIMEOUT = 240.0
#: The DOB runs' bound past the first second (rad), and the attenuation the test asks.
BOUND = 0.1
MIN_ATTENUATION = 10.0
#: A bounded realtime PID run is within this factor of the offline PID amplitude.
PID_AMPLITUDE_FACTOR = 1.5


def run_realtime(tmp_path, controller):
    """Run the realtime sine_disturbance experiment with the recorder; return its data."""
    out = tmp_path / controller
    code, stdout, stderr = run_executable(
        'bash', [str(RUN_EXPERIMENT), 'sine_disturbance', controller, str(out), 'realtime'],
        timeout=SCRIPT_TIMEOUT, XDG_RUNTIME_DIR=str(tmp_path))
    log = Path(f'{out}.log').read_text(encoding='utf-8', errors='replace')
    assert code == 0, \
        f'{controller}: run_experiment.sh exit {code}:\n{stdout}\n{stderr}\n{log}'
    return load_run(str(out)), log


def past_first_second(run, what):
    """Return (t, y_true) of the plant states past 1 s, after checking every output is finite."""
    t, y = run.plant['t'], run.plant['y_true']
    for name, values in (('plant y_true', y), ('plant u', run.plant['u']),
                         ('controller u', run.controller['u'])):
        assert values.size and np.all(np.isfinite(values)), f'{what}: non-finite {name}'
    late = t > 1.0
    assert np.count_nonzero(late) > 6000, \
        f'{what}: only {np.count_nonzero(late)} plant states past 1 s of an 8-s run'
    return t[late], y[late]


def sine_amplitude(run, what):
    """Return the fitted 1-Hz sine of the plant's true position past 1 s: its amplitude (rad)."""
    t, y = past_first_second(run, what)
    return fit_sine(t, y, 1.0, t_min=1.0).amplitude


def assert_dob_bounded(run, what, log=''):
    """Assert |y| < BOUND past the first second; return the 1-Hz amplitude."""
    t, y = past_first_second(run, what)
    worst = float(np.max(np.abs(y)))
    notes = '\n'.join(line for line in log.splitlines()
                      if 'supervisor' in line or 'faults' in line or 'self-check' in line)
    assert worst < BOUND, \
        f'{what}: |y| reached {worst:.3g} rad past 1 s (bound {BOUND}); the nodes said:\n{notes}'
    return fit_sine(t, y, 1.0, t_min=1.0).amplitude


def test_realtime_pid_dob_idle_stays_bounded(tmp_path):
    run, log = run_realtime(tmp_path, 'pid_dob')
    assert_dob_bounded(run, 'pid_dob, idle', log)
    assert 'skipped_joint_states' in log, \
        f'the controller\'s closing summary lacks its skip count:\n{log}'


@pytest.mark.stress
def test_realtime_under_two_cpu_hogs_bounded_and_attenuated(tmp_path):
    with CpuHogs(2):
        dob_run, dob_log = run_realtime(tmp_path, 'pid_dob')
        pid_run, _ = run_realtime(tmp_path, 'pid')
    dob_amplitude = assert_dob_bounded(dob_run, 'pid_dob, two CPU hogs', dob_log)
    pid_amplitude = sine_amplitude(pid_run, 'pid, two CPU hogs')
    offline = steady_sine_amplitude(paper_experiment('sine_disturbance', 'pid'), 1.0, 1.0)
    assert offline / PID_AMPLITUDE_FACTOR < pid_amplitude < offline * PID_AMPLITUDE_FACTOR, \
        (f'pid, two CPU hogs: 1-Hz amplitude {pid_amplitude:.4g} rad, the offline PID loop '
         f'gives {offline:.4g} rad')
    ratio = pid_amplitude / dob_amplitude
    assert ratio >= MIN_ATTENUATION, \
        (f'two CPU hogs: the DOB attenuates the 1-Hz disturbance {ratio:.1f}x '
         f'(pid {pid_amplitude:.4g} rad, pid_dob {dob_amplitude:.4g} rad), expected '
         f'>= {MIN_ATTENUATION}x')
