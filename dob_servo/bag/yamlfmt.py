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
A small YAML emitter in the block style of yaml-cpp's ``YAML::Dump``.

rosbag2 writes ``metadata.yaml``, the MCAP ``rosbag2`` metadata record and the
``offered_qos_profiles`` channel metadata with yaml-cpp. Emitting the same
layout (two-space indent, sequences indented under their key, ``~`` for an
empty map, ``""`` for an empty string) keeps the files byte-for-byte close to
what ``ros2 bag record`` writes. Reading uses PyYAML (any YAML is accepted).
"""

import json
import re
from typing import Any

__all__ = ['dump']

_PLAIN = re.compile(r'^[A-Za-z_/][A-Za-z0-9_/.\-]*$')
_RESERVED = frozenset((
    'y', 'n', 'yes', 'no', 'true', 'false', 'on', 'off', 'null', '~'))


def _scalar(value: Any) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if _PLAIN.match(text) and text.lower() not in _RESERVED:
        return text
    return json.dumps(text)


def _emit(value: Any, indent: int, lines: list[str], prefix: str) -> None:
    """Append the lines of ``value``; ``prefix`` is what precedes it on its first line."""
    pad = ' ' * indent
    if isinstance(value, dict) and value:
        first = True
        for key, item in value.items():
            head = prefix if first else pad
            first = False
            if isinstance(item, dict) and item:
                lines.append(f'{head}{_scalar(key)}:')
                _emit(item, indent + 2, lines, ' ' * (indent + 2))
            elif isinstance(item, list) and item:
                lines.append(f'{head}{_scalar(key)}:')
                _emit(item, indent + 2, lines, ' ' * (indent + 2))
            else:
                lines.append(f'{head}{_scalar(key)}: {_flat(item)}')
    elif isinstance(value, list) and value:
        first = True
        for item in value:
            head = prefix if first else pad
            first = False
            if (isinstance(item, (dict, list))) and item:
                _emit(item, indent + 2, lines, head + '- ')
            else:
                lines.append(f'{head}- {_flat(item)}')
    else:
        lines.append(prefix + _flat(value))


def _flat(value: Any) -> str:
    if isinstance(value, dict):
        return '~' if not value else '{}'
    if isinstance(value, list):
        return '[]'
    return _scalar(value)


def dump(value: Any) -> str:
    """
    Emit a value as block YAML like yaml-cpp's ``YAML::Dump``.

    Parameters
    ----------
    value : dict or list
        Nested dicts (insertion order kept), lists, str, int, bool, None.

    Returns
    -------
    str
        The YAML text, without a trailing newline (as ``YAML::Dump``).

    """
    lines: list[str] = []
    _emit(value, 0, lines, '')
    return '\n'.join(lines)
