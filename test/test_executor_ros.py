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
LeanExecutor and polled subscriptions, over real DDS, in-process on the test's own context.

The realtime plant's stepping thread takes its inputs itself
(``poll_subscription`` / ``take_messages``): the executor must neither call
such a subscription's callback nor wake up for it (its QoS event handlers share
the reader's status condition, which stays triggered while data waits).
"""

import time

import pytest

from ros_helpers import DOMAIN

rclpy = pytest.importorskip('rclpy')

pytestmark = pytest.mark.ros


def polled_run(context):
    """
    Publish 5 samples to an ordinary and 5 to a polled subscription; spin a LeanExecutor.

    Returns
    -------
    dict
        ``served`` (ordinary callback's values), ``polled_calls`` (calls of the polled
        callback), ``wakeups`` (spin_once returns in 0.5 s with data waiting on the
        polled reader), ``taken`` and ``again`` (two take_messages), ``acked``.

    """
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState

    from dob_servo.runtime.executor import LeanExecutor, poll_subscription, take_messages
    from dob_servo.runtime.messages import joint_state, SERVO_QOS
    node = rclpy.create_node('polled_probe', context=context)
    executor = LeanExecutor(context=context)
    try:
        served, polled_calls = [], []
        node.create_subscription(JointState, '/probe/served',
                                 lambda m: served.append(m.effort[0]), SERVO_QOS)
        polled = poll_subscription(node.create_subscription(
            JointState, '/probe/polled', lambda m: polled_calls.append(m), SERVO_QOS))
        pub_served = node.create_publisher(JointState, '/probe/served', SERVO_QOS)
        pub_polled = node.create_publisher(JointState, '/probe/polled', SERVO_QOS)
        executor.add_node(node)
        deadline = time.monotonic() + 60.0  # upper bounds for a loaded host
        while (pub_served.get_subscription_count() < 1
               or pub_polled.get_subscription_count() < 1) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for k in range(5):
            pub_served.publish(joint_state('servo', k, effort=[float(k)]))
            pub_polled.publish(joint_state('servo', k, effort=[10.0 + k]))
        # Acknowledged: all 5 polled samples wait in the reader's queue (a loaded host may
        # deliver them after the served ones).
        acked = pub_polled.wait_for_all_acked(Duration(seconds=60.0))
        deadline = time.monotonic() + 60.0
        while len(served) < 5 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        # Data now waits on the polled subscription: count the executor's wake-ups.
        wakeups, start = 0, time.monotonic()
        while time.monotonic() - start < 0.5:
            executor.spin_once(timeout_sec=0.1)
            wakeups += 1
        taken = [m.effort[0] for m in take_messages(polled)]
        again = take_messages(polled)
        return {'served': served, 'polled_calls': len(polled_calls), 'wakeups': wakeups,
                'taken': taken, 'again': len(again), 'acked': acked}
    finally:
        executor.shutdown()
        node.destroy_node()


def test_polled_subscription_is_left_to_its_owner():
    """The executor serves the ordinary subscription, never the polled one, and stays asleep."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    try:
        result = polled_run(context)
    finally:
        rclpy.try_shutdown(context=context)
    assert result['acked'], f'the polled samples were not all acknowledged: {result}'
    assert result['served'] == [0.0, 1.0, 2.0, 3.0, 4.0], \
        f'the ordinary subscription must get its 5 messages in order: {result}'
    assert result['polled_calls'] == 0, f'the executor called the polled callback: {result}'
    # 0.5 s of spin_once(0.1): about 5 time-outs; a wait set still holding the
    # polled reader (or its event handlers) returns at once, thousands of times.
    assert result['wakeups'] <= 10, \
        f"the executor woke {result['wakeups']} times in 0.5 s for data it must leave alone"
    assert result['taken'] == [10.0, 11.0, 12.0, 13.0, 14.0], \
        f'take_messages must return the 5 queued messages, oldest first: {result}'
    assert result['again'] == 0, f'a second take must find nothing: {result}'
