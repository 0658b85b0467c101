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
Slow checks of a parameter set run in a worker thread, before the set, over ROS.

A node's on-set callback runs in the executor thread, which also answers the
loop's messages: a check that takes tens of milliseconds there stalls the loop
for as long. :func:`precheck_parameter_sets` wraps the node's
``set_parameters`` and ``set_parameters_atomically`` services: each request
first hands its parameters to ``prepare`` (in the executor thread, quick), which
returns the slow work to do, or None; that work runs in a worker thread while
the executor keeps serving the other callbacks; then the request goes on as
before (the on-set callbacks, which can use the work's result, and the reply),
so a refusal still reaches ``ros2 param set`` with its reason. The callbacks
become coroutines, run as tasks by both executors; ``Node.set_parameters``
called in-process does not pass the services and runs the on-set callbacks
alone.
"""

import os
import threading

from rclpy.parameter import Parameter
from rclpy.task import Future

__all__ = ['normal_scheduling', 'precheck_parameter_sets', 'SET_SERVICES']

#: The parameter services whose requests are prechecked.
SET_SERVICES = ('set_parameters', 'set_parameters_atomically')


def precheck_parameter_sets(node, prepare):
    """
    Run the work ``prepare(parameters)`` returns in a worker thread before each set over ROS.

    Parameters
    ----------
    node : rclpy.node.Node
        A node with its parameter services.
    prepare : callable
        ``prepare(list of rclpy.parameter.Parameter)``, called in the executor
        thread; returns a callable to run in the worker thread, or None.

    Returns
    -------
    int
        How many services were wrapped (2 for a node with parameter services).

    """
    wake = node.create_guard_condition(lambda: None)
    wrapped = 0
    for service in node.services:
        if service.srv_name.rsplit('/', 1)[-1] in SET_SERVICES:
            service.callback = _prechecked(service.callback, prepare, wake)
            wrapped += 1
    return wrapped


def normal_scheduling():
    """
    Put the calling thread on SCHED_OTHER (Linux; a no-op elsewhere or when not allowed).

    A thread starts with its creator's policy: a worker started from a SCHED_FIFO
    executor thread would run the check at realtime priority.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass


def _prechecked(answer, prepare, wake):
    async def prechecked_answer(request, response):
        work = prepare([Parameter.from_parameter_msg(p) for p in request.parameters])
        if work is not None:
            done = Future()

            def run():
                try:
                    normal_scheduling()
                    work()
                finally:
                    done.set_result(None)
                    wake.trigger()  # the executor resumes this task at its next wake-up
            threading.Thread(target=run, name='param_precheck', daemon=True).start()
            await done
        return answer(request, response)
    return prechecked_answer
