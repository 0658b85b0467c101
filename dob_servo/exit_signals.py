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

import os
import signal
import sys
import threading

#: Seconds the middleware teardown of a node may take before the process exits anyway.
TEARDOWN_TIMEOUT = 10.0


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


def exit_if_teardown_hangs(name, code, timeout=TEARDOWN_TIMEOUT):
    """
    Start a watchdog that ends the process with ``code`` if the teardown hangs.

    Fast DDS 2.14 (the Jazzy wheels) can deadlock while it deletes a domain
    participant if a peer leaves at the same moment: the main thread spins
    in ``DomainParticipant::set_listener`` waiting for a discovery callback
    that waits for a lock the main thread holds. Everything of value (a bag,
    the summary line) is written before the teardown, so the watchdog exits
    with the node's own exit code after ``timeout`` s and says why.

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
    threading.Timer
        The started watchdog; ``cancel()`` it once the teardown returned.

    """
    def force_exit():
        print(f'[{name}] the middleware teardown hung for {timeout:g} s (a Fast DDS '
              'participant-deletion deadlock); exiting anyway', file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(code)

    watchdog = threading.Timer(timeout, force_exit)
    watchdog.daemon = True
    watchdog.start()
    return watchdog
