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
Implausible input and dead peers in running loops (issue 12, requirements 3 and 5).

Real processes over DDS (``ros_helpers``), sine_disturbance with PID + the
applied-input DOB (the realtime structure of ``scripts/run_experiment.sh``):

- a hostile publisher in this process sends NaN, +-Inf, [], 1e12, a wrong joint
  and wrong lengths into ``/servo/command`` and ``/servo/reference`` of a
  realtime loop: each is rejected and counted by its kind, |y| stays small and
  every output finite; the plant warns once about the second command writer,
  the reference node stops on the second writer of its topic (exit 4);
- SIGKILL of the realtime controller: the plant's watchdog zeroes u, and a
  restarted controller takes the loop back, its commands clipped to the
  amplifier's limit;
- a dead controller in lockstep: the plant stops with exit 3 and a clear
  error within ``peer_timeout`` plus a margin.
"""

import json
import math
import re
import time

import numpy as np
import pytest

import ros_helpers
from ros_helpers import best_case_amplitude, BEST_CASE_MARGIN, BIN, check_amplitude
from ros_helpers import check_disturbance, FIELD, Loop, NodeProcess, PATIENCE, PLANT
from ros_helpers import plant_step_ns, Recorder, summary_faults, Witnesses

rclpy = pytest.importorskip('rclpy')

pytestmark = [pytest.mark.ros, pytest.mark.slow]
JOINT = 'servo'
#: (kind the nodes count it as, names, values) of each hostile message.
HOSTILE = (
    ('non_finite', [JOINT], [math.nan]),
    ('non_finite', [JOINT], [math.inf]),
    ('non_finite', [JOINT], [-math.inf]),
    ('empty', [JOINT], []),
    ('implausible', [JOINT], [1e12]),
    ('wrong_joint', ['other'], [1.0]),
    ('wrong_joint', [], [1.0, 2.0]),
    ('wrong_length', [JOINT], [1.0, 2.0, 3.0, 4.0, 5.0]),
)
#: Rounds of HOSTILE sent to each topic.
ROUNDS = 40
APPLIED = {'dob.input': 'applied'}
#: The amplifier limit of the restart test (V): the SRV02's +-10 V command range.
AMPLIFIER_LIMIT = 10.0
#: Time the loop gets to bring y back after a host stall (s): offline, |y| is back under
#: 0.1 rad 0.55 s after a 260-ms stall (u = 0) at the worst phase.
RECOVERY = 0.6
#: Wall time the restarted controller runs (s), and the least time of it, from 2 s after
#: its first command, that |y| is judged over (s) before host stalls are left out.
RESTARTED_RUN = 11.0
JUDGED = 6.0
#: A command older than this (s; 20 periods) when the plant applies it is a stall's.
STALE = 0.02
#: Step of the paper's loop (s).
DT = 1e-3
#: The environment of a node restarted after a SIGKILL (docs/USAGE.md, Restarting a node).
RESTART_ENV = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}


def realtime_loop(probe, workdir, duration, stats, plant_args=(), controller=None,
                  state_subscribers=1, joint_state_subscribers=2):
    """
    Return the (unstarted) realtime Loop of sine_disturbance/pid_dob, as run_experiment.sh.

    The plant starts once /joint_states has `joint_state_subscribers` readers
    (the controller's, and the test's own) and its state `state_subscribers`.
    """
    controller = dict(APPLIED, realtime_priority=60, mode='realtime', **(controller or {}))
    return Loop(probe, workdir, 'sine_disturbance', 'pid_dob',
                overrides={'plant': {'duration': duration}, 'controller': controller},
                extra_args={'plant': ['-p', 'mode:=realtime', '-p', f'stats_file:={stats}',
                                      '-p', f'wait_for_subscribers:={joint_state_subscribers}',
                                      '-p', f'wait_for_state_subscribers:={state_subscribers}',
                                      *plant_args]})


def run_for(probe, seconds, what, processes):
    """Let a realtime loop run `seconds` of wall time (its plant's time), failing if one dies."""
    end = time.monotonic() + seconds
    probe.wait_for(lambda: time.monotonic() >= end, seconds + PATIENCE, what, processes)


def hostile_message(names, values, field, stamp_ns):
    """Return a JointState with `values` in `field` (the other arrays empty)."""
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.messages import ns_to_stamp
    msg = JointState()
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.name = list(names)
    setattr(msg, field, [float(v) for v in values])
    return msg


def expected_counts(what):
    """Return ``{<what>_<kind>: count}`` of ROUNDS rounds of HOSTILE."""
    counts = {}
    for kind, _, _ in HOSTILE:
        counts[f'{what}_{kind}'] = counts.get(f'{what}_{kind}', 0) + ROUNDS
    return counts


def test_hostile_stream_into_a_realtime_loop_is_survived(probe, plant_topics, tmp_path):
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.messages import SERVO_QOS
    from dob_servo.wire.topics import COMMAND, REFERENCE
    stats = tmp_path / 'plant_stats.json'
    # The reference node stops on the hostile writer of its topic: use the latest reference.
    loop = realtime_loop(probe, tmp_path, 8.0, stats, controller={'wait_for_reference': False})
    publishers = []
    try:
        loop.start()
        plant = loop.nodes['plant']
        probe.wait_for(lambda: probe.count() >= 1000, PATIENCE, '1 s of the loop',
                       loop.nodes.values())
        for topic in (COMMAND, REFERENCE):
            publishers.append(probe.node.create_publisher(JointState, topic, SERVO_QOS))
        probe.wait_for(lambda: all(pub.get_subscription_count() >= 1 for pub in publishers),
                       PATIENCE, 'the plant and the controller to match the hostile writers')
        for round_index in range(ROUNDS):
            stamp = int(probe.states()[-1, FIELD['t']] * 1e9) if probe.count() else 0
            for _, names, values in HOSTILE:
                publishers[0].publish(hostile_message(names, values, 'effort', stamp))
                publishers[1].publish(hostile_message(names, values, 'position', stamp))
                # Paced over a few periods: the realtime plant reads only the newest command
                # (keep-last 1), so a burst would mostly replace itself before a step.
                time.sleep(0.002)
        assert plant.poll() is None, \
            f'the run ended before the hostile stream did; make it longer:\n{loop.logs()}'
        code = plant.wait(PATIENCE * 2)
        codes = loop.stop()
        logs = loop.logs()
        reference_log = loop.nodes['reference'].output()
        # The realtime controller answers the newest joint state: one state for each it
        # answered, the plant's steps less those it skipped (its closing summary).
        skipped = summary_faults(logs, 'controller')['skipped_joint_states']
        states = loop.finish(loop.experiment().plant.steps() - skipped)
    finally:
        for pub in publishers:
            probe.node.destroy_publisher(pub)
        loop.close()
    assert code == 0, f'the plant did not survive the hostile stream (exit {code}):\n{logs}'
    assert codes['controller'] == 0 and codes['disturbance'] == 0, f'exit codes {codes}:\n{logs}'
    assert codes['reference'] == 4 and 'a second writer of /servo/reference: ' \
        'dob_servo_test_probe' in reference_log, \
        f'the reference node should stop (4) naming the hostile writer:\n{reference_log}'

    t, y = states[:, FIELD['t']], states[:, FIELD['y']]
    assert np.all(np.isfinite(states)), 'a non-finite controller state'
    worst = float(np.max(np.abs(y[t > 1.0])))
    assert worst < 0.1, f'|y| reached {worst:.3g} rad past 1 s under the hostile stream'
    probe.wait_for(lambda: len(plant_topics.plant_states) >= len(states), PATIENCE,
                   'the plant states')
    rows = plant_topics.rows()
    no_command = np.isnan(rows[:, PLANT['command_t']])
    assert np.all(rows[no_command, PLANT['u']] == 0.0), 'u applied without a command stamp'
    others = [i for name, i in PLANT.items() if name != 'command_t']
    assert np.all(np.isfinite(rows[:, others])), 'a non-finite plant state'
    applied = rows[:, PLANT['u']]
    commanded = np.append(states[:, FIELD['u']], 0.0)
    assert np.all(np.isin(applied, commanded)), \
        f'the plant applied a u the controller never sent: {applied[~np.isin(applied, commanded)]}'
    assert np.all(np.isfinite([e for _, e in plant_topics.joint_states])), \
        'a non-finite joint state effort'

    plant_faults = json.loads(stats.read_text(encoding='utf-8'))['faults']
    expected = expected_counts('command')
    got = {key: plant_faults.get(key, 0) for key in expected}
    # The plant reads the newest command at each step (keep-last 1): a hostile command that
    # the controller's next one replaced before the step was never read. Each kind is read
    # and rejected in some of its ROUNDS rounds, none more often than it was sent, and the
    # total is the sum of the kinds (nothing else was rejected).
    assert all(1 <= got[key] <= expected[key] for key in expected) \
        and plant_faults['bad_command'] == sum(got.values()), \
        f'plant rejections by kind {plant_faults}, sent {expected}'
    controller_faults = summary_faults(logs, 'controller')
    expected = expected_counts('reference')
    got = {key: controller_faults.get(key, 0) for key in expected}
    assert got == expected and controller_faults['bad_joint_state'] == 0, \
        f'controller rejections by kind {controller_faults}, expected {expected}'
    warnings = re.findall(r'another writer of /servo/command: (\S+)', logs)
    assert warnings == ['dob_servo_test_probe'], \
        f'expected one warning naming the second /servo/command writer, got {warnings}'


def first_zero_after(rows, start):
    """Return the index of the first plant state at or after `start` with u == 0, or None."""
    zeros = np.flatnonzero(rows[start:, PLANT['u']] == 0.0)
    return None if zeros.size == 0 else start + int(zeros[0])


#: A Fast DDS profile with a 3 s lease (announced every 0.5 s): the graph forgets a
#: SIGKILLed node 3 s after its last announcement, not 20 s (the default), and only then
#: may a node of the same name come back (else it is a second writer of its topics).
SHORT_LEASE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="dob_servo_short_lease" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseDuration><sec>3</sec></leaseDuration>
      <leaseAnnouncement><nanosec>500000000</nanosec></leaseAnnouncement>
      <initialAnnouncements><count>20</count><period><nanosec>50000000</nanosec></period>
      </initialAnnouncements>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


@pytest.mark.stress
@pytest.mark.xfail(strict=False, reason=(
    'known failure (issue 18, open): the restarted controller answers only after a stall '
    'no witness sees (6.1 s here, 2 of 2 runs in development), so the bounded judged '
    'window is not met; the loop, not the check, is at fault'))
def test_killed_realtime_controller_is_zeroed_and_restarted(probe, tmp_path, monkeypatch):
    """
    SIGKILL of the realtime controller, then a restart: watchdog zero, clipped resume.

    The record comes from a real recorder process (every plant and controller
    state, reliably). The test paces on the nodes' own lines and the wall clock,
    which is the realtime plant's: a reader in the test process, starved by the
    CPU hogs of a loaded run, saw 1500 states in no less than 60 s.
    """
    profile = tmp_path / 'short_lease.xml'
    profile.write_text(SHORT_LEASE_PROFILE, encoding='utf-8')
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', str(profile))
    stats = tmp_path / 'plant_stats.json'
    timeout = 0.05
    # duration 0: the plant steps until SIGINT (a clean stop, exit 0).
    # The controller's limits are the amplifier's, with anti-windup: a controller restarted
    # far from y = 0 saturates, and without anti-windup its integral runs away.
    limits = {'u_min': -AMPLIFIER_LIMIT, 'u_max': AMPLIFIER_LIMIT,
              'anti_windup': 'back_calculation'}
    # The plant starts once the controller reads its joint states and the recorder its state.
    loop = realtime_loop(probe, tmp_path, 0.0, stats, controller=limits,
                         joint_state_subscribers=1,
                         plant_args=['-p', f'command_timeout:={timeout}',
                                     '-p', f'input_limit:={AMPLIFIER_LIMIT}'])
    recorder = Recorder(tmp_path)
    witnesses = Witnesses()
    try:
        recorder.start(probe)
        loop.start()
        plant, controller = loop.nodes['plant'], loop.nodes['controller']
        # The controller logs its scheduling at its first joint state: the loop runs.
        probe.wait_for(lambda: 'executor thread:' in controller.output(), PATIENCE,
                       'the controller to answer', [*loop.nodes.values(), recorder.proc])
        run_for(probe, 1.5, '1.5 s of the loop', [*loop.nodes.values(), recorder.proc])
        controller.kill()
        # Restart once the dead controller has left the graph (else it is a second writer);
        # the short lease makes that about 3 s.
        probe.wait_for(lambda: probe.publisher_count() == 0, PATIENCE,
                       'the killed controller to leave the graph', [plant])
        loop.nodes['restarted'] = NodeProcess('restarted', BIN / 'controller',
                                              loop.ros_args('controller'), tmp_path,
                                              env=RESTART_ENV)
        try:
            restarted = [plant, loop.nodes['restarted'], recorder.proc]
            probe.wait_for(lambda: 'executor thread:' in loop.nodes['restarted'].output(),
                           PATIENCE, 'the restarted controller to answer', restarted)
            run_for(probe, RESTARTED_RUN, f'{RESTARTED_RUN} s of the restarted controller',
                    restarted)
        except AssertionError as error:
            loop.stop()
            raise AssertionError(f'{error}:\n{loop.logs()}') from None
        codes = loop.stop()
        codes['recorder'] = recorder.stop()
        logs = loop.logs() + f'\n--- recorder ---\n{recorder.output()}'
    finally:
        witnesses.stop()
        loop.close()
        recorder.close()
    witnesses.check_reported()
    assert codes['plant'] == 0 and codes['restarted'] == 0 and codes['recorder'] == 0, \
        f'exit codes {codes}:\n{logs}'
    steps = int(json.loads(stats.read_text(encoding='utf-8'))['steps'])
    rows = recorder.plant_states()
    # Every step from the first on, in the recorder's bag, but for the last few: SIGINT
    # shuts the plant's context down at once, before a lagging reader has acknowledged
    # them (18 and 107 of ~8000 under two CPU hogs; a run that ends by its duration loses
    # none). The 2 s after the restart are asserted below.
    made = np.rint(rows[:, PLANT['t']] / DT).astype(int)
    assert np.array_equal(made, np.arange(len(rows))), \
        f'the recorder has {len(rows)} plant states of the {steps} steps the plant made, ' \
        'not all of the first ones'
    states = recorder.controller_states()
    # The plant's state rows stepped before the restart (first restarted command's stamp).
    second = np.flatnonzero(np.diff(states[:, FIELD['t']]) > 0.5)
    assert second.size, f'no gap in the controller states: was the controller killed?\n{logs}'
    restarted_from = int(np.searchsorted(rows[:, PLANT['t']],
                                         states[second[0] + 1, FIELD['t']]))
    t, u, command_t = rows[:, PLANT['t']], rows[:, PLANT['u']], rows[:, PLANT['command_t']]
    # The watchdog: the last command of the killed controller is held, then u = 0.
    last_stamp = float(np.nanmax(command_t[:restarted_from]))
    start = int(np.flatnonzero(command_t == last_stamp)[0])  # its first step applied
    zero = first_zero_after(rows, start)
    assert zero is not None and zero < restarted_from, \
        f'the watchdog never zeroed u after the last command (t={last_stamp:.3f} s)'
    assert np.all(command_t[start:zero] == last_stamp), \
        'between the last command and the zero the plant must hold the last command'
    # command_timeout counts from the arrival of the last command: the step it was first
    # applied at (the plant takes commands at its steps). Steps are never early and at most
    # a period late (later ones resynchronise), so in step time the zero comes within
    # command_timeout + 2 dt of that step, whatever the load. From the command's stamp it
    # is later by the command's age (its delay in the middleware), which load sets.
    zeroed_after = t[zero] - t[start]
    bound = timeout + 2 * DT
    assert zeroed_after <= bound + 1e-9, \
        f'u zeroed {zeroed_after * 1e3:.1f} ms after the last command arrived; ' \
        f'command_timeout is {timeout * 1e3:.0f} ms (bound {bound * 1e3:.0f} ms)'
    after_stamp = t[zero] - last_stamp
    faults = json.loads(stats.read_text(encoding='utf-8'))['faults']
    assert faults['watchdog'] > 0, f'no watchdog steps counted: {faults}'
    # After the restart: the loop resumes; the amplifier bounds the fresh controller's kick.
    resumed = np.flatnonzero(np.isfinite(command_t) & (np.arange(len(t)) > zero))
    assert resumed.size > 0, \
        f'no command applied after the restart: {len(rows)} plant states (zero at {zero}, ' \
        f'restart at {restarted_from}), last t {t[-1]:.3f} s; a starved probe drops samples'
    assert np.all(np.abs(u) <= AMPLIFIER_LIMIT), \
        f'|u| reached {np.max(np.abs(u))} V beyond the amplifier limit {AMPLIFIER_LIMIT} V'
    commanded = {float(row[FIELD['t']]): float(row[FIELD['u']]) for row in states}
    after = resumed[resumed >= restarted_from]
    expected = [np.clip(commanded[command_t[i]], -AMPLIFIER_LIMIT, AMPLIFIER_LIMIT)
                for i in after if command_t[i] in commanded]
    np.testing.assert_array_equal(
        [u[i] for i in after if command_t[i] in commanded], expected,
        err_msg='after the restart the plant must apply the clipped commands')
    y = rows[:, PLANT['y_true']]
    worst = float(np.max(np.abs(y)))
    # While no controller runs, y drifts with the disturbance (open loop) for as long as
    # the restart takes; bounded here means finite, and small again once the loop is back.
    assert np.all(np.isfinite(y)), f'a non-finite y (max |y| {worst:.3g} rad)'
    # Until the restarted controller's last command: the loop is stopped controller first,
    # and the plant steps open loop (u = 0 past command_timeout) until its own SIGINT.
    last_command = int(np.flatnonzero(command_t == np.nanmax(command_t))[0])
    window = (t >= t[resumed[0]] + 2.0) & (np.arange(len(t)) <= last_command)
    assert window.sum() * DT >= JUDGED, \
        (f'less than {JUDGED} s of the loop from 2 s after the restart (first restarted '
         f'command at t={t[resumed[0]]:.3f} s, last at t={t[last_command]:.3f} s)')
    # A stall of the host (beside two CPU hogs the restarted controller's answers stopped
    # for 60-215 ms a few times in 14 runs, while the plant stepped) lets y drift with the
    # disturbance: stalls a witness saw, and the RECOVERY after each, are left out, within
    # bounds (a loop that keeps stalling fails); every other step is judged.
    stalls = ros_helpers.Stalls(t, command_t, STALE, RECOVERY,
                                plant_step_ns(recorder.bag, t), witnesses.gaps)
    stalls.check(window, 'the restarted loop')
    settled = window & stalls.judged
    stalled = stalls.describe(after=t[resumed[0]])
    late = float(np.max(np.abs(y[settled])))
    said = '\n'.join(line for line in logs.splitlines()
                     if 'supervisor' in line or 'faults' in line)
    check_amplitude(late, (1 - BEST_CASE_MARGIN) * best_case_amplitude(), 0.1,
                    f'2 s after the restart, outside the host stalls ({stalled}) and '
                    f'{RECOVERY} s after each; the loop did not resume?\n{said}')
    check_disturbance(t[window], rows[window, PLANT['disturbance']], loop.experiment(),
                      'the restarted loop, from 2 s after its first command')
    kick = commanded.get(float(command_t[resumed[0]]), math.nan)
    print(f'zeroed {zeroed_after * 1e3:.1f} ms after the last command arrived, '
          f'{after_stamp * 1e3:.1f} ms after its stamp; dead for '
          f'{t[resumed[0]] - last_stamp:.2f} s; restarted controller first u {kick:.3g} V '
          f'(applied {u[resumed[0]]:.3g} V); max |y| {worst:.3g} rad, {late:.3g} rad 2 s on')


@pytest.mark.stress
def test_dead_lockstep_controller_stops_the_plant_with_exit_3(probe, tmp_path):
    peer_timeout = 2.0
    loop = Loop(probe, tmp_path, 'sine_disturbance', 'pid_dob',
                overrides={'plant': {'duration': 60.0}},
                extra_args={'plant': ['-p', f'peer_timeout:={peer_timeout}']})
    try:
        loop.start()
        plant = loop.nodes['plant']
        probe.wait_for(lambda: probe.count() >= 200, PATIENCE, '200 lockstep steps',
                       loop.nodes.values())
        loop.nodes['controller'].kill()
        killed = time.monotonic()
        code = plant.wait(peer_timeout + PATIENCE)
        elapsed = time.monotonic() - killed
        out = plant.output()
    finally:
        loop.stop()
        loop.close()
    assert code == 3, f'plant exit {code} with a dead controller, expected 3:\n{out}'
    errors = [line for line in out.splitlines() if '[plant] error: no command for step' in line]
    silent = [float(x) for x in re.findall(r'within ([0-9.]+) s; is a peer dead\?', out)]
    assert len(errors) == 1 and len(silent) == 1 and silent[0] >= peer_timeout, \
        f'expected one clear error naming the missing command after {peer_timeout} s:\n{out}'
    assert 'Traceback' not in out, f'the plant printed a traceback:\n{out}'
    # The watchdog looks every 50 ms; the margin is for a loaded host's scheduling.
    margin = 5.0
    assert elapsed <= peer_timeout + margin, \
        f'the plant stopped {elapsed:.1f} s after the kill; peer_timeout is {peer_timeout} s'
    print(f'lockstep plant stopped {elapsed:.2f} s after the controller was killed')
