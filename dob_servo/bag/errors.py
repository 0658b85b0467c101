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

"""Errors of the bag layer."""

from dob_servo.core.errors import DobServoError

__all__ = ['BagError', 'OutputExistsError']


class BagError(DobServoError):
    """
    A bag cannot be written, read or recovered.

    The message names the file and the problem in one line, so command-line
    tools print it as it is, without a traceback.
    """


class OutputExistsError(BagError):
    """
    An output exists and is not empty, and overwriting it was not asked for.

    A user error: command-line tools exit with code 2 on it. The message
    names the path and the option that allows replacing it.
    """
