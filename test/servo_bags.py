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
Bags with every servo topic as the recorder writes them, from an offline run, without ROS.

:func:`write_servo_bag` writes what the nodes publish at step k: ``/joint_states``
(y, velocity, the applied u in ``effort``), ``/servo/command`` (u in ``effort``),
``/servo/reference`` (r in ``position``), ``/servo/disturbance`` (d in ``effort``),
``/clock`` every 10 steps, the two states, and the realtime plant's latched
``/servo/plant_stats`` String. Messages of step k are stamped ``start + k dt`` and
logged at a wall-clock time of their own (``log_base`` + k dt / 3, as a lockstep
run goes faster than real time), so a test can tell stamps from log times.
"""

from dob_servo.bag.writer import BagWriter
from dob_servo.report.synthetic import controller_rows, plant_rows
from dob_servo.wire import cdr, topics
import numpy as np

__all__ = ['JOINT', 'STATS_TYPE', 'write_servo_bag']

JOINT = 'servo'
STATS_TYPE = 'std_msgs/msg/String'


def _string(text):
    data = text.encode() + b'\0'
    return b'\x00\x01\x00\x00' + len(data).to_bytes(4, 'little') + data


def write_servo_bag(result, path, start_ns=0, log_base=1_700_000_000_000_000_000,
                    **writer_options):
    """
    Write a simulated run as a recorder's bag with every servo topic.

    Parameters
    ----------
    result : SimResult
        From :func:`dob_servo.core.simulate.simulate`.
    path : str
        Bag directory to create.
    start_ns : int
        Stamp of step 0 (ns).
    log_base : int
        Log time of step 0 (ns).
    **writer_options
        More :class:`~dob_servo.bag.writer.BagWriter` options (``max_bag_size``...).

    Returns
    -------
    dict
        Messages written per topic.

    """
    c_label = ','.join(topics.CONTROLLER_STATE_FIELDS)
    p_label = ','.join(topics.PLANT_STATE_FIELDS)
    dt_ns = int(round((result.t[1] - result.t[0]) * 1e9))
    counts = {}
    with BagWriter(str(path), **writer_options) as bag:
        ids = {name: bag.add_topic(name, kind) for name, kind in topics.SERVO_TOPICS.items()}
        ids[topics.PLANT_STATS] = bag.add_topic(topics.PLANT_STATS, STATS_TYPE)
        batch = [(ids[topics.PLANT_STATS], log_base - 1000, _string('{"run": {}}'), 0)]
        for k, (c_row, p_row) in enumerate(zip(controller_rows(result), plant_rows(result))):
            stamp = start_ns + k * dt_ns
            log = log_base + k * dt_ns // 3
            c_row = np.array(c_row)
            p_row = np.array(p_row)
            c_row[0] = p_row[0] = stamp / 1e9
            messages = [
                (topics.JOINT_STATES, cdr.encode_joint_state(
                    stamp, [JOINT], [p_row[2]], [p_row[3]], [p_row[4]])),
                (topics.REFERENCE, cdr.encode_joint_state(stamp, [JOINT], [c_row[1]], [0.0],
                                                          [0.0])),
                (topics.DISTURBANCE, cdr.encode_joint_state(stamp, [JOINT], effort=[p_row[5]])),
                (topics.COMMAND, cdr.encode_joint_state(stamp, [JOINT], effort=[c_row[9]])),
                (topics.CONTROLLER_STATE, cdr.encode_float64_multi_array(c_label, c_row)),
                (topics.PLANT_STATE, cdr.encode_float64_multi_array(p_label, p_row))]
            if k % 10 == 0:
                messages.insert(1, (topics.CLOCK, cdr.encode_clock(stamp)))
            for offset, (name, data) in enumerate(messages):
                batch.append((ids[name], log + offset * 1000, data, log))
        bag.write_many(batch)
        for name, record in bag.topics.items():
            counts[name] = record['message_count']
    return counts
