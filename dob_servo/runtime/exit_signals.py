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

"""Process-exit helpers shared by the node mains."""

import ctypes
import os
import signal
import sys
import threading

__all__ = ['exit_if_teardown_hangs', 'ignore_stop_signals', 'sigint_without_keyboard_interrupt',
           'TEARDOWN_TIMEOUT', 'TeardownWatchdog']

#: Seconds the middleware teardown of a node may take before the process exits anyway.
TEARDOWN_TIMEOUT = 10.0

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2
#: Delays after the timeout of the watchdog's three steps: say why, flush, exit.
_MESSAGE_DELAY, _FLUSH_DELAY, _EXIT_DELAY = 0.0, 0.02, 0.05
#: Armed watchdogs: their message buffers must outlive any caller's reference.
_ARMED = set()


def sigint_without_keyboard_interrupt():
    """
    Make Python's own SIGINT handler a no-op; call it before ``rclpy.init``.

    rclpy installs its handler over Python's and still calls Python's after
    its own: that one would raise KeyboardInterrupt at whatever bytecode runs
    next, also inside a C++ call such as a ``take_message`` converting a
    message, which then fails as a RuntimeError with a traceback instead of
    stopping. rclpy's handler alone wakes the executor (its SIGINT guard
    condition) and shuts the context down, which ends ``spin`` cleanly.
    """
    signal.signal(signal.SIGINT, lambda signum, frame: None)


def ignore_stop_signals():
    """
    Ignore SIGINT and SIGTERM from here on: the process is on its way out.

    A script that stops every node it started may signal one that is already
    exiting; without this, Python would print a KeyboardInterrupt traceback
    from its interpreter shutdown.
    """
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [('it_interval', _Timespec), ('it_value', _Timespec)]


class _SigevThread(ctypes.Structure):
    _fields_ = [('function', ctypes.c_void_p), ('attribute', ctypes.c_void_p)]


class _SigevUnion(ctypes.Union):
    # struct sigevent is 64 bytes on Linux: sigval, two ints, then this union.
    _fields_ = [('pad', ctypes.c_int * ((64 - ctypes.sizeof(ctypes.c_void_p) - 8) // 4)),
                ('thread', _SigevThread)]


class _Sigevent(ctypes.Structure):
    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('un', _SigevUnion)]


class TeardownWatchdog:
    """
    End the process with a given exit code if the teardown outlives a deadline.

    rclpy calls ``rcl_node_fini`` (where Fast DDS deletes the participant) with
    the GIL held, so a deadlock there would also stop a ``threading.Timer``.
    This watchdog runs in C instead: three POSIX timers (``timer_create``
    with ``SIGEV_THREAD``) call libc on threads of their own, without the GIL:
    ``puts(message)``, ``fflush(NULL)``, then ``_exit(code)``. Where POSIX
    timers are missing it falls back to a ``threading.Timer``.

    Parameters
    ----------
    message : str
        Line written to standard output when the watchdog fires.
    code : int
        Exit code to end with.
    timeout : float
        Seconds until it fires, s.

    """

    def __init__(self, message, code, timeout):
        self._message = ctypes.create_string_buffer(message.encode('utf-8', 'replace'))
        self._timers = []
        self._fallback = None
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            self._timer_delete = libc.timer_delete
            steps = ((_MESSAGE_DELAY, libc.puts, ctypes.addressof(self._message)),
                     (_FLUSH_DELAY, libc.fflush, None),
                     (_EXIT_DELAY, libc._exit, code))
            for delay, function, argument in steps:
                self._timers.append(_start_c_timer(libc, function, argument, timeout + delay))
            _ARMED.add(self)
        except (AttributeError, OSError):
            self.cancel()
            self._fallback = threading.Timer(timeout, _print_and_exit, (message, code))
            self._fallback.daemon = True
            self._fallback.start()

    def cancel(self):
        """Disarm the watchdog (idempotent)."""
        while self._timers:
            self._timer_delete(self._timers.pop())
        _ARMED.discard(self)
        if self._fallback is not None:
            self._fallback.cancel()


def _start_c_timer(libc, function, argument, delay):
    """Arm a one-shot CLOCK_MONOTONIC timer that calls ``function(argument)``; return its id."""
    event = _Sigevent()
    event.value = argument
    event.notify = _SIGEV_THREAD
    event.un.thread.function = ctypes.cast(function, ctypes.c_void_p).value
    timer = ctypes.c_void_p()
    if libc.timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        raise OSError(ctypes.get_errno(), 'timer_create failed')
    seconds = int(delay)
    spec = _Itimerspec(_Timespec(0, 0), _Timespec(seconds, int((delay - seconds) * 1e9)))
    if libc.timer_settime(timer, 0, ctypes.byref(spec), None) != 0:
        libc.timer_delete(timer)
        raise OSError(ctypes.get_errno(), 'timer_settime failed')
    return timer


def _print_and_exit(message, code):
    print(message, flush=True)
    sys.stderr.flush()
    os._exit(code)


def exit_if_teardown_hangs(name, code, timeout=TEARDOWN_TIMEOUT):
    """
    Start a watchdog that ends the process with ``code`` if the teardown hangs.

    Fast DDS 2.14 (the Jazzy wheels) can deadlock while it deletes a domain
    participant if a peer leaves at the same moment: the main thread spins
    in ``DomainParticipant::set_listener`` waiting for a discovery callback
    that waits for a lock the main thread holds, and it holds the GIL all the
    while. Everything of value (a bag, the summary line) is written before the
    teardown, so the watchdog exits with the node's own exit code after
    ``timeout`` s and says why on standard output.

    Parameters
    ----------
    name : str
        Node name, for the message.
    code : int
        Exit code to end with.
    timeout : float
        Seconds to allow for ``destroy_node`` and ``rclpy.try_shutdown``.

    Returns
    -------
    TeardownWatchdog
        The armed watchdog; ``cancel()`` it once the teardown returned.

    """
    sys.stdout.flush()
    sys.stderr.flush()
    return TeardownWatchdog(
        f'[{name}] the middleware teardown hung for {timeout:g} s (a Fast DDS '
        'participant-deletion deadlock); exiting anyway', code, timeout)
