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
Message definition text and RIHS01 type hashes of installed ROS 2 types.

The text is built exactly as rosbag2's ``LocalMessageDefinitionSource``
(Jazzy) builds the ``ros2msg`` schema of an MCAP channel: the ``.msg`` file of
the root type, then, depth first in sorted order, every dependency not yet
written, each after a line of 80 ``=`` and ``MSG: pkg/Type``. The type hash
is read from the ``.json`` type-description file that rosidl installs next to
the ``.msg`` file (``share/<pkg>/msg/<Type>.json``).
"""

import functools
import json
import os
import re

from dob_servo.bag.errors import BagError

__all__ = ['DELIMITER', 'message_definition', 'share_directory', 'split_type', 'type_hash']

DELIMITER = '=' * 80 + '\n'

_TYPE_RE = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$')
_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))


def split_type(type_name: str) -> tuple[str, str]:
    """
    Split a message type name into package and message name.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type`` or ``pkg/Type``.

    Returns
    -------
    tuple of str
        ``(pkg, Type)``.

    Raises
    ------
    BagError
        If the name is not of that form.

    """
    match = _TYPE_RE.match(type_name)
    if not match:
        raise BagError(f'message type name not understood: {type_name!r}')
    return match.group(1), match.group(2)


def _prefixes() -> list[str]:
    paths = os.environ.get('AMENT_PREFIX_PATH', '')
    return [p for p in paths.split(os.pathsep) if p]


@functools.lru_cache(maxsize=None)
def share_directory(package: str) -> str:
    """
    Find the ``share/<package>`` directory of an installed package.

    Parameters
    ----------
    package : str
        Package name, e.g. ``sensor_msgs``.

    Returns
    -------
    str
        The directory.

    Raises
    ------
    BagError
        If no prefix of ``AMENT_PREFIX_PATH`` has the package.

    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(package)
    except ImportError:  # pragma: no cover - ament_index_python comes with rclpy
        pass
    except Exception:  # PackageNotFoundError, or a broken index: look ourselves
        pass
    for prefix in _prefixes():
        candidate = os.path.join(prefix, 'share', package)
        if os.path.isdir(candidate):
            return candidate
    raise BagError(f'package {package!r} not found under AMENT_PREFIX_PATH')


def _read_msg(type_name: str) -> tuple[str, str]:
    package, name = split_type(type_name)
    path = os.path.join(share_directory(package), 'msg', name + '.msg')
    try:
        with open(path, encoding='utf-8') as stream:
            return package, stream.read()
    except OSError as error:
        raise BagError(f'{path}: no message definition for {type_name} ({error.strerror})')


def _dependencies(text: str, package: str) -> list[str]:
    found = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else package + '/' + field_type)
    return sorted(found)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """
    Build the complete ``ros2msg`` definition text of a message type.

    Parameters
    ----------
    type_name : str
        Root type, e.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    str
        The definition text as rosbag2 (Jazzy) stores it in an MCAP schema.

    Raises
    ------
    BagError
        If a definition file is missing.

    """
    seen = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'reached max recursion depth resolving definition of {type_name}')
        package, text = _read_msg(name)
        result = text
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                result += '\n' + DELIMITER + 'MSG: ' + dep + '\n' + append(dep, depth - 1)
        return result

    return append(type_name, 50)


def _canonical(type_name: str) -> str:
    package, name = split_type(type_name)
    return f'{package}/msg/{name}'


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """
    Look up the RIHS01 type description hash of a message type.

    Parameters
    ----------
    type_name : str
        E.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    str
        ``RIHS01_<64 hex digits>``, or ``''`` if the installed package has no
        type-description file (rosbag2 then also records an empty hash).

    """
    full = _canonical(type_name)
    package, name = split_type(type_name)
    try:
        path = os.path.join(share_directory(package), 'msg', name + '.json')
        with open(path, encoding='utf-8') as stream:
            description = json.load(stream)
    except (BagError, OSError, ValueError):
        return ''
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == full:
            return entry.get('hash_string', '')
    return ''
