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
and the composed ``servo``; lockstep, so that the test does not depend on this
host meeting a realtime period, which ``bench/bench_foxglove.py`` measures) with the recorder and ``foxglove_port`` set on the
plant. This test connects with the ``websockets`` client, speaking the Foxglove
WebSocket protocol as the Foxglove app does (subprotocol ``foxglove.sdk.v1``:
``serverInfo`` and ``advertise`` JSON from the server, a ``subscribe`` op from
the client, binary ``Message Data`` frames: opcode 1, the subscription id as
uint32, the log time as uint64, the payload). The payloads are CDR joint
states of the running loop: they decode, name the plant's joint, their stamps
lie on the 1-ms step grid and advance, and they are the bag's own messages
(the same bytes, stamp for stamp). The run ends as it does without the view
(exit 0, every step run).
"""

import json
import socket
import struct
import threading
import time

from dob_servo.bag.reader import BagReader
from dob_servo.bag.typedefs import message_definition
from dob_servo.wire import cdr, topics
import pytest
from ros_helpers import REPO, run_executable, VENV

websockets_client = pytest.importorskip('websockets.sync.client')
pytest.importorskip('foxglove')

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
DURATION = 3.0
DT_NS = 1_000_000
SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
#: Opcode of a binary Message Data frame, and its header (opcode, subscription, log time).
MESSAGE_DATA = 1
HEADER = struct.Struct('<BIQ')
SUBSCRIPTION = 7


def free_port():
    """Return a TCP port nothing listens on now."""
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


class Viewer(threading.Thread):
    """A Foxglove WebSocket client subscribing to ``/joint_states``, in a thread."""

    def __init__(self, port, deadline):
        super().__init__(daemon=True)
        self.port, self.deadline = port, deadline
        self.subprotocol = None
        self.channel = None
        self.frames = []  # (subscription, log time, payload)
        self.error = None

    def run(self):
        try:
            self._run()
        except Exception as error:  # noqa: BLE001 - reported by the test
            self.error = error

    def _connect(self):
        while time.monotonic() < self.deadline:
            try:
                return websockets_client.connect(
                    f'ws://127.0.0.1:{self.port}', subprotocols=SUBPROTOCOLS, max_size=None,
                    open_timeout=2.0)
            except OSError:
                time.sleep(0.1)
        raise AssertionError(f'no WebSocket server on port {self.port}')

    def _run(self):
        with self._connect() as ws:
            self.subprotocol = ws.subprotocol
            while time.monotonic() < self.deadline:
                try:
                    frame = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                except Exception:  # noqa: BLE001 - the server went with the run
                    return
                if isinstance(frame, str):
                    self._on_json(ws, json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    op, subscription, log_time = HEADER.unpack_from(frame)
                    self.frames.append((subscription, log_time, bytes(frame[HEADER.size:])))

    def _on_json(self, ws, message):
        if message.get('op') != 'advertise':
            return
        for channel in message['channels']:
            if channel['topic'] == topics.JOINT_STATES and self.channel is None:
                self.channel = channel
                ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                    {'id': SUBSCRIPTION, 'channelId': channel['id']}]}))


@pytest.mark.parametrize('composed', [False, True], ids=['plant', 'servo'])
def test_live_view_serves_the_joint_states(tmp_path, composed):
    port = free_port()
    viewer = Viewer(port, time.monotonic() + 120.0)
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
    channel = viewer.channel
    assert channel is not None, 'no /joint_states channel advertised'
    assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding']) == \
        ('cdr', topics.JOINT_STATE_TYPE, 'ros2msg'), f'channel: {channel}'
    assert channel['schema'] == message_definition(topics.JOINT_STATE_TYPE), \
        'the schema is not the ros2msg definition of JointState'
    frames = viewer.frames
    steps = int(round(DURATION * 1e9 / DT_NS))
    # The viewer subscribes while the recorder and the nodes start: it sees the run but what
    # the best-effort relay (nice 19) dropped behind a lockstep loop on a loaded host.
    assert len(frames) >= steps // 10, f'{len(frames)} joint states of {steps} steps received'
    assert {s for s, _, _ in frames} == {SUBSCRIPTION}, 'frames of another subscription'
    stamps = []
    for _, _, payload in frames:
        stamp, names, position, _, _ = cdr.decode_joint_state(payload)
        assert names == ['servo'] and len(position) == 1, f'joint state {names} {position}'
        stamps.append(stamp)
    assert all(s % DT_NS == 0 for s in stamps), f'stamps off the step grid: {stamps[:5]}'
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'stamps do not advance'
    with BagReader(str(bag)) as recorded:
        by_stamp = {cdr.decode_clock(data): data
                    for _, _, data, _ in recorded.messages([topics.JOINT_STATES])}
    differ = [s for s, (_, _, payload) in zip(stamps, frames) if by_stamp.get(s) != payload]
    assert not differ, f'{len(differ)} joint states differ from the bag, first at {differ[:3]}'
