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


"""The test domain: ROS_DOMAIN_ID when set, else one no other test process holds."""

import subprocess
import sys

import pytest

from ros_helpers import private_domain, REPO

CHILD = """
import sys
sys.path.insert(0, sys.argv[1])
from ros_helpers import private_domain
print(private_domain({}, range(200, 203), sys.argv[2]))
"""


def test_environment_domain_wins(tmp_path):
    assert private_domain({'ROS_DOMAIN_ID': '74'}, range(200, 203), tmp_path) == 74, \
        'ROS_DOMAIN_ID from the environment must be used as it is'


def test_concurrent_processes_get_different_domains(tmp_path):
    mine = private_domain({}, range(200, 203), tmp_path)
    assert mine == 200, f'the first free domain is 200, got {mine}'
    done = subprocess.run([sys.executable, '-c', CHILD, str(REPO / 'test'), str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f'child failed:\n{done.stderr}'
    assert done.stdout.split() == ['201'], \
        f'a second process while this one holds 200 must get 201: {done.stdout!r}'
    assert private_domain({}, range(200, 202), tmp_path) == 201, \
        'the child has ended, so 201 is free again (and 200 still ours)'


def test_no_free_domain_is_an_error(tmp_path):
    private_domain({}, range(210, 211), tmp_path)
    with pytest.raises(RuntimeError, match='ROS_DOMAIN_ID'):
        private_domain({}, range(210, 211), tmp_path)
