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
made under the same load is attenuated at least 10x at 1 Hz by the DOB. Both
loops are judged on their gain from the disturbance the plant applied (its fitted
1-Hz amplitude, in the plant's states) to y: beside the hogs the disturbance
source can fall behind and less of the 3 V reaches the plant (2.943 V fitted in
one of four runs here, 1.8 V once in CI), which scales y, not the loop's gain.
The disturbance must reach the plant with at least half its amplitude. The
references: the offline simulator's PID gain (``core.simulate``, no delay),
which a bounded realtime PID run must come within 20 % of, and the DOB's own bound.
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
#: A bounded realtime PID run's d -> y gain is within this share of the offline one.
PID_GAIN_TOLERANCE = 0.2
#: Least share of the profile's amplitude the fitted applied disturbance must have.
MIN_APPLIED_SHARE = 0.5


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


def applied_disturbance_amplitude(run, what, profile_amplitude):
    """Return the fitted 1-Hz amplitude (V) of the disturbance the plant applied past 1 s."""
    t, d = run.plant['t'], run.plant['disturbance']
    late = t > 1.0
    amplitude = fit_sine(t[late], d[late], 1.0, t_min=1.0).amplitude
    assert amplitude >= MIN_APPLIED_SHARE * profile_amplitude, (
        f'{what}: the plant applied {amplitude:.3f} V of the {profile_amplitude} V disturbance '
        f'(fitted at 1 Hz, {np.count_nonzero(late)} states past 1 s), less than '
        f'{MIN_APPLIED_SHARE:.0%}: the disturbance source did not keep up')
    return amplitude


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
    experiment = paper_experiment('sine_disturbance', 'pid')
    profile_amplitude = experiment.disturbance['amplitude']
    dob_amplitude = assert_dob_bounded(dob_run, 'pid_dob, two CPU hogs', dob_log)
    dob_gain = dob_amplitude / applied_disturbance_amplitude(
        dob_run, 'pid_dob, two CPU hogs', profile_amplitude)
    pid_applied = applied_disturbance_amplitude(pid_run, 'pid, two CPU hogs', profile_amplitude)
    pid_gain = sine_amplitude(pid_run, 'pid, two CPU hogs') / pid_applied
    offline_gain = steady_sine_amplitude(experiment, 1.0, 1.0) / profile_amplitude
    assert abs(pid_gain / offline_gain - 1.0) <= PID_GAIN_TOLERANCE, (
        f'pid, two CPU hogs: 1-Hz gain from the applied disturbance {pid_gain:.4g} rad/V '
        f'({pid_applied:.3f} V applied), the offline PID loop gives {offline_gain:.4g} rad/V '
        f'(tolerance {PID_GAIN_TOLERANCE:.0%})')
    ratio = pid_gain / dob_gain
    assert ratio >= MIN_ATTENUATION, \
        (f'two CPU hogs: the DOB attenuates the 1-Hz disturbance {ratio:.1f}x '
         f'(pid {pid_gain:.4g} rad/V, pid_dob {dob_gain:.4g} rad/V from the applied '
         f'disturbance), expected >= {MIN_ATTENUATION}x')
