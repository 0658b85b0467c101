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
What the recorder and player nodes share: parameters, signals, the main loop.

Only the ``recorder``/``player`` nodes import this module (it imports rclpy).
"""

import importlib
import signal
import sys
import threading

from dob_servo.core.errors import DobServoError
from dob_servo.exit_signals import ignore_stop_signals
from dob_servo.node_common import destroy_and_shut_down, init_ros
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions


def declare(node, name, default, description, units='', read_only=True):
    """
    Declare a parameter with a descriptor and return its value.

    Parameters
    ----------
    node : rclpy.node.Node
        The node.
    name : str
        Parameter name.
    default : object
        Default value (its type is the parameter type).
    description : str
        What it does.
    units : str
        Units, appended to the description as ``[units]``.
    read_only : bool
        Whether it cannot be changed after start-up.

    Returns
    -------
    object
        The value in effect.

    """
    text = f'{description} [{units}]' if units else description
    descriptor = ParameterDescriptor(description=text, read_only=read_only)
    return node.declare_parameter(name, default, descriptor).value


def get_message(type_name):
    """
    Import the Python class of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    type
        The rosidl message class.

    Raises
    ------
    ValueError
        If the type cannot be imported.

    """
    parts = type_name.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'message type name not understood: {type_name!r}')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as error:
        raise ValueError(f'message type {type_name} is not installed ({error})') from None


def type_hash_string(endpoint):
    """
    Return an endpoint's type hash as ``RIHS01_<hex>``, or ``''``.

    Parameters
    ----------
    endpoint : rclpy.topic_endpoint_info.TopicEndpointInfo
        A publisher's endpoint info.

    Returns
    -------
    str
        The stringified hash (as ``rosidl_stringify_type_hash``).

    """
    type_hash = getattr(endpoint, 'topic_type_hash', None)
    if type_hash is None or getattr(type_hash, 'version', 0) != 1:
        return ''
    return 'RIHS01_' + bytes(type_hash.value).hex()


def run_node(prog, factory, args=None):
    """
    Run a node until SIGINT/SIGTERM or until it is done, then let it finish.

    Parameters
    ----------
    prog : str
        Program name for error messages.
    factory : callable
        ``factory() -> node``; the node may define ``done`` (bool attribute),
        ``step(executor)`` (called in the loop instead of a plain spin) and
        ``finish()`` (called once before shutdown).
    args : list of str, optional
        ROS command-line arguments.

    Returns
    -------
    int
        0 after a clean stop (signals included), 1 for a user error.

    """
    if not init_ros(args, f'{prog}:', SignalHandlerOptions.NO):
        ignore_stop_signals()
        return 1
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)
    node = None
    code = 0
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and not getattr(node, 'done', False) and rclpy.ok():
            if hasattr(node, 'step'):
                node.step(executor)
            else:
                executor.spin_once(timeout_sec=0.05)
    except (DobServoError, ValueError) as error:
        print(f'{prog}: error: {error}', file=sys.stderr)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if node is not None and hasattr(node, 'finish'):
                node.finish()
        except DobServoError as error:
            print(f'{prog}: error: {error}', file=sys.stderr)
            code = 1
        finally:
            ignore_stop_signals()
            destroy_and_shut_down(node, prog, code)
    return code
