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

"""Reference node: the set-point r on /servo/reference (position[0], rad)."""

from .signal_source import SignalSourceNode
from ..runtime.messages import joint_state
from ..runtime.node import run_node
from ..wire.topics import REFERENCE

__all__ = ['main', 'ReferenceNode']


class ReferenceNode(SignalSourceNode):
    """Publish r(t_k) in ``position[0]`` (rad) and dr/dt in ``velocity[0]`` (rad/s)."""

    NODE_NAME = 'reference'
    TOPIC = REFERENCE

    def message(self, ns, t, value):
        """Return the reference JointState."""
        return joint_state(self.joint, ns, position=[value],
                           velocity=[self.profile.derivative(t)], effort=[0.0])


def main(args=None):
    """Run the reference node."""
    return run_node(ReferenceNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
