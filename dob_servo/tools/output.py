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

"""The tools' output files: a user's file is never replaced unless asked (``--overwrite``)."""

import os

from dob_servo.core.errors import DobServoError

__all__ = ['refuse_existing', 'write_new']


def refuse_existing(path: str, overwrite: bool) -> None:
    """
    Raise if `path` exists and `overwrite` is false.

    Raises
    ------
    DobServoError
        Naming the file and the option that replaces it.

    """
    if os.path.exists(path) and not overwrite:
        raise DobServoError(f'{path}: exists, will not overwrite it (--overwrite replaces it)')


def write_new(path: str, text: str, overwrite: bool) -> None:
    """Write `text` to `path`; an existing file only with `overwrite` (:func:`refuse_existing`)."""
    refuse_existing(path, overwrite)
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write(text)
