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
Helpers shared by the dob_servo nodes: QoS, parameter descriptors, stamps, main().

Nodes are thin: they map parameters, messages and timers onto the core objects.
"""

from array import array
import math
import os
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType, SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from .core.errors import DobServoError
from .executor import LeanExecutor
from .exit_signals import exit_if_teardown_hangs, ignore_stop_signals
from .exit_signals import sigint_without_keyboard_interrupt

#: QoS of every servo topic: reliable, and transient-local with a deep history
#: so a subscriber (the recorder) that matches a little late still gets every sample.
SERVO_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def descriptor(description, units=None, minimum=None, maximum=None, read_only=False,
               integer=False, additional=None):
    """
    Build a ParameterDescriptor; the units go at the end of the description.

    A float range needs both bounds in ROS 2; an open side is written as +-1e300.
    """
    text = description + (f' [{units}]' if units else '')
    kwargs = {'description': text, 'read_only': read_only}
    if additional:
        kwargs['additional_constraints'] = additional
    if minimum is not None or maximum is not None:
        low = -1e300 if minimum is None else minimum
        high = 1e300 if maximum is None else maximum
        if integer:
            kwargs['integer_range'] = [IntegerRange(from_value=int(low), to_value=int(high),
                                                    step=0)]
        else:
            kwargs['floating_point_range'] = [FloatingPointRange(from_value=float(low),
                                                                 to_value=float(high), step=0.0)]
    return ParameterDescriptor(**kwargs)


def stamp_to_ns(stamp):
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns, stamp):
    """Fill `stamp` (builtin_interfaces/Time) from integer nanoseconds and return it."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)
    return stamp


def joint_state(joint, ns, position=(), velocity=(), effort=()):
    """Return a JointState for one joint stamped `ns`."""
    msg = JointState()
    ns_to_stamp(ns, msg.header.stamp)
    msg.name = [joint]
    # array('d') takes the setters' fast path (no per-element checks).
    msg.position = array('d', position)
    msg.velocity = array('d', velocity)
    msg.effort = array('d', effort)
    return msg


def first_value(msg, field, joint):
    """
    Return ``msg.<field>[index of joint]`` as a float, or None with a reason.

    Returns
    -------
    tuple
        ``(value, None)`` or ``(None, reason)`` for a wrong joint name, a
        missing entry or a non-finite value.

    """
    return joint_value(list(msg.name), getattr(msg, field), field, joint)


def joint_value(names, values, field, joint):
    """
    Return ``values[names.index(joint)]`` as a float, or None with a reason.

    Parameters
    ----------
    names : list of str
        The message's joint names.
    values : sequence of float
        One of its ``position``, ``velocity``, ``effort`` arrays.
    field : str
        That array's name (for the reason).
    joint : str
        The joint wanted.

    Returns
    -------
    tuple
        ``(value, None)`` or ``(None, reason)``, as :func:`first_value`.

    """
    if joint not in names:
        return None, f'joint {joint!r} not in {names}'
    index = names.index(joint)
    if index >= len(values):
        return None, f'{field} has no entry for joint {joint!r}'
    value = float(values[index])
    if not math.isfinite(value):
        return None, f'non-finite {field} {value!r} for joint {joint!r}'
    return value, None


def check_parameters(overrides, check, faults):
    """
    Validate a set of parameter changes with `check(overrides)`, as an on-set callback.

    Returns
    -------
    SetParametersResult
        Refused, with a reason naming the values and the rule, if `check`
        raises; `faults['rejected_parameters']` then counts one more.

    """
    if not overrides:
        return SetParametersResult(successful=True)
    try:
        check(overrides)
    except (DobServoError, TypeError, ValueError) as error:
        faults['rejected_parameters'] += 1
        changes = ', '.join(f'{k}={v}' for k, v in overrides.items())
        return SetParametersResult(successful=False, reason=f'rejected {changes}: {error}')
    return SetParametersResult(successful=True)


