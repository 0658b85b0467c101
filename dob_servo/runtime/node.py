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
The main of every dob_servo node: init, spin, shut down, exit code.

Every console script (``plant``, ``controller``, ``reference``,
``disturbance``, ``recorder``, ``player``) is ``run_node(NodeClass)``; a
composition of several nodes in one process (``servo``) is a class with
``COMPONENTS`` (the node classes, for ``--help`` and the params-file checks)
and ``create_nodes()`` (the nodes, wired), run the same way.
``--help`` or ``-h`` (before any ``--ros-args``) prints the usage, the node's
description and its parameter table and exits 0, without initialising ROS.
A name in a ``--params-file`` that no node knows is a warning; with ``--strict``
(before any ``--ros-args``) or ``DOB_SERVO_STRICT=1`` it is exit 2, naming it.
A value of the wrong type in a ``--params-file`` is always exit 2, naming the
key, the type got and the type wanted (:func:`params_file_type_errors`).

Exit codes
----------
====  ==================  ====================================================
code  name                meaning
====  ==================  ====================================================
0     EXIT_OK             a clean stop: done, or SIGINT/SIGTERM
1     EXIT_FAULT          a runtime fault (an unexpected exception, with its
                          traceback; the realtime stepping thread failed; the
                          recorder cannot write its bag)
2     EXIT_USER_ERROR     bad settings: ROS arguments, a parameter outside its
                          descriptor, a DobServoError (e.g. a missing bag);
                          one line on stderr, no traceback
3     EXIT_PEER_TIMEOUT   lockstep: a peer did not appear or fell silent
4     EXIT_CROSS_TALK     a second writer of a topic only this node may
                          publish (another run on the same ROS_DOMAIN_ID;
                          runtime.graph.SingleWriterGuard)
====  ==================  ====================================================

A node that saw a fault that invalidates its run (``run_fault()``: a
supervisor trip, an implausible joint state held, messages lost, the plant's
watchdog zeroing beyond its bound) prints one line at its end,
``[node] fault at t=T s: WHAT`` (:data:`FAULT_LINE`), whatever its exit code.
The scripts (``run_experiment.sh``, ``paper.sh``, ``netns_loop.sh``) exit with
:data:`EXIT_RUN_FAULT` when any node of the run printed one, and their last
line names the fault, the node and the time.

