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
A recorder that loses at most a fraction of a second (issue 12, requirement 4).

Real processes over DDS: ``scripts/run_experiment.sh`` runs the four servo
nodes and the recorder, and the tests act on the recorder by its PID (from
the run's log, ``started recorder, pid N``):

- SIGKILL at a seeded random time (printed; ``DOB_SERVO_KILL_SEED`` repeats
  one) in a lockstep and in a realtime run: the script exits 1 naming
  ``dob-servo bag recover OUT``; that exact command recovers a bag that
  every reader opens, whose ``/joint_states`` run contiguously from step 0
  and whose every servo topic reaches ``kill - chunk_period - MARGIN``
  (publish time, the rmw source stamp on the system clock). The chunk size is
  64 MiB there, so only the age of a chunk can close it: with ``chunk_period``
  0 (the size-only recorder before) nothing of the run is on disk.
- Zero loss in realtime at 1 kHz beside two CPU hogs (children of this test,
  killed by PID): every one of the 8000 steps of each servo topic is in the
  bag, no stamp is missing.
- A full disk (a 2-MB tmpfs; root only, skipped otherwise): the recorder exits
  1 with one line and no traceback, ``bag recover`` reads what it wrote; a
  recover onto the full disk fails with one line and changes nothing, and the
  retry once space is freed works.
"""

import os
from pathlib import Path
import random
import re
import shlex
import signal
import subprocess
import time

from dob_servo.bag.reader import BagReader, MCAP_MAGIC, read_metadata
from dob_servo.bag.recover import scan_mcap
from dob_servo.bag.series import load_run
from dob_servo.core.param_tables import RECORDER_PARAMETERS
from dob_servo.wire import topics
import numpy as np
import pytest
from ros_helpers import BIN, CpuHogs, DOMAIN, node_env, PATIENCE, REPO
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
CHUNK_PERIOD = next(p.default for p in RECORDER_PARAMETERS if p.name == 'chunk_period')
#: Beyond ``chunk_period``, what a SIGKILL may lose (s): messages not yet taken from
#: DDS or still in the disk thread's queue (woken every 20 ms), on a loaded 2-core host
#: where the recorder shares a core with the loop and the hogs: its largest backlog was
#: 762 messages of one 1-kHz topic (0.76 s). The test's 64-MiB chunks make a size-only
#: recorder lose everything, far beyond. Measured losses: ``docs/BAGS.md`` (Durability).
MARGIN = 1.0
#: The servo topics every step of the loop publishes once (the plant's step count).
STEP_TOPICS = (topics.JOINT_STATES, topics.PLANT_STATE, topics.COMMAND,
               topics.CONTROLLER_STATE)
STEPS = 8000


def big_chunks_params(tmp_path):
    """Write a params file with 64-MiB chunks: only chunk_period closes one in a run."""
    path = tmp_path / 'big_chunks.yaml'
    path.write_text(yaml.safe_dump(
        {'/recorder': {'ros__parameters': {'chunk_size': 64 * 1024 * 1024}}}),
        encoding='utf-8')
    return path


class Run:
    """scripts/run_experiment.sh as a child process (own session), output in files."""

    def __init__(self, out, mode, *options, experiment='sine_disturbance', duration=8.0,
                 **env):
        self.out = Path(out)
        self.log = Path(f'{out}.log')
        self.stdout_path = self.out.parent / f'{self.out.name}.stdout'
        self.stderr_path = self.out.parent / f'{self.out.name}.stderr'
        self._stdout = open(self.stdout_path, 'w', encoding='utf-8')
        self._stderr = open(self.stderr_path, 'w', encoding='utf-8')
        argv = ['bash', str(RUN_EXPERIMENT), *map(str, options), experiment, 'pid_dob',
                str(out), mode]
        self.proc = subprocess.Popen(
            argv, env=node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={duration}', **env),
            stdout=self._stdout, stderr=self._stderr, stdin=subprocess.DEVNULL,
            start_new_session=True)

    def pid_of(self, name, timeout=PATIENCE):
        """Return the PID of node `name`, from the log line the script writes at its start."""
        pattern = re.compile(rf'run_experiment.sh: started {name}, pid (\d+)')
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            found = pattern.search(self.log.read_text(encoding='utf-8')) \
                if self.log.exists() else None
            if found:
                return int(found.group(1))
            assert self.proc.poll() is None, f'run_experiment.sh ended: {self.output()}'
            time.sleep(0.02)
        raise AssertionError(f'no pid of {name} in {self.log} within {timeout} s')

    def wait(self, timeout=300.0):
        """Wait for the script; return its exit code (kill its session on timeout)."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise AssertionError(f'run_experiment.sh did not end in {timeout} s') from None

    def output(self):
        """Return the script's stdout, stderr and the run's log."""
        for stream in (self._stdout, self._stderr):
            stream.flush()
        log = self.log.read_text(encoding='utf-8', errors='replace') if self.log.exists() \
            else ''
        stdout = self.stdout_path.read_text(encoding='utf-8')
        stderr = self.stderr_path.read_text(encoding='utf-8')
        return f'--- stdout ---\n{stdout}\n--- stderr ---\n{stderr}\n--- log ---\n{log}'

    def close(self):
        """Kill every process of the script's session still running, close the files."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)  # its EXIT trap stops its nodes
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
        for pid in session_members(self.proc.pid):  # nodes in their own process groups
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            self.proc.wait(timeout=10)
        self._stdout.close()
        self._stderr.close()


def session_members(session):
    """Return the PIDs of the live processes of session `session` (from /proc)."""
    members = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text(encoding='utf-8')
        except OSError:
            continue
        fields = stat.rsplit(')', 1)[1].split()
        if int(fields[3]) == session:  # after the name: state, ppid, pgrp, session
            members.append(int(entry.name))
    return members


def kill_seed():
    """Return the seed of the kill time: DOB_SERVO_KILL_SEED, or a fresh one (printed)."""
    seed = int(os.environ.get('DOB_SERVO_KILL_SEED') or random.SystemRandom().randrange(2**31))
    print(f'kill seed {seed} (DOB_SERVO_KILL_SEED={seed} repeats it)')
    return seed


def recorded_topics(mcap):
    """Return the topics with a message in the closed chunks of an MCAP file."""
    # Between the file's creation and the write of its magic (the next call; longer when
    # the recorder is starved) the file is empty: CI read it there once.
    if not mcap.exists() or mcap.stat().st_size < len(MCAP_MAGIC):
        return set()
    scan = scan_mcap(str(mcap))
    return {scan.channels[c].topic for c in {m[0] for m in scan.messages}}


def recovered_messages(bag):
    """Return ``{topic: [(publish_time_ns, data)]}`` of a bag, read with BagReader."""
    by_topic = {}
    with BagReader(str(bag)) as reader:
        for topic, _, data, publish_time in reader.messages():
            by_topic.setdefault(topic, []).append((publish_time, data))
    return by_topic


@pytest.mark.stress
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_sigkill_at_a_random_time_loses_at_most_chunk_period(tmp_path, mode):
    seed = kill_seed()
    out = tmp_path / 'killed'
    # Lockstep runs as fast as the host lets it, and a starved recorder closes its first
    # chunk late: once, beside two CPU hogs, an 8-s run had ended 0.87 s after it. 20 s
    # of steps keep the kill inside the run.
    duration = 20.0 if mode == 'lockstep' else STEPS / 1000
    steps = int(round(duration * 1000))
    run = Run(out, mode, '--params-file', big_chunks_params(tmp_path), duration=duration)
    try:
        pid = run.pid_of('recorder')
        mcap = out / 'killed_0.mcap'
        end = time.monotonic() + PATIENCE
        # The loop runs once a closed chunk (on time: 64 MiB) holds every step topic.
        while not set(STEP_TOPICS) <= set(recorded_topics(mcap)):
            assert run.proc.poll() is None, f'the run ended early:\n{run.output()}'
            assert time.monotonic() < end, f'no chunk written within {PATIENCE} s'
            time.sleep(0.05)
        delay = random.Random(seed).uniform(0.0, 2.0)
        time.sleep(delay)
        os.kill(pid, signal.SIGKILL)
        kill_ns = time.time_ns()
        code = run.wait()
        output = run.output()
    finally:
        run.close()
    what = f'{mode}, seed {seed}, kill {delay:.3f} s after the first chunk'
    assert code == 1, f'{what}: run_experiment.sh exited {code} with a killed recorder:\n' \
        f'{output}'
    err = run.stderr_path.read_text(encoding='utf-8')
    hint = re.search(r'with: (dob-servo bag recover .+)$', err, re.MULTILINE)
    assert hint and shlex.split(hint.group(1)) == ['dob-servo', 'bag', 'recover', str(out)], \
        f'{what}: the script does not name the recover command:\n{err}'
    argv = [str(BIN / 'dob-servo'), *shlex.split(hint.group(1))[1:]]
    done = subprocess.run(argv, env=node_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f'{what}: {hint.group(1)} failed: {done.stderr}'
    recovered = Path(f'{out}.recovered')
    messages = recovered_messages(recovered)
    run_data = load_run(str(recovered))  # every message decodes
    from rosbags.rosbag2 import Reader
    with Reader(recovered) as rdr:
        assert rdr.message_count == read_metadata(str(recovered))['message_count'], \
            f'{what}: rosbags and metadata.yaml disagree'
    stamps = np.round(np.asarray(run_data.joint_states['t']) * 1000).astype(int)
    assert 0 < len(stamps) < steps, \
        f'{what}: {len(stamps)} of {steps} joint states recovered; the kill was not during ' \
        'the run'
    np.testing.assert_array_equal(stamps, np.arange(len(stamps)),
                                  err_msg=f'{what}: /joint_states not contiguous from step 0')
    lost = {}
    for topic in STEP_TOPICS + (topics.DISTURBANCE,):
        last_ns = max(p for p, _ in messages.get(topic, [(0, b'')]))
        lost[topic] = (kill_ns - last_ns) / 1e9
    print(f'{what}: lost before the kill (s): {lost}')
    bound = CHUNK_PERIOD + MARGIN
    assert max(lost.values()) <= bound, \
        f'{what}: a SIGKILL lost more than {bound} s (chunk_period + margin): {lost}'


@pytest.mark.stress
def test_realtime_under_two_cpu_hogs_records_every_message(tmp_path):
    out = tmp_path / 'loaded'
    with CpuHogs(2):
        run = Run(out, 'realtime')
        try:
            code = run.wait()
            output = run.output()
        finally:
            run.close()
    assert code == 0, f'the realtime run failed:\n{output}'
    data = load_run(str(out))
    counts = {topic: data.topics.get(topic, 0) for topic in STEP_TOPICS}
    print(f'realtime under two hogs: {data.topics}; '
          + ''.join(line for line in output.splitlines(keepends=True)
                    if 'largest backlog' in line or 'done:' in line))
    # In realtime the controller answers the newest joint state and skips (and counts) the
    # ones it could not answer in time: it publishes one command and one state for each
    # joint state it answered, the plant one of each per step.
    answered = re.search(r"\[controller\] \d+ steps; faults .*'skipped_joint_states': (\d+)",
                         output)
    assert answered, f'no closing summary of the controller in the output:\n{output}'
    controller_steps = STEPS - int(answered.group(1))
    assert controller_steps > STEPS // 2, f'the controller answered {controller_steps} steps'
    published = {topics.JOINT_STATES: STEPS, topics.PLANT_STATE: STEPS,
                 topics.COMMAND: controller_steps, topics.CONTROLLER_STATE: controller_steps}
    assert counts == {topic: published[topic] for topic in STEP_TOPICS}, \
        f'messages lost in realtime: recorded {counts}, published {published}'
    series_of = {topics.JOINT_STATES: data.joint_states, topics.PLANT_STATE: data.plant,
                 topics.COMMAND: data.command, topics.CONTROLLER_STATE: data.controller}
    for name, series in series_of.items():
        steps = np.round(np.sort(np.asarray(series['t'])) * 1000).astype(int)
        if published[name] == STEPS:
            np.testing.assert_array_equal(steps, np.arange(STEPS),
                                          err_msg=f'{name}: stamps missing in realtime')
        else:  # one per answered joint state: distinct steps of the run
            assert np.unique(steps).size == steps.size and 0 <= steps[0] \
                and steps[-1] < STEPS, f'{name}: stamps not distinct steps of the run'
    disturbance = np.round(np.sort(np.asarray(data.disturbance['t'])) * 1000).astype(int)
    np.testing.assert_array_equal(disturbance, np.arange(len(disturbance)),
                                  err_msg='/servo/disturbance: stamps missing in realtime')
    assert len(disturbance) >= STEPS, f'{len(disturbance)} disturbances, fewer than the steps'


# -- a full disk ------------------------------------------------------------------------------

@pytest.fixture
def tiny_disk(tmp_path):
    """Mount a 2-MB tmpfs (root only); unmount it afterwards."""
    if os.geteuid() != 0:
        pytest.skip('the full-disk test mounts a 2-MB tmpfs and needs root')
    disk = tmp_path / 'disk'
    disk.mkdir()
    mounted = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs: {mounted.stderr.strip()}')
    try:
        yield disk
    finally:
        subprocess.run(['umount', '-l', str(disk)], check=True)


def contents(directory):
    """Return ``{name: bytes}`` of the files of `directory` (recursive)."""
    return {str(p.relative_to(directory)): p.read_bytes()
            for p in sorted(Path(directory).rglob('*')) if p.is_file()}


def test_full_disk_stops_the_recorder_with_one_line_then_recover(tiny_disk, tmp_path):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    filler = tiny_disk / 'filler'
    filler.write_bytes(b'\0' * (1200 * 1024))  # freed later, for the recover retry
    bag = tiny_disk / 'full'
    log = open(tmp_path / 'recorder.log', 'w+', encoding='utf-8')
    proc = subprocess.Popen(
        [str(BIN / 'recorder'), '--ros-args', '-p', f'output:={bag}', '-p', 'compression:=none',
         '-p', 'chunk_size:=65536', '-p', "parameter_nodes:=['']",
         '-p', f'topics:=[{topics.JOINT_STATES}]'],
        env=node_env(), stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    node = rclpy.create_node('full_disk_publisher', context=context)
    try:
        pub = node.create_publisher(JointState, topics.JOINT_STATES, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        msg = JointState()
        msg.name = ['axis']
        msg.position = [0.5] * 100
        end = time.monotonic() + PATIENCE
        while pub.get_subscription_count() == 0:
            assert proc.poll() is None and time.monotonic() < end, 'the recorder did not start'
            time.sleep(0.02)
        sent = 0
        while proc.poll() is None:  # about 2 kB a message: the disk is full after ~400
            assert time.monotonic() < end and sent < 100_000, \
                f'the recorder still runs after {sent} messages on a 2-MB disk'
            msg.velocity = [float(sent)]
            pub.publish(msg)
            sent += 1
            time.sleep(0.001)
        code = proc.wait(timeout=PATIENCE)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    log.seek(0)
    output = log.read()
    log.close()
    errors = [line for line in output.splitlines() if 'error' in line.lower()]
    assert code == 1, f'exit code {code} on a full disk, expected 1 (a fault):\n{output}'
    assert 'Traceback' not in output, f'a traceback on a full disk:\n{output}'
    assert len(errors) == 1 and 'No space left on device' in errors[0] and \
        f'dob-servo bag recover {bag}' in errors[0], f'not one clear line:\n{output}'
    elsewhere = tmp_path / 'elsewhere'
    done = subprocess.run([str(BIN / 'dob-servo'), 'bag', 'recover', str(bag), '-o',
                           str(elsewhere)], env=node_env(), capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, f'recover of the full-disk bag failed: {done.stderr}'
    count = read_metadata(str(elsewhere))['message_count']
    with BagReader(str(elsewhere)) as reader:
        read = sum(1 for _ in reader.messages())
    assert count == read > 0, f'{count} messages recovered, {read} read'
    # Recover beside the bag, on the full disk: one line, nothing changed, no temporary file.
    before = contents(tiny_disk)
    done = subprocess.run([str(BIN / 'dob-servo'), 'bag', 'recover', str(bag)],
                          env=node_env(), capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 1 and len(lines) == 1 and 'unchanged' in lines[0], \
        f'recover onto a full disk: exit {done.returncode}, {lines}'
    assert contents(tiny_disk) == before, 'a failed recover changed the disk'
    filler.unlink()
    done = subprocess.run([str(BIN / 'dob-servo'), 'bag', 'recover', str(bag)],
                          env=node_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f'the retry with space failed: {done.stderr}'
    assert read_metadata(f'{bag}.recovered')['message_count'] == count, \
        'the retry recovered a different bag'
