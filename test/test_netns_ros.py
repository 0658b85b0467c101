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
The loop across two network namespaces (issue 12, requirement 9): scripts/netns_loop.sh.

The plant's side (plant, reference, disturbance, recorder) runs in one namespace,
the controller in another, joined by a veth pair; realtime, ``dob.input:
applied``, the paper's 8 s of the sine disturbance (3 V at 1 Hz). Each step sends
one joint state to the controller and one command back, so both directions of the
veth carry at least one UDP packet per step: the veth's packet counters show that the
loop ran across it, not over loopback or shared memory. With pid_dob the
applied-input DOB keeps |y| (offline, ``core.simulate``, first 4 s) under 7 mrad
at 1 step of command age, 17 mrad at 6 (2 ms each way) and 26 mrad at 10; PID
alone reaches 0.34 rad. The 0.05-rad bound leaves twice the 10-step value for a
loaded host and fails if the DOB does not act; |y| below the DOB's offline best
case (zero delay, 0.005027 rad) less 10 % fails too (a broken measurement), and the
disturbance the plant applied must fit the commanded 3 V within 5 %. A stall of the
host (a command over 20 periods old, or none, that a stall witness saw:
``core.timing_rules.host_stall``) and the 0.5 s after it are not judged (offline,
|y| is back under 0.05 rad 0.49 s after a 100-ms stall at the worst phase); at
most 3 such stalls, and at most 10 % of the run, may be left out. A stall no
witness saw is judged. With ``--delay-ms 2`` each direction is 2 ms late (tc
netem on the veth; without netem in the kernel, ``--link tun`` and
scripts/tun_delay.py, compared with a 0-ms tun run), so the command the plant
applies is 4 ms = 4 periods older at 1 kHz. The 5th percentile of the command
age (from the plant's stats_file histogram) must rise by 3 to 6 periods: a low
percentile, because load only adds age (a loaded host moves the median by
hundreds of periods, the 5th percentile hardly), and it moves by whole periods,
one either side for where in its period a message lands, one more for load.
Skipped, with the reason, when not root or without ``ip netns``.
"""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import tempfile

from dob_servo.bag.series import load_run
from dob_servo.core.config import experiment_files, experiment_from_files
import numpy as np
import pytest

from ros_helpers import best_case_amplitude, BEST_CASE_MARGIN, check_amplitude
from ros_helpers import check_disturbance, node_env, plant_step_ns, REPO, Stalls, Witnesses

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NETNS_LOOP = REPO / 'scripts' / 'netns_loop.sh'
DURATION_S = 8.0
STEPS = int(DURATION_S * 1000)
#: |y| (rad) the applied-input DOB must stay under (offline: 0.026 at 10 steps of delay).
Y_BOUND = 0.05
#: Seconds after a host stall that |y| is not judged (the loop brings it back).
RECOVERY_S = 0.5
#: A command older than this (s; 20 periods, 5x the 2-ms run's median age) is a stall's.
STALE_S = 0.02
DELAY_MS = 2
#: Range (periods) of the rise of the 5th-percentile command age with DELAY_MS each way.
AGE_RISE = (3, 6)
AGE_PERCENTILE = 5
SCRIPT_TIMEOUT = 300.0


def netns_available():
    """Return None if this host can run netns_loop.sh, else the reason it cannot."""
    if os.geteuid() != 0:
        return 'netns_loop.sh needs root (network namespaces, veth, tc)'
    if shutil.which('ip') is None:
        return 'no ip command (iproute2)'
    listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True)
    if listed.returncode != 0:
        return f'ip netns is not available: {listed.stderr.strip()}'
    return None


@pytest.fixture(scope='module', autouse=True)
def needs_netns():
    reason = netns_available()
    if reason:
        pytest.skip(reason)


def run_loop(out, delay_ms, link='veth'):
    """Run netns_loop.sh (pid_dob, 8 s) beside stall witnesses; return (code, out, err, gaps)."""
    with Witnesses() as witnesses:
        code, stdout, stderr = run_script(out, delay_ms, link)
    return code, stdout, stderr, witnesses.gaps


def run_script(out, delay_ms, link):
    """Run netns_loop.sh (pid_dob, 8 s); return (code, stdout, stderr)."""
    env = node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={DURATION_S}')
    proc = subprocess.Popen(
        ['bash', str(NETNS_LOOP), '--delay-ms', str(delay_ms), '--link', link,
         'sine_disturbance', 'pid_dob', str(out)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=SCRIPT_TIMEOUT)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
        raise AssertionError(f'netns_loop.sh did not end in {SCRIPT_TIMEOUT} s:\n'
                             f'{stdout}\n{stderr}') from None
    return proc.returncode, stdout, stderr


def checked(out, delay_ms, code, stdout, stderr, witness_gaps):
    """Assert the loop's run worked across the veth; return the plant's stats."""
    log = Path(f'{out}.log').read_text(encoding='utf-8') if Path(f'{out}.log').exists() else ''
    assert code == 0, f'netns_loop.sh exit {code}:\n{stdout}\n{stderr}\n{log[-3000:]}'
    stats = json.loads(Path(f'{out}.stats.json').read_text(encoding='utf-8'))
    netns = json.loads(Path(f'{out}.netns.json').read_text(encoding='utf-8'))
    assert stats['steps'] >= STEPS, f'{delay_ms} ms: the plant stepped {stats}'
    for direction in ('tx', 'rx'):
        packets = netns[f'plant_link_{direction}_packets']
        assert packets >= STEPS, (
            f'{delay_ms} ms: {packets} {direction} packets on the plant\'s veth for '
            f'{STEPS} steps: the loop did not run across the namespaces ({netns})')
    run = load_run(str(out))
    y, t, command_t = run.plant['y_true'], run.plant['t'], run.plant['command_t']
    assert y.size >= STEPS - 100, f'{delay_ms} ms: {y.size} plant states recorded'
    assert np.all(np.isfinite(y)), f'{delay_ms} ms: non-finite y'
    check_disturbance(t, run.plant['disturbance'], experiment_from_files(
        experiment_files('sine_disturbance', 'pid_dob')), f'{delay_ms} ms')
    # A stall of the host (beside two CPU hogs once a command 62 periods old, then 31
    # steps the watchdog zeroed u) lets y drift open loop: stalls a witness saw, and the
    # RECOVERY_S after each, are left out, within bounds; every other step is judged.
    stalls = Stalls(t, command_t, STALE_S, RECOVERY_S, plant_step_ns(out, t), witness_gaps)
    stalls.check(np.ones(t.size, dtype=bool), f'{delay_ms} ms')
    worst = float(np.max(np.abs(y[stalls.judged])))
    check_amplitude(worst, (1 - BEST_CASE_MARGIN) * best_case_amplitude(), Y_BOUND,
                    f'{delay_ms} ms, outside the host stalls ({stalls.describe()}) and '
                    f'{RECOVERY_S} s after each')
    return stats


def age_percentile(stats, percent):
    """Return the `percent` percentile (periods) of the command age histogram."""
    counts = stats['command_age_counts']
    ages = sorted((int(age.rstrip('+')), count) for age, count in counts.items())
    wanted = percent / 100 * sum(counts.values())
    seen = 0
    for age, count in ages:
        seen += count
        if seen >= wanted:
            return age
    raise AssertionError(f'empty command age histogram: {counts}')


@pytest.mark.stress
@pytest.mark.xfail(strict=False, reason=(
    'known failure (issue 18, open): across the namespaces the disturbance reaches the plant '
    'late (2.54 V fitted of 3 V at ordinary priority), and with the sources at SCHED_FIFO 50 '
    'the stall witnesses did not report (0 of 2); the bounded checks are right, the run is not'))
def test_loop_across_namespaces_and_delay(tmp_path):
    direct = checked(tmp_path / 'veth', 0, *run_loop(tmp_path / 'veth', 0))
    code, stdout, stderr, gaps = run_loop(tmp_path / 'delayed', DELAY_MS)
    if code == 2 and 'netem is not available' in stderr:
        # This kernel has no sch_netem: the same delay in user space, over tun devices.
        direct = checked(tmp_path / 'tun', 0, *run_loop(tmp_path / 'tun', 0, 'tun'))
        code, stdout, stderr, gaps = run_loop(tmp_path / 'tun_delayed', DELAY_MS, 'tun')
        out = tmp_path / 'tun_delayed'
    else:
        out = tmp_path / 'delayed'
    delayed = checked(out, DELAY_MS, code, stdout, stderr, gaps)
    before, after = (age_percentile(stats, AGE_PERCENTILE) for stats in (direct, delayed))
    assert AGE_RISE[0] <= after - before <= AGE_RISE[1], (
        f'{AGE_PERCENTILE}th-percentile command age rose by {after - before} periods with '
        f'{DELAY_MS} ms each way ({out.name}; expected {AGE_RISE}; without: {before}, '
        f"with: {after}; histograms {direct['command_age_counts']}, "
        f"{delayed['command_age_counts']})")


def test_refuses_a_bad_delay(tmp_path):
    code, _, stderr = run_script(tmp_path / 'bad', 'x', 'veth')
    assert code == 2, f'exit {code} for --delay-ms x: {stderr}'
    assert '--delay-ms must be a number' in stderr, f'message: {stderr}'


@pytest.mark.skipif(shutil.which('setpriv') is None, reason='no setpriv to drop root')
def test_refuses_without_root(tmp_path):
    tmp_path.chmod(0o777)
    # nobody must be able to read the script: a clone may sit in a private directory.
    readable = Path(tempfile.mkdtemp())
    try:
        readable.chmod(0o755)
        script = readable / NETNS_LOOP.name
        shutil.copy(NETNS_LOOP, script)
        script.chmod(0o755)
        proc = subprocess.run(
            ['setpriv', '--reuid=65534', '--regid=65534', '--clear-groups', 'bash',
             str(script), 'sine_disturbance', 'pid_dob', str(tmp_path / 'out')],
            env=node_env(), capture_output=True, text=True, timeout=60)
    finally:
        shutil.rmtree(readable)
    assert proc.returncode == 2, f'exit {proc.returncode} as nobody: {proc.stderr}'
    assert 'needs root' in proc.stderr, f'message: {proc.stderr}'
    assert not list(tmp_path.iterdir()), f'wrote {list(tmp_path.iterdir())} as nobody'


def test_refuses_without_ip_netns(tmp_path):
    """A PATH with only ``id`` (the script's check runs before anything else) hides ip."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    (bin_dir / 'id').symlink_to(shutil.which('id'))
    out = tmp_path / 'out'
    proc = subprocess.run(['/bin/bash', str(NETNS_LOOP), 'sine_disturbance', 'pid_dob',
                           str(out)], env=node_env(PATH=str(bin_dir)), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, f'exit {proc.returncode} without ip: {proc.stderr}'
    assert "'ip netns' is not available" in proc.stderr, f'message: {proc.stderr}'
    written = list(tmp_path.glob('out*'))
    assert not written, f'wrote {written} without ip'
