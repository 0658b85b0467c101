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
A plant restarted alone in lockstep stops the controller naming the real cause (issue 19 req 6).

The plant ends after ``duration``; the other nodes keep running. Restarted
alone, its joint states' stamps start again from 0, and the controller's
commands of the earlier run are still in its writer's (transient-local)
history, where the new plant would take them for its own and run ahead. The
controller must stop (exit 3) saying the plant restarted, not blame a
realtime plant (what the lockstep check concluded before).
"""

import pytest

from ros_helpers import Loop, NodeProcess, PATIENCE

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_restarted_plant_stops_the_controller_naming_the_restart(probe, tmp_path):
    loop = Loop(probe, tmp_path, 'step_disturbance', 'pid_dob',
                overrides={'plant': {'duration': 0.5}}).start()
    try:
        first = loop.nodes['plant']
        assert first.wait(PATIENCE) == 0, f'the first plant failed:\n{loop.logs()}'
        controller = loop.nodes['controller']
        assert controller.poll() is None, f'the controller ended with the plant:\n{loop.logs()}'
        plant_args = loop.ros_args('plant', ['-p', 'wait_for_subscribers:=1', '-p',
                                             'wait_for_clock_subscribers:=3'])
        loop.nodes['restarted'] = NodeProcess('restarted', first.proc.args[0], plant_args[:],
                                              tmp_path)
        code = controller.wait(PATIENCE)
        out = controller.output()
    finally:
        loop.stop()
        loop.close()
    assert code == 3, f'controller exit {code} after the plant restarted, wanted 3:\n{out}'
    # The first plant's last joint state is stamped 0.499 s (500 steps of 1 ms from 0).
    assert 'the plant restarted (a joint state stamped t=0.000 s after t=0.499 s)' in out, \
        f'the controller does not name the restart:\n{out}'
    assert 'runs in realtime' not in out, f'the controller still blames a realtime plant:\n{out}'
