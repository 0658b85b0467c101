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

"""mypy over the typed parts of the package (settings in setup.cfg, section [mypy])."""

from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Packages whose every function is annotated.
TYPED_PATHS = ['dob_servo/core', 'dob_servo/wire', 'dob_servo/bag']


@pytest.mark.linter
def test_mypy():
    """Type-check the typed packages: mypy finds no errors."""
    result = subprocess.run([sys.executable, '-m', 'mypy', *TYPED_PATHS], cwd=ROOT,
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, \
        f'mypy {TYPED_PATHS} failed:\n{result.stdout}{result.stderr}'
