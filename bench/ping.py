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
Bare rclpy round trip for the lockstep benchmark: ping, wait for the pong, repeat.

``python bench/ping.py COUNT WARMUP`` publishes a ``sensor_msgs/JointState``
on /bench/ping (stamped with the sequence number, like a plant step) and sends
the next one from the callback of the pong: the same callback-driven chain as
the lockstep plant. Prints one JSON line: round-trip times (s).
"""

import json
import sys
import time

from dob_servo.runtime.messages import joint_state, SERVO_QOS
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState


def main():
    """Measure COUNT round trips after WARMUP ones; print the JSON summary."""
    count, warmup = int(sys.argv[1]), int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('bench_ping')
    pub = node.create_publisher(JointState, '/bench/ping', SERVO_QOS)
    sent = {}
    rtts = []

    def send(k):
        sent[k] = time.perf_counter()
        pub.publish(joint_state('servo', k * 1_000_000, [0.0], [0.0], [0.0]))

    def on_pong(msg):
        now = time.perf_counter()
        k = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) // 1_000_000
        if k >= warmup:
            rtts.append(now - sent.pop(k))
        if k + 1 < warmup + count:
            send(k + 1)

    sub = node.create_subscription(JointState, '/bench/pong', on_pong, SERVO_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + 30.0
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and \
            time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    wall = time.perf_counter()
    send(0)
    while len(rtts) < count and time.monotonic() < end + 120.0:
        executor.spin_once(timeout_sec=0.5)
    wall = time.perf_counter() - wall
    rtts.sort()
    n = len(rtts)
    print(json.dumps({'round_trips': n, 'mean_s': sum(rtts) / n if n else None,
                      'median_s': rtts[n // 2] if n else None,
                      'p99_s': rtts[int(0.99 * (n - 1))] if n else None,
                      'wall_s': wall}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if n == count else 1


if __name__ == '__main__':
    raise SystemExit(main())
