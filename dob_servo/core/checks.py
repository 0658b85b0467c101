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

"""Validation of user-supplied numbers, shared by the core modules."""

import math
from typing import Any, Optional

from .errors import ConfigError

__all__ = ['finite_number', 'positive_number']


def finite_number(name: str, value: Any, minimum: Optional[float] = None) -> float:
    """
    Return `value` as a finite float, at least `minimum` if given.

    Raises
    ------
    ConfigError
        Naming `name`, for a bool, a non-number, NaN, inf or a value below `minimum`.

    """
    if isinstance(value, bool):
        raise ConfigError(f'{name} must be a number, got {value!r}')
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise ConfigError(f'{name} must be finite, got {value!r}')
    if minimum is not None and value < minimum:
        raise ConfigError(f'{name} must be >= {minimum}, got {value!r}')
    return value


def positive_number(name: str, value: Any, unit: str = '') -> float:
    """
    Return `value` as a positive finite float.

    Raises
    ------
    ConfigError
        Naming `name` (and `unit`), for a non-number, zero, a negative value, NaN or inf.

    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f'{name} must be a number, got {value!r}') from None
    if not (value > 0.0 and math.isfinite(value)):
        suffix = f' {unit}' if unit else ''
        raise ConfigError(f'{name} must be positive and finite, got {value!r}{suffix}')
    return value
