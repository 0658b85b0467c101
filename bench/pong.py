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
Bare rclpy echo for the lockstep benchmark: /bench/ping -> /bench/pong.

The same message type (``sensor_msgs/JointState``), QoS (``SERVO_QOS``) and
executor (``SingleThreadedExecutor``) as the servo nodes, with no work in the
callback: the floor under one lockstep step. Runs until SIGINT/SIGTERM.
"""

from dob_servo.runtime.messages import SERVO_QOS
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from sensor_msgs.msg import JointState


def main():
    """Echo every ping back as a pong."""
    rclpy.init()
    node = rclpy.create_node('bench_pong')
    pub = node.create_publisher(JointState, '/bench/pong', SERVO_QOS)
    node.create_subscription(JointState, '/bench/ping', pub.publish, SERVO_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
