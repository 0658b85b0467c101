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

"""Disturbance injector: the input disturbance d on /servo/disturbance (effort[0], V)."""

from .signal_source import SignalSourceNode
from ..runtime.node import run_node
from ..wire.topics import DISTURBANCE

__all__ = ['DisturbanceNode', 'main']


class DisturbanceNode(SignalSourceNode):
    """Publish d(t_k) in ``effort[0]`` (V); the plant adds it to u at its input."""

    NODE_NAME = 'disturbance'
    TOPIC = DISTURBANCE


def main(args=None):
    """Run the disturbance node."""
    return run_node(DisturbanceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
