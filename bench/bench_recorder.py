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
Recorder throughput: the highest message rate it records with zero loss.

Starts the recorder, then ``--publishers`` publisher processes, each sending
``--count`` ``sensor_msgs/JointState`` messages (sequence number in
``effort[0]``, non-empty arrays) at a target rate on its own topic, reliable,
keep-last ``--depth``. After ``wait_for_all_acked`` the recorder is stopped
with SIGINT and the bag is read back: every sequence number of every topic
must be there, in order. The target total rate steps up until loss appears
or the publishers cannot reach it. Results go to ``bench/results/recorder.json``.

Run: ``python bench/bench_recorder.py`` (inside the .venv).
"""

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from provenance import provenance  # noqa: E402, I100
sys.path.insert(0, os.path.dirname(HERE))

PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
topic, count, rate, depth = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
rclpy.init()
node = rclpy.create_node('bench_pub_' + topic.strip('/').replace('/', '_'))
pub = node.create_publisher(JointState, topic, QoSProfile(
    depth=depth, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + 20
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.01)
msg = JointState()
msg.name = ['axis']
msg.position = [0.0]
msg.velocity = [0.0]
start = time.monotonic()
for k in range(count):
    msg.effort = [float(k)]
    pub.publish(msg)
    if k % 50 == 49:
        delay = start + (k + 1) / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
elapsed = time.monotonic() - start
acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
print(elapsed, acked)
"""


def run_once(total_rate, publishers, count, depth, compression, env):
    """Record one load level; return a result dict."""
    from dob_servo.bag.reader import BagReader
    from dob_servo.wire.cdr import decode_joint_state
    tmp = tempfile.mkdtemp(prefix='bench_rec_')
    bag = os.path.join(tmp, 'bag')
    topics = [f'/bench/t{i}' for i in range(publishers)]
    rec = subprocess.Popen(
        [sys.executable, '-m', 'dob_servo.nodes.recorder', '--ros-args',
         '-p', f'output:={bag}', '-p', f'compression:={compression}',
         '-p', 'topics:=[' + ','.join(topics) + ']', '-p', 'discovery_period:=0.1'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    pubs = [subprocess.Popen([sys.executable, '-c', PUBLISHER, t, str(count),
                              str(total_rate / publishers), str(depth)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for t in topics]
    elapsed = []
    acked = True
    for pub in pubs:
        out, err = pub.communicate(timeout=120)
        fields = out.split()
        if pub.returncode != 0 or len(fields) != 2:
            raise RuntimeError(f'publisher failed: {err.strip()[-300:]}')
        elapsed.append(float(fields[0]))
        acked = acked and fields[1] == 'True'
    rec.send_signal(signal.SIGINT)
    _, err = rec.communicate(timeout=60)
    received = {t: [] for t in topics}
    with BagReader(bag) as reader:
        for topic, _, data, _ in reader.messages():
            received[topic].append(decode_joint_state(data)[4][0])
    complete = all(received[t] == [float(k) for k in range(count)] for t in topics)
    achieved = publishers * count / max(elapsed)
    return {
        'target_rate': total_rate, 'achieved_publish_rate': round(achieved, 1),
        'messages': publishers * count,
        'recorded': sum(len(v) for v in received.values()),
        'zero_loss': complete, 'all_acked': acked, 'recorder_exit': rec.returncode,
    }


def main():
    """Step the load up and write bench/results/recorder.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--publishers', type=int, default=4)
    parser.add_argument('--count', type=int, default=30000, help='messages per publisher')
    parser.add_argument('--depth', type=int, default=1000, help='publisher keep-last depth')
    parser.add_argument('--compression', default='zstd')
    parser.add_argument('--rates', default='10000,20000,30000,40000,60000,80000')
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'recorder.json'))
    options = parser.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(150 + os.getpid() % 20))
    env['PYTHONPATH'] = os.path.dirname(HERE) + os.pathsep + env.get('PYTHONPATH', '')
    runs = []
    for rate in [float(r) for r in options.rates.split(',')]:
        result = run_once(rate, options.publishers, options.count, options.depth,
                          options.compression, env)
        runs.append(result)
        print(json.dumps(result), flush=True)
        if not result['zero_loss'] or result['achieved_publish_rate'] < 0.9 * rate:
            break
    lossless = [r['achieved_publish_rate'] for r in runs if r['zero_loss']]
    summary = {
        'benchmark': 'recorder throughput, zero loss',
        'sustained_lossless_msgs_per_s': max(lossless) if lossless else 0.0,
        'target_msgs_per_s': 20000,
        'message': 'sensor_msgs/JointState, 1 joint (~100 bytes CDR)',
        'publishers': options.publishers, 'messages_per_publisher': options.count,
        'publisher_qos': f'reliable, volatile, keep_last {options.depth}',
        'compression': options.compression,
        'host': {'python': platform.python_version(), 'machine': platform.machine(),
                 'cpus': os.cpu_count()},
        'provenance': provenance(),
        'runs': runs,
    }
    os.makedirs(os.path.dirname(options.output), exist_ok=True)
    with open(options.output, 'w', encoding='utf-8') as stream:
        json.dump(summary, stream, indent=2)
        stream.write('\n')
    best = summary['sustained_lossless_msgs_per_s']
    print(f'sustained lossless: {best:.0f} msg/s -> {options.output}')


if __name__ == '__main__':
    main()
