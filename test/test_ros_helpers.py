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
The test helpers without ROS: the test domain, and which stalls a test leaves out.

The domain is ROS_DOMAIN_ID when set, else one no other test process holds. A
stall (commands over 20 ms old) is left out only when a witness saw it.
"""

import subprocess
import sys

import numpy as np
import pytest

from ros_helpers import private_domain, REPO, Stalls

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


def stall_run(witness_gaps):
    """
    Return the Stalls of a synthetic 4-s record with two stalls of 100 ms (commands 20+ ms old).

    One stall starts at step 1000, one at step 3000; step k is published at k ms
    (monotonic ns), and `witness_gaps` are the witnesses' ``{cpu: [[end_ns, ms]]}``.
    """
    t = np.arange(4000) * 1e-3
    command_t = t - 1e-3
    for first in (1000, 3000):
        command_t[first:first + 100] = t[first] - 0.021  # held: it ages past 20 ms
    command_t[3050:3100] = np.nan  # the watchdog zeroed u
    return Stalls(t, command_t, 0.02, 0.5, t * 1e9, witness_gaps)


def test_only_a_witnessed_stall_is_left_out():
    ms = 1_000_000
    # A witness on CPU 1 did not run from 980 to 1100 ms: the first stall (the span
    # from 20 ms before its first stale step, 980..1099 ms) is the host's.
    stalls = stall_run({0: [], 1: [[1100 * ms, 120.0]]})
    assert [seen for _, _, seen in stalls.stalls] == [True, False], \
        f'the first stall is the host\'s, the second no witness saw: {stalls.describe()}'
    assert not stalls.judged[1000:1600].any() and stalls.judged[1600], \
        'the host stall and the 0.5 s after it are left out, then judged again'
    assert stalls.judged[3000:3100].all(), 'a stall no witness saw is judged'
    everything = np.ones(4000, dtype=bool)
    np.testing.assert_allclose(stalls.left_out(everything), 0.6, atol=1.5e-3,
                               err_msg='100 ms of stall + 0.5 s of recovery left out')
    with pytest.raises(AssertionError, match='1 host stalls'):
        stalls.check(everything, 'synthetic', max_share=0.10)  # 0.6 s of 4 s > 10 %
    stalls.check(everything, 'synthetic', max_share=0.16)
    with pytest.raises(AssertionError, match='at most 0'):
        stalls.check(everything, 'synthetic', max_stalls=0, max_share=1.0)


def test_a_stall_no_witness_saw_is_judged():
    stalls = stall_run({0: [], 1: []})
    assert stalls.judged.all(), f'no witness saw a stall, so every step is judged: ' \
        f'{stalls.describe()}'
    gaps_elsewhere = {0: [[500 * 1_000_000, 50.0]], 1: []}
    assert stall_run(gaps_elsewhere).judged.all(), 'a witness gap outside the stalls ' \
        'excuses nothing'
