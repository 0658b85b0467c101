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
The plant's live view: a real WebSocket client receives the joint states of a running loop.

``scripts/run_experiment.sh`` runs a 3-s lockstep experiment (separate nodes,
and the composed ``servo``) with the recorder and ``foxglove_port`` set on the
plant; lockstep, so that the test does not depend on this host meeting a
realtime period (``bench/bench_foxglove.py`` measures that). The test connects
with the ``websockets`` client (:mod:`foxglove_client`), speaking the Foxglove
WebSocket protocol as the Foxglove app does (subprotocol ``foxglove.sdk.v1``:
``serverInfo`` and ``advertise`` JSON from the server, a ``subscribe`` op from
the client, binary ``Message Data`` frames: opcode 1, the subscription id as
uint32, the log time as uint64, the payload). The payloads are CDR joint
states of the running loop: they decode, name the plant's joint, their stamps
lie on the 1-ms step grid and advance, and they are the bag's own messages
(the same bytes, stamp for stamp). The run ends as it does without the view
(exit 0). The bag the recorder wrote has every field the shipped Foxglove and
PlotJuggler layouts plot. A port in use is refused in one line.
"""

import socket
import sys
import time

from dob_servo.bag.reader import BagReader
from dob_servo.bag.typedefs import message_definition
from dob_servo.report import layouts
from dob_servo.wire import cdr, topics
import pytest
from ros_helpers import REPO, run_executable, VENV

sys.path.insert(0, str(REPO / 'bench'))
from foxglove_client import FoxgloveViewer, SUBPROTOCOLS  # noqa: E402, I100
from test_viewers import flattened_fields, foxglove_paths, plotjuggler_curves  # noqa: E402

pytest.importorskip('websockets.sync.client')
pytest.importorskip('foxglove')

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
DURATION = 3.0
DT_NS = 1_000_000


def free_port():
    """Return a TCP port nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


@pytest.mark.parametrize('composed', [False, True], ids=['plant', 'servo'])
def test_live_view_serves_the_joint_states(tmp_path, composed):
    port = free_port()
    viewer = FoxgloveViewer(port, time.monotonic() + 120.0, topics=[topics.JOINT_STATES])
    viewer.start()
    bag = tmp_path / 'run'
    args = [str(RUN_EXPERIMENT), *(['--composed'] if composed else []), 'step_disturbance',
            'pid_dob', str(bag)]
    code, out, err = run_executable(
        'bash', args, timeout=300.0, DOB_SERVO_VENV=str(VENV),
        DOB_SERVO_PLANT_ARGS=f'-p duration:={DURATION} -p foxglove_port:={port}')
    viewer.deadline = time.monotonic() + 2.0
    viewer.join(timeout=10.0)
    log = (tmp_path / 'run.log').read_text(encoding='utf-8', errors='replace')
    assert code == 0, f'run_experiment.sh failed ({code}):\n{out}\n{err}\n{log}'
    assert f'live view: Foxglove WebSocket on ws://127.0.0.1:{port}' in log, \
        f'the plant did not announce its live view:\n{log}'
    assert viewer.error is None, f'viewer failed: {viewer.error!r}'
    assert viewer.subprotocol in SUBPROTOCOLS, f'subprotocol {viewer.subprotocol}'
    assert len(viewer.channels) == 1, f'channels subscribed: {viewer.channels}'
    channel = viewer.channels[1]
    assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding']) == \
        ('cdr', topics.JOINT_STATE_TYPE, 'ros2msg'), f'channel: {channel}'
    assert channel['schema'] == message_definition(topics.JOINT_STATE_TYPE), \
        'the schema is not the ros2msg definition of JointState'
    frames = viewer.received(topics.JOINT_STATES)
    steps = int(round(DURATION * 1e9 / DT_NS))
    # The viewer subscribes while the recorder and the nodes start: it sees the run but what
    # the best-effort relay (SCHED_IDLE) dropped behind a lockstep loop on a loaded host.
    assert len(frames) >= steps // 10, f'{len(frames)} joint states of {steps} steps received'
    assert len(frames) == len(viewer.frames), 'frames of another subscription'
    stamps = []
    for payload in frames:
        stamp, names, position, _, _ = cdr.decode_joint_state(payload)
        assert names == ['servo'] and len(position) == 1, f'joint state {names} {position}'
        stamps.append(stamp)
    assert all(s % DT_NS == 0 for s in stamps), f'stamps off the step grid: {stamps[:5]}'
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'stamps do not advance'
    with BagReader(str(bag)) as recorded:
        by_stamp = {cdr.decode_clock(data): data
                    for _, _, data, _ in recorded.messages([topics.JOINT_STATES])}
    differ = [s for s, payload in zip(stamps, frames) if by_stamp.get(s) != payload]
    assert not differ, f'{len(differ)} joint states differ from the bag, first at {differ[:3]}'
    mcap = next(bag.glob('*.mcap'))
    pj_names, fox_names = flattened_fields(mcap)
    fox = foxglove_paths(layouts.foxglove_layout())
    missing = [path for paths in fox.values() for path, _ in paths if path not in fox_names]
    missing += [name for names in plotjuggler_curves(layouts.plotjuggler_layout()).values()
                for name in names if name not in pj_names]
    assert not missing, f'layout series not in the recorded bag: {missing}'


def test_a_port_in_use_is_refused():
    """A ``foxglove_port`` another process listens on stops the plant at start-up: one line."""
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, out, err = run_executable(VENV / 'bin' / 'plant',
                                        ['--ros-args', '-p', f'foxglove_port:={port}'])
    lines = err.strip().splitlines()
    assert code == 2, f'exit {code}:\n{out}\n{err}'
    assert len(lines) == 1 and f'foxglove_port {port}' in lines[0] and \
        'in use' in lines[0], f'stderr: {err!r}'
