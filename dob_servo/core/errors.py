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

"""Exceptions of the dob_servo package."""

__all__ = ['ConfigError', 'DobServoError', 'ModelError']


class DobServoError(Exception):
    """Base class of every error raised on purpose by dob_servo."""


class ModelError(DobServoError, ValueError):
    """A transfer function or state-space model is not usable (non-finite, improper...)."""


class ConfigError(DobServoError, ValueError):
    """A user-supplied setting (gain, time constant, filter order, file) is invalid."""
