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
Where and when a bench ran: the fields every ``bench/results/*.json`` keeps.

:func:`provenance` returns the host name, kernel, CPU model, CPU count, Python
version, the UTC date and time, and the git commit of the working tree (with
``dirty`` when it has uncommitted changes), so a figure can be traced to the
code and the machine that made it. :func:`load_average` is the host's load
(1, 5, 15 min) at a moment of the run.
"""

import datetime
import json
import os
import platform
import subprocess

__all__ = ['load_average', 'provenance', 'write_result_json']

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cpu_model():
    """Return the first ``model name`` of /proc/cpuinfo, or the platform's processor."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as handle:
            for line in handle:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _git(*args):
    """Return the output of ``git args`` in the repository, or None without git."""
    try:
        proc = subprocess.run(['git', '-C', REPO, *args], capture_output=True, text=True,
                              timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def load_average():
    """Return the host's load average over 1, 5 and 15 min (runnable tasks)."""
    return [round(value, 2) for value in os.getloadavg()]


def provenance():
    """
    Return the machine, date and commit of a bench run (a JSON-able dict).

    Returns
    -------
    dict
        ``host``, ``kernel``, ``cpu_model``, ``cpus``, ``python``, ``date``
        (UTC, ISO 8601, seconds), ``commit`` (40 hex digits, or None outside
        git) and ``dirty`` (uncommitted changes in the tree outside
        ``bench/results``).

    """
    # Results being rewritten do not change the code that makes them.
    status = _git('status', '--porcelain', '--untracked-files=no', '--', '.',
                  ':!bench/results')
    return {'host': platform.node(), 'kernel': platform.release(), 'cpu_model': _cpu_model(),
            'cpus': os.cpu_count(), 'python': platform.python_version(),
            'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
            'commit': _git('rev-parse', 'HEAD'), 'dirty': bool(status)}


def write_result_json(path, result, bench):
    """Write `result` as indented JSON to `path` and say so, naming `bench` and the tables."""
    with open(path, 'w', encoding='utf-8') as handle:
        json.dump(result, handle, indent=2)
        handle.write('\n')
    print(f'{bench}: wrote {path}; tables: python bench/tables.py')
