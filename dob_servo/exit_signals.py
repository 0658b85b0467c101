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

"""Process-exit helper shared by the node mains."""

import signal


def ignore_stop_signals():
    """
    Ignore SIGINT and SIGTERM from here on: the process is on its way out.

    A script that stops every node it started may signal one that is already
    exiting; without this, Python would print a KeyboardInterrupt traceback
    from its interpreter shutdown.
    """
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
