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
Copyright and license header check.

`ros2 pkg create` generates a test that calls ament_copyright. That package is
not on PyPI, so where it is missing this test applies the same rule itself:
every Python source file starts with a copyright line and the Apache-2.0
license notice.
"""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {'.venv', '.ros-clients', 'build', 'install', 'log', '.git', 'runs'}


def _python_files():
    for path in sorted(ROOT.rglob('*.py')):
        if not SKIP_DIRS.intersection(path.relative_to(ROOT).parts):
            yield path


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    try:
        from ament_copyright.main import main
    except ImportError:
        main = None
    if main is not None:
        rc = main(argv=['.', 'test'])
        assert rc == 0, 'Found errors'
        return
    missing = []
    for path in _python_files():
        head = path.read_text(encoding='utf-8').splitlines()[:15]
        text = '\n'.join(head)
        if 'Copyright' not in text or 'Apache License, Version 2.0' not in text:
            missing.append(str(path.relative_to(ROOT)))
    assert not missing, 'Files without copyright/license header:\n' + '\n'.join(missing)