def parameter_value(parameter):
    """Return a Parameter's Python value (arrays as lists)."""
    value = parameter.value
    if parameter.type_ in (ParameterType.PARAMETER_DOUBLE_ARRAY,
                           ParameterType.PARAMETER_INTEGER_ARRAY,
                           ParameterType.PARAMETER_STRING_ARRAY):
        return list(value)
    return value


def make_executor():
    """
    Return the executor of a node process.

    :class:`~dob_servo.executor.LeanExecutor` (a cached wait set, direct
    callback calls), unless the environment variable ``DOB_SERVO_EXECUTOR``
    is ``SingleThreadedExecutor`` (rclpy's stock one, for comparison).
    """
    if os.environ.get('DOB_SERVO_EXECUTOR', 'LeanExecutor') == 'SingleThreadedExecutor':
        return SingleThreadedExecutor()
    return LeanExecutor()


class NodeExit(Exception):
    """Raised inside a node to stop it with an exit code and a message."""

    def __init__(self, code, message=''):
        super().__init__(message)
        self.code = code
        self.message = message


def run_node(node_class, args=None):
    """
    Create, spin and tear down a node; the body of every ``main``.

    SIGINT and SIGTERM end it with exit code 0; a :class:`NodeExit` ends it with
    its code; a DobServoError from the user's settings prints one line and
    exits 2, with no traceback.
    """
    try:
        return _run_node(node_class, args)
    except KeyboardInterrupt:
        # rclpy passes SIGINT on to Python's handler as well; when that
        # KeyboardInterrupt lands during the teardown, it is still the stop asked for.
        return 0
    finally:
        ignore_stop_signals()


def init_ros(args, prefix, signal_handler_options):
    """
    Call ``rclpy.init``; on bad ROS arguments print one line and return False.

    ``prefix`` starts the line (``[node]`` or ``prog:``). Bad arguments are an
    unparsable ``--ros-args`` or an unreadable or malformed ``--params-file``.
    """
    try:
        rclpy.init(args=args, signal_handler_options=signal_handler_options)
    except RuntimeError as error:  # RCLError
        text = ' '.join(str(error).split())
        print(f'{prefix} error: bad ROS arguments ({text})', file=sys.stderr)
        return False
    return True


def destroy_and_shut_down(node, name, code):
    """
    Destroy `node` (if any) and shut rclpy down, under the teardown watchdog.

    If the middleware hangs in there (with the GIL held), the process still ends
    with `code` after :data:`~dob_servo.exit_signals.TEARDOWN_TIMEOUT` s (see
    :func:`~dob_servo.exit_signals.exit_if_teardown_hangs`).
    """
    watchdog = exit_if_teardown_hangs(name, code)
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()
    watchdog.cancel()


def _run_node(node_class, args):
    # rclpy's own handlers (SIGINT and SIGTERM) wake the executor and shut the context.
    sigint_without_keyboard_interrupt()
    if not init_ros(args, f'[{node_class.NODE_NAME}]', SignalHandlerOptions.ALL):
        return 2
    node = None
    code = 0
    try:
        node = node_class()
        executor = make_executor()
        executor.add_node(node)
        executor.spin()
    except NodeExit as stop:
        code = stop.code
        if stop.message:
            stream = sys.stderr if code else sys.stdout
            print(f'[{node_class.NODE_NAME}] {stop.message}', file=stream, flush=True)
    except (DobServoError, ParameterException) as error:
        # ParameterException: a start-up value outside its descriptor (range, type).
        print(f'[{node_class.NODE_NAME}] error: {error}', file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except RuntimeError:
        if rclpy.ok():
            code = 1
            raise
        # A callback ran into the context that SIGINT/SIGTERM had just shut down
        # ("publisher's context is invalid"): that is the requested stop, not a failure.
        code = 0
    finally:
        ignore_stop_signals()
        if node is not None:
            try:
                summary = node.on_shutdown()
                if summary:
                    print(f'[{node_class.NODE_NAME}] {summary}', flush=True)
            except Exception as error:  # noqa: BLE001 - report, never mask the exit code
                print(f'[{node_class.NODE_NAME}] shutdown: {error}', file=sys.stderr)
        destroy_and_shut_down(node, node_class.NODE_NAME, code)
    return code
