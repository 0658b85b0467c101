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
The ROS nodes of dob_servo: plant, controller, reference, disturbance, bag I/O.

Each module is one console script (``main``): ``plant`` (with its realtime
stepping in ``plant_realtime``), ``controller``, ``reference`` and
``disturbance`` (both on ``signal_source``), ``recorder`` and ``player``.
Nodes are thin: they map parameters, messages and timers onto the core
objects and run through :func:`dob_servo.runtime.node.run_node`.
"""

__all__ = []
