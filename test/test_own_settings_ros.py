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
Your own settings end to end: a real run with tau = 2 ms, its bag, its report.

``scripts/run_experiment.sh --params-file tau2.yaml sine_disturbance pid_dob OUT``
(3 s, lockstep) with the real nodes and the recorder; the parameters the nodes
ran with are read back from the bag and compared with the params files they
were started with, and the report's predicted 1 Hz amplitude with the
continuous-time |T_yd(j 2 pi)| at tau = 2 ms (not the 1 ms of config/paper.yaml).
A recorder beside this test's own node stores that node's parameters, a change
made while it records, and a node that never appears as missing.
"""

import signal

from dob_servo.bag.recorded_params import read_parameter_events, read_parameters
from dob_servo.core.config import experiment_files, merge_params_files, NODE_NAMES
import pytest
from rclpy.parameter import Parameter
from ros_helpers import BIN, NodeProcess, Probe, REPO, run_executable, VENV
from test_recorded_parameters import (AMPLITUDE_RTOL, exact_amplitude, predicted_amplitude,
                                      report, tau2_file)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RUN_EXPERIMENT = REPO / 'scripts' / 'run_experiment.sh'
#: Run length (s): long enough for the report's sine fit over its second half.
DURATION = 3.0


@pytest.fixture(scope='module')
def tau2_run(tmp_path_factory):
    """Record the 3 s tau = 2 ms run; return (bag, the params files the nodes got)."""
    work = tmp_path_factory.mktemp('own')
    params = tau2_file(work)
    bag = work / 'tau2'
    code, stdout, err = run_executable(
        'bash', [str(RUN_EXPERIMENT), '--params-file', str(params), 'sine_disturbance',
                 'pid_dob', str(bag)], timeout=300.0, DOB_SERVO_VENV=str(VENV),
        DOB_SERVO_PLANT_ARGS=f'-p duration:={DURATION}')
    log = (work / 'tau2.log').read_text(encoding='utf-8', errors='replace')
    assert code == 0, f'run_experiment.sh failed ({code}):\n{stdout}\n{err}\n{log}'
    return bag, experiment_files('sine_disturbance', 'pid_dob') + [params], log


def test_recorded_parameters_are_what_the_nodes_were_started_with(tau2_run):
    bag, files, log = tau2_run
    recorded = read_parameters(str(bag))
    assert recorded is not None, f'the bag holds no parameters record:\n{log}'
    assert recorded.missing == {}, f'nodes recorded as missing: {recorded.missing}\n{log}'
    started = merge_params_files(files)
    started['plant'].update(duration=DURATION, mode='lockstep')  # the script's -p arguments
    by_node = recorded.params_by_node()
    for node in NODE_NAMES:
        assert node in by_node, f'/{node} not recorded: {sorted(by_node)}'
        wrong = {name: (by_node[node].get(name), value) for name, value in started[node].items()
                 if by_node[node].get(name) != value}
        assert not wrong, f'/{node}: recorded != started (recorded, started): {wrong}'
    assert by_node['controller']['dob.tau'] == 0.002, 'dob.tau of the override not recorded'
    assert by_node['plant']['model.num'] == [15.985, 18.75], 'the plant model not recorded'


def test_report_predicts_the_recorded_tau(tau2_run, tmp_path):
    bag, _, _ = tau2_run
    report(bag, '--out', tmp_path / 'r')
    amplitude, section, _ = predicted_amplitude(tmp_path / 'r')
    expected, paper_value = exact_amplitude(0.002), exact_amplitude(0.001)
    assert amplitude == pytest.approx(expected, rel=AMPLITUDE_RTOL), \
        f'predicted {amplitude} rad; |T_yd| at tau = 2 ms gives {expected}'
    assert abs(amplitude - paper_value) > 10 * AMPLITUDE_RTOL * paper_value, \
        f'predicted {amplitude} rad is the tau = 1 ms value {paper_value} (config/paper.yaml)'
    measured = section['measured']['disturbance']['periodic']['amplitude']
    assert measured == pytest.approx(expected, rel=0.02), \
        f'measured {measured} rad: the run did not have tau = 2 ms ({expected} rad)'


def test_recorder_stores_changes_and_missing_nodes(tmp_path):
    probe = Probe('own_settings_probe')
    recorder = None
    try:
        probe.node.declare_parameter('gain', 1.0)
        recorder = NodeProcess('recorder', BIN / 'recorder', [
            '-p', f'output:={tmp_path / 'bag'}', '-p', 'topics:=[/clock]',
            '-p', 'parameter_nodes:=[/own_settings_probe, /never_started]',
            '-p', 'parameter_timeout:=30.0'], tmp_path)
        # rclpy's own /parameter_events publisher of the node: the change is sent once
        # the recorder's subscription is matched to it (volatile, like rclpy's).
        events_publisher = probe.node._parameter_event_publisher
        probe.wait_for(lambda: events_publisher.get_subscription_count() > 0 and
                       'parameters of /own_settings_probe:' in recorder.output(), 60.0,
                       'the recorder subscribed to /parameter_events, and the parameters',
                       [recorder])
        probe.node.set_parameters([Parameter('gain', value=2.5)])
        probe.wait_for(lambda: 'parameter change on /own_settings_probe' in recorder.output(),
                       60.0, 'the recorder logging the change', [recorder])
        assert recorder.stop(signal.SIGINT) == 0, f'recorder failed:\n{recorder.output()}'
    finally:
        if recorder is not None:
            recorder.close()
        probe.close()
    recorded = read_parameters(str(tmp_path / 'bag'))
    assert recorded.nodes.get('/own_settings_probe', {}).get('gain') == 1.0, \
        f'the value at the start not recorded: {recorded.nodes}'
    assert recorded.missing == {'/never_started': 'not in the graph during the recording'}, \
        f'missing: {recorded.missing}'
    events = read_parameter_events(str(tmp_path / 'bag'))
    assert [(e['node'], e['changed']) for e in events] == [
        ('/own_settings_probe', {'gain': 2.5})], f'events: {events}'
