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
The parameter tables at work in real node processes.

An unknown name in a params file gives a warning naming it when a node
starts; a runtime ``dob.tau`` change builds Q(s) once (in the on-set
callback), however it is staged and applied.
"""

import textwrap

import pytest

import ros_helpers
from test_parameters import TYPOS

pytestmark = pytest.mark.ros


def test_unknown_names_in_a_params_file_are_warned_about(tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text(TYPOS, encoding='utf-8')
    # sample_time out of its range: the node stops right after its start-up checks.
    code, out, err = ros_helpers.run_executable(
        ros_helpers.BIN / 'controller',
        ['--ros-args', '--params-file', str(path), '-p', 'sample_time:=5.0'])
    text = out + err
    assert code == 2, f'controller exited {code}, not 2 (the bad sample_time):\n{text}'
    assert '[controller] warning:' in err, f'no warning:\n{text}'
    for word in ("'kp_typo'", "'/controler'", str(path)):
        assert word in err, f'the warning does not name {word}:\n{text}'


# A controller node in its own process: Q(s) builds counted around one ros2-param-set-like
# change of dob.tau and the controller step that applies it; in-process
# (Node.set_parameters) or through the set_parameters service's callback, which runs the
# stability check in a worker thread first (driven here without an executor).
COUNT_Q_BUILDS = textwrap.dedent("""\
    import sys
    import time
    import rclpy
    from dob_servo.core.sample_alignment import AlignedSample
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    import dob_servo.core.settings as core_settings
    from dob_servo.nodes.controller import ControllerNode
    builds = []
    original = core_settings.umeno_hori
    core_settings.umeno_hori = lambda *args: builds.append(args) or original(*args)
    rclpy.init()
    node = ControllerNode()
    node.step(AlignedSample(ns=0, y=0.0, r=0.1, applied=None))
    builds.clear()
    change = Parameter('dob.tau', value=0.002)
    if sys.argv[1] == 'service':
        service = next(s for s in node.services if s.srv_name.endswith('/set_parameters'))
        answer = service.callback(SetParameters.Request(parameters=[change.to_parameter_msg()]),
                                  SetParameters.Response())
        while True:
            try:
                answer.send(None)
            except StopIteration as done:
                result = done.value.results[0]
                break
            time.sleep(0.001)
        checked = node.stability_verdict is not None
    else:
        result = node.set_parameters([change])[0]
        checked = True
    node.step(AlignedSample(ns=1000000, y=0.0, r=0.1, applied=None))
    print('accepted', result.successful, 'tau', node.controller.config.dob_tau,
          'builds', len(builds), 'checked', checked)
    node.destroy_node()
    rclpy.shutdown()
    """)


@pytest.mark.parametrize('via', ['in_process', 'service'])
def test_runtime_tau_change_builds_q_once(via):
    code, out, err = ros_helpers.run_executable(ros_helpers.BIN / 'python',
                                                ['-c', COUNT_Q_BUILDS, via])
    assert code == 0, f'the counting process failed:\n{out}{err}'
    assert 'accepted True tau 0.002 builds 1 checked True' in out, \
        f'expected the change applied with one Q(s) build:\n{out}{err}'
