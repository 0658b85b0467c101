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
The ROS runtime of the dob_servo nodes: main loop, executor, signals, realtime.

``node`` runs a node and defines the exit codes (0 clean stop incl.
SIGINT/SIGTERM, 1 runtime fault, 2 bad settings, 3 lockstep peer timeout);
``params`` declares the parameters of a table; ``messages`` holds the servo QoS and
the stamp/JointState/message-type helpers; ``qos`` rosbag2's QoS adaptation
(rclpy profiles from recorded offers); ``executor`` the lean executor;
``exit_signals`` the stop-signal and teardown-watchdog helpers; ``realtime``
and ``cpu_latency`` the scheduling, memory-lock and wake-up-latency requests.
Nothing here imports :mod:`dob_servo.bag`.
"""

__all__ = []
