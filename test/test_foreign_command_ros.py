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
A foreign publisher costs no data (issue 19 req 7).

During a recorded lockstep run of scripts/run_experiment.sh, this test (a
foreign node) publishes bad commands (NaN effort) on ``/servo/command`` with
``ros2 topic pub``'s default QoS: reliable, volatile, keep-last 10. The plant
rejects and counts them; the run must still exit 0, and the bag must hold
every message of the servo nodes: the plant's N steps give N joint states,
plant states, controller states and N finite commands (the test's NaN ones
may be recorded beside them).
"""

import math
from pathlib import Path
import re
import subprocess
import time

from dob_servo.bag.reader import BagReader
from dob_servo.wire.cdr import decode_joint_state
import pytest

from ros_helpers import node_env, PATIENCE, Probe, REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow]
#: Steps of the run (3 s at 1 kHz): long enough for the foreign commands to land in it.
STEPS = 3000
#: Bad commands the foreign node publishes, one every FOREIGN_PERIOD s: for 1.5 s, past
#: the recorder's re-subscription for their QoS (discovery_period 0.5 s).
FOREIGN_COMMANDS, FOREIGN_PERIOD = 15, 0.1


def test_foreign_nan_commands_cost_no_data(tmp_path):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.messages import joint_state
    from dob_servo.wire.topics import COMMAND
    bag = tmp_path / 'run'
    log = Path(f'{bag}.log')
    script = subprocess.Popen(
        ['bash', str(REPO / 'scripts' / 'run_experiment.sh'), 'step_disturbance', 'pid_dob',
         str(bag)], env=node_env(DOB_SERVO_PLANT_ARGS=f'-p duration:={STEPS / 1000}'),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    foreign = Probe('foreign_pub')
    try:
        deadline = time.monotonic() + PATIENCE * 2
        started = ''
        while 'peers matched; starting' not in started:
            assert script.poll() is None and time.monotonic() < deadline, \
                f'the run did not start:\n{started}'
            time.sleep(0.05)
            started = log.read_text() if log.exists() else ''
        default_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
        pub = foreign.node.create_publisher(JointState, COMMAND, default_qos)
        for _ in range(FOREIGN_COMMANDS):
            time.sleep(FOREIGN_PERIOD)
            pub.publish(joint_state('servo', 0, effort=[math.nan]))
        stdout, stderr = script.communicate(timeout=PATIENCE * 4)
    finally:
        foreign.close()
        if script.poll() is None:
            script.kill()
    text = log.read_text(encoding='utf-8')
    assert script.returncode == 0, \
        f'run_experiment.sh exit {script.returncode} with foreign commands:\n{stderr}\n{text}'
    # The plant's transient-local reader cannot match a volatile writer (rmw warns);
    # the recorder re-subscribes for it and names it.
    assert re.search(r'/servo/command: re-subscribed .* asked for by foreign_pub', text), \
        f'the recorder does not name the foreign publisher:\n{text}'
    counts, finite_commands = {}, 0
    with BagReader(str(bag)) as reader:
        for topic, _, data, _ in reader.messages():
            counts[topic] = counts.get(topic, 0) + 1
            if topic == COMMAND and all(math.isfinite(v) for v in decode_joint_state(data)[4]):
                finite_commands += 1
    for topic in ('/joint_states', '/servo/plant_state', '/servo/controller_state'):
        assert counts.get(topic) == STEPS, f'{topic}: {counts.get(topic)} messages, wanted {STEPS}'
    assert finite_commands == STEPS, \
        f'/servo/command: {finite_commands} servo commands in the bag, wanted {STEPS} ({counts})'
    foreign_recorded = counts[COMMAND] - finite_commands
    assert 1 <= foreign_recorded <= FOREIGN_COMMANDS, \
        f'{foreign_recorded} NaN commands recorded, wanted 1..{FOREIGN_COMMANDS} (counted)'