Exit codes of the scripts
-------------------------
====  ==================  ====================================================
code  name                meaning
====  ==================  ====================================================
0                         the run went through, no node reported a fault
1                         a node failed or died (its exit code, or the
                          plant's error, is named)
2                         bad usage or settings, refused before the run
5     EXIT_RUN_FAULT      a node of the run reported a fault (its fault line)
130                       stopped by SIGINT (^C), every node stopped
143                       stopped by SIGTERM, every node stopped
====  ==================  ====================================================
"""

import os
import signal
import sys

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .declare_params import reject_wrong_types
from .executor import LeanExecutor
from .exit_signals import exit_if_teardown_hangs, ignore_stop_signals
from .exit_signals import sigint_without_keyboard_interrupt
from ..core.config import load_params_file, overridden_names, unknown_names
from ..core.errors import DobServoError
from ..core.param_tables import NODE_PARAMETERS, parameter_help, wrong_types

__all__ = ['destroy_and_shut_down', 'EXIT_CROSS_TALK', 'EXIT_FAULT', 'EXIT_OK',
           'EXIT_PEER_TIMEOUT', 'EXIT_RUN_FAULT', 'EXIT_USER_ERROR', 'FAULT_LINE', 'components',
           'help_text', 'init_ros', 'make_executor', 'NodeExit', 'params_file_type_errors',
           'params_file_warnings', 'run_node', 'STRICT_VARIABLE', 'strict_mode', 'wants_help']

#: A clean stop: the node is done, or SIGINT/SIGTERM asked it to stop.
EXIT_OK = 0
#: A runtime fault: an unexpected exception, a failed stepping thread, a bag not written.
EXIT_FAULT = 1
#: Bad settings (ROS arguments, parameters, a DobServoError): one line, no traceback.
EXIT_USER_ERROR = 2
#: Lockstep: a peer did not appear, or sent nothing for a step within its timeout.
EXIT_PEER_TIMEOUT = 3
#: Another publisher of a topic only this node of the run may write (cross-talk).
EXIT_CROSS_TALK = 4
#: Scripts only: a node of the run reported a fault that invalidates it (its FAULT_LINE).
EXIT_RUN_FAULT = 5
#: The line a node prints at its end for a run fault: node name, time (s), what.
FAULT_LINE = '[{node}] fault at t={t:.3f} s: {what}'
#: Set to 1: unknown names in a params file stop every node (see :func:`strict_mode`).
STRICT_VARIABLE = 'DOB_SERVO_STRICT'


def make_executor(stepped=False):
    """
    Return the executor of a node process.

    A node that spins itself (``run_once``) gets rclpy's
    ``SingleThreadedExecutor``. The others get
    :class:`~dob_servo.runtime.executor.LeanExecutor` (a cached wait set,
    direct callback calls), unless the environment variable
    ``DOB_SERVO_EXECUTOR`` is ``SingleThreadedExecutor`` (rclpy's stock one,
    for comparison).
    """
    if stepped or os.environ.get('DOB_SERVO_EXECUTOR',
                                 'LeanExecutor') == 'SingleThreadedExecutor':
        return SingleThreadedExecutor()
    return LeanExecutor()


class NodeExit(Exception):
    """Raised inside a node to stop it with an exit code and a message."""

    def __init__(self, code, message=''):
        super().__init__(message)
        self.code = code
        self.message = message


def wants_help(args):
    """Return whether `args` (argv, program name first) ask for help before any ``--ros-args``."""
    for arg in args[1:]:
        if arg == '--ros-args':
            return False
        if arg in ('-h', '--help'):
            return True
    return False


def components(node_class):
    """Return the node classes `node_class` runs: its ``COMPONENTS``, or itself alone."""
    return getattr(node_class, 'COMPONENTS', (node_class,))


def help_text(node_class):
    """
    Return the ``--help`` text of a node: usage, description, parameter tables.

    The description is the first paragraph of the node module's docstring; the
    table is the class's ``PARAMETERS`` (a ``core.param_tables`` table), one per
    component of a composition.
    """
    name = node_class.NODE_NAME
    doc = sys.modules[node_class.__module__].__doc__ or node_class.__doc__ or ''
    description = ' '.join(doc.strip().split('\n\n')[0].split())
    tables = ''.join(
        f'\nparameters of /{part.NODE_NAME} (set with -p or a params file section '
        f'/{part.NODE_NAME}):\n{parameter_help(part.PARAMETERS)}\n'
        for part in components(node_class))
    return (f'usage: {name} [-h] [--strict] '
            f'[--ros-args [-p NAME:=VALUE ...] [--params-file FILE ...]]\n'
            f'\n{description}\n{tables}')


def params_file_warnings(args, node_names):
    """
    Return a warning for each name in the ``--params-file`` files of `args` no node knows.

    Only the sections of `node_names` (the nodes of the process), ``/**`` and
    unknown node sections are checked (a section of another known node is that
    node's business), and values of those sections that a later-applied ``/**``
    overrides (``core.config.overridden_names``). A file that cannot be read is
    left to ``rclpy.init`` to report.
    """
    paths = [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file']
    warnings = []
    readable = []
    for path in paths:
        try:
            sections = load_params_file(path)
        except DobServoError:
            continue
        readable.append(path)
        warnings += [f'{path}: {text}' for text in unknown_names(sections, tuple(node_names))]
    return warnings + overridden_names(readable, tuple(node_names))


def params_file_type_errors(args, node_names):
    """
    Return an error for each value in the ``--params-file`` files of `args` of the wrong type.

    Sections of `node_names` and ``/**`` are checked against those nodes'
    tables. Checked before ``rclpy.init``: rcl keeps the type a parameter had
    in the first file that set it and silently drops a later value of another
    type, so the node would never see it. A file that cannot be read is left
    to ``rclpy.init`` to report.
    """
    paths = [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file']
    tables = [NODE_PARAMETERS[name] for name in node_names if name in NODE_PARAMETERS]
    errors = []
    for path in paths:
        try:
            sections = load_params_file(path)
        except DobServoError:
            continue
        for section, params in sections.items():
            if section == '**':
                checked = tables
            elif section in node_names and section in NODE_PARAMETERS:
                checked = [NODE_PARAMETERS[section]]
            else:
                continue
            errors += [f'{path}: /{section}: {text}' for text in wrong_types(checked, params)]
    return errors


def strict_mode(args):
    """
    Return whether unknown names in a params file stop the node (exit 2).

    Strict: the argument ``--strict`` before any ``--ros-args``, or the
    environment variable ``DOB_SERVO_STRICT`` set to ``1`` (for a whole run).
    """
    ros_args = args.index('--ros-args') if '--ros-args' in args else len(args)
    return '--strict' in args[1:ros_args] or os.environ.get(STRICT_VARIABLE, '') == '1'


def run_node(node_class, args=None):
    """
    Create, spin and tear down a node; the body of every ``main``.

    ``node_class`` has a ``NODE_NAME`` (the prefix of its messages) and may
    define ``on_shutdown()`` (called once before the teardown; a string it
    returns is printed as the closing summary). A node that drives its own
    loop (the recorder, the player) defines ``run_once(executor)`` and a
    ``done`` attribute: it is called until ``done`` or a stop signal, and a
    stop signal leaves the ROS context up until ``on_shutdown`` has run (to
    drain subscriptions, wait for acknowledgements). The others spin until a
    stop signal shuts the context down (rclpy's handlers) or a
    :class:`NodeExit`.

    Returns
    -------
    int
        The exit code (see the module docstring): 0 after a clean stop
        (SIGINT and SIGTERM included), a :class:`NodeExit`'s code, 2 for bad
        settings (one line, no traceback), 1 for a runtime fault.

    """
    argv = list(sys.argv if args is None else args)
    if wants_help(argv):
        print(help_text(node_class), end='')
        return EXIT_OK
    names = [part.NODE_NAME for part in components(node_class)]
    type_errors = params_file_type_errors(argv, names)
    if type_errors:
        print(f'[{node_class.NODE_NAME}] error: params file: ' + '; '.join(type_errors),
              file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    warnings = params_file_warnings(argv, names)
    if warnings and strict_mode(argv):
        print(f'[{node_class.NODE_NAME}] error: params file (strict): '
              + '; '.join(warnings), file=sys.stderr, flush=True)
        return EXIT_USER_ERROR
    for warning in warnings:
        print(f'[{node_class.NODE_NAME}] warning: {warning}', file=sys.stderr, flush=True)
    try:
        return _run_node(node_class, args)
    except KeyboardInterrupt:
        # rclpy passes SIGINT on to Python's handler as well; when that
        # KeyboardInterrupt lands during the teardown, it is still the stop asked for.
        return EXIT_OK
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


def destroy_and_shut_down(nodes, name, code):
    """
    Destroy `nodes` (a list) and shut rclpy down, under the teardown watchdog.

    If the middleware hangs in there (with the GIL held), the process still ends
    with `code` after :data:`~dob_servo.runtime.exit_signals.TEARDOWN_TIMEOUT` s
    (see :func:`~dob_servo.runtime.exit_signals.exit_if_teardown_hangs`).
    """
    watchdog = exit_if_teardown_hangs(name, code)
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    watchdog.cancel()


class _StopFlag:
    """SIGINT/SIGTERM handlers that only raise a flag (the context stays up)."""

    def __init__(self):
        self.raised = False
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum, frame):
        self.raised = True


def _run_node(node_class, args):
    name = node_class.NODE_NAME
    stepped = hasattr(node_class, 'run_once')
    if stepped:
        stop = _StopFlag()
        options = SignalHandlerOptions.NO
    else:
        # rclpy's own handlers (SIGINT and SIGTERM) wake the executor and shut the context.
        sigint_without_keyboard_interrupt()
        options = SignalHandlerOptions.ALL
    if not init_ros(args, f'[{name}]', options):
        return EXIT_USER_ERROR
    nodes = []
    code = EXIT_OK
    try:
        create = getattr(node_class, 'create_nodes', None)
        nodes = create() if create is not None else [node_class()]
        node = nodes[0]
        executor = make_executor(stepped)
        for part in nodes:
            # Added last, so called first: a wrong type is refused in the table's words.
            part.add_on_set_parameters_callback(
                reject_wrong_types(getattr(part, 'PARAMETERS', ())))
            executor.add_node(part)
        if stepped:
            while not stop.raised and not node.done and rclpy.ok():
                node.run_once(executor)
        else:
            executor.spin()
    except NodeExit as exit_:
        code = exit_.code
        if exit_.message:
            stream = sys.stderr if code else sys.stdout
            print(f'[{name}] {exit_.message}', file=stream, flush=True)
    except (DobServoError, ParameterException) as error:
        # ParameterException: a start-up value outside its descriptor (range, type).
        print(f'[{name}] error: {error}', file=sys.stderr)
        code = EXIT_USER_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_OK
    except RuntimeError:
        if rclpy.ok():
            code = EXIT_FAULT
            raise
        # A callback ran into the context that SIGINT/SIGTERM had just shut down
        # ("publisher's context is invalid"): that is the requested stop, not a failure.
        code = EXIT_OK
    finally:
        if not stepped:
            ignore_stop_signals()
        for part in nodes:
            code = _shut_down(part, part.NODE_NAME, code)
        ignore_stop_signals()
        destroy_and_shut_down(nodes, name, code)
    return code


def _shut_down(node, name, code):
    """Call the node's ``on_shutdown``, print its summary; return the exit code."""
    if node is None or not hasattr(node, 'on_shutdown'):
        return code
    try:
        summary = node.on_shutdown()
        if summary:
            print(f'[{name}] {summary}', flush=True)
    except DobServoError as error:
        # The recorder could not finalise its bag: a fault, unless one came first.
        print(f'[{name}] error: {error}', file=sys.stderr)
        code = code or EXIT_FAULT
    except Exception as error:  # noqa: BLE001 - report, never mask the exit code
        print(f'[{name}] shutdown: {error}', file=sys.stderr)
    _print_run_fault(node, name)
    return code


def _print_run_fault(node, name):
    """Print the node's FAULT_LINE if its ``run_fault()`` returns (t in s, what)."""
    run_fault = getattr(node, 'run_fault', None)
    fault = run_fault() if run_fault is not None else None
    if fault is not None:
        t, what = fault
        print(FAULT_LINE.format(node=name, t=t, what=what), file=sys.stderr, flush=True)
