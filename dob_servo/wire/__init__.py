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
The wire layer: what travels on the servo topics, shared by the nodes and the bags.

Modules: :mod:`~dob_servo.wire.topics` (topic names, message types, the
field layouts of the state arrays), :mod:`~dob_servo.wire.cdr` (little-endian
CDR encoding and decoding of the servo message types, with numpy) and
:mod:`~dob_servo.wire.errors` (``WireError``). None of them imports rclpy, the
bag layer, the report or the nodes.
"""

from dob_servo.wire.errors import WireError

__all__ = ['WireError']
