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

"""The teardown watchdog ends a process whose middleware teardown hangs, with its own code."""

import subprocess
import sys
import time

HANGING_TEARDOWN = """
import ctypes
from dob_servo.runtime.exit_signals import exit_if_teardown_hangs
print('summary line', flush=True)
exit_if_teardown_hangs('probe', 3, timeout=0.2)
# Stands in for a destroy_node() that never returns: a C call that keeps the GIL
# (PyDLL does not release it), as rclpy's rcl_node_fini does.
ctypes.PyDLL(None).sleep(30)
"""

QUICK_TEARDOWN = """
from dob_servo.runtime.exit_signals import exit_if_teardown_hangs
watchdog = exit_if_teardown_hangs('probe', 3, timeout=0.2)
watchdog.cancel()
"""


def run_hung(script, code):
    """Run `script`; assert it ended with `code` well before its hang would; return stdout."""
    start = time.monotonic()
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                          timeout=20)
    elapsed = time.monotonic() - start
    assert done.returncode == code, \
        f'exit code {done.returncode}, expected {code}: {done.stderr}'
    assert elapsed < 10, f'the process lived {elapsed:.1f} s, the watchdog did not fire'
    return done.stdout


def test_watchdog_exits_a_hung_teardown_with_the_node_code():
    """A teardown stuck past the timeout ends with the given code and says why."""
    stdout = run_hung(HANGING_TEARDOWN, 3)
    lines = stdout.splitlines()
    assert lines[0] == 'summary line', f'the output before the teardown is lost: {lines!r}'
    assert lines[1].startswith('[probe] the middleware teardown hung for 0.2 s'), \
        f'no explanation on stdout: {stdout!r}'


NO_POSIX_TIMERS = """
import ctypes, time
def no_libc(*args, **kwargs):
    raise OSError('no libc here')
ctypes.CDLL = no_libc  # as on a platform without timer_create
from dob_servo.runtime.exit_signals import exit_if_teardown_hangs
exit_if_teardown_hangs('probe', 4, timeout=0.2)
time.sleep(30)  # a hang that releases the GIL: the fallback thread can end it
"""


def test_watchdog_falls_back_to_a_thread_without_posix_timers():
    """Without POSIX timers a threading.Timer still ends a GIL-free hang with the code."""
    stdout = run_hung(NO_POSIX_TIMERS, 4)
    assert stdout.startswith('[probe] the middleware teardown hung for 0.2 s'), \
        f'no explanation on stdout: {stdout!r}'


def test_cancelled_watchdog_leaves_the_exit_code_alone():
    """A teardown that returns in time cancels the watchdog: exit 0, nothing printed."""
    done = subprocess.run([sys.executable, '-c', QUICK_TEARDOWN + 'import time\n'
                           'time.sleep(0.6)\n'], capture_output=True, text=True, timeout=20)
    assert done.returncode == 0, f'exit code {done.returncode}: {done.stderr}'
    assert done.stderr == '', f'unexpected stderr: {done.stderr!r}'


SIGINT_DURING_WORK = """
import os, signal
from dob_servo.runtime.exit_signals import sigint_without_keyboard_interrupt
sigint_without_keyboard_interrupt()
os.kill(os.getpid(), signal.SIGINT)
total = sum(range(100_000))  # bytecodes run after the signal: no KeyboardInterrupt here
print('finished', total)
"""


def test_sigint_raises_no_keyboard_interrupt_mid_work():
    """After sigint_without_keyboard_interrupt a SIGINT lets running Python code finish."""
    done = subprocess.run([sys.executable, '-c', SIGINT_DURING_WORK], capture_output=True,
                          text=True, timeout=20)
    assert done.returncode == 0 and 'KeyboardInterrupt' not in done.stderr, \
        f'exit code {done.returncode}: {done.stderr}'
    assert done.stdout.strip() == f'finished {sum(range(100_000))}', \
        f'the work was interrupted: {done.stdout!r}'
