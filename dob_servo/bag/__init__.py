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
rosbag2-compatible MCAP bags: writing, reading, recovery and numpy series.

Modules: :mod:`~dob_servo.bag.writer` (``BagWriter``),
:mod:`~dob_servo.bag.reader` (``BagReader``, ``info_main``),
:mod:`~dob_servo.bag.series` (``load_run``),
:mod:`~dob_servo.bag.recover` (``recover_bag``, ``main``),
:mod:`~dob_servo.bag.offered_qos`, :mod:`~dob_servo.bag.typedefs`. None of them
needs rclpy, except the QoS helpers that build rclpy profiles.
"""

from dob_servo.bag.errors import BagError

__all__ = ['BagError']
