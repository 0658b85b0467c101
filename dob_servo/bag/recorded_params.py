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
The parameters the nodes ran with, as an MCAP Metadata record of a bag.

The recorder asks each servo node for its parameters and stores them in one
Metadata record named :data:`PARAMETERS_RECORD`: one key per node (its full
name, e.g. ``/controller``) whose value is the JSON object
``{parameter: value}``, and the key ``missing``, the JSON object
``{node: reason}`` of the nodes that did not answer. The changes made while
the run lasted (``/parameter_events``) are the record
:data:`PARAMETER_EVENTS_RECORD`, key ``events``: a JSON list of
``{"log_time_ns", "stamp_ns", "node", "changed": {parameter: value},
"deleted": [parameter]}`` in arrival order. Non-finite floats (the
controller's default ``u_max`` is inf) are written as Python's ``json`` writes
them (``Infinity``, ``-Infinity``, ``NaN``). rosbag2 ignores the record (it
reads only its own ``rosbag2`` record).
"""

from dataclasses import dataclass, field
import json
from typing import Any, Mapping, Optional, Sequence

from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import metadata_record

__all__ = ['decode_parameters', 'encode_parameter_events', 'encode_parameters',
           'PARAMETER_EVENTS_RECORD', 'PARAMETERS_RECORD', 'read_parameter_events',
           'read_parameters', 'RecordedParameters']

#: Name of the Metadata record of the nodes' parameters.
PARAMETERS_RECORD = 'dob_servo.parameters'
#: Name of the Metadata record of the parameter changes during the run.
PARAMETER_EVENTS_RECORD = 'dob_servo.parameter_events'
_MISSING_KEY = 'missing'


@dataclass
class RecordedParameters:
    """
    The parameters the nodes of a run ran with.

    Attributes
    ----------
    nodes : dict
        ``{'/' + node name: {parameter: value}}``, e.g. ``{'/controller': {'kp': 10.0}}``,
        without the run's namespace.
    missing : dict
        ``{'/' + node name: reason}`` of the nodes whose parameters are not known.
    namespace : str
        The namespace the nodes ran in (``''``: the root), e.g. ``'/axis1'``.

    """

    nodes: dict = field(default_factory=dict)
    missing: dict = field(default_factory=dict)
    namespace: str = ''

    def params_by_node(self) -> dict[str, dict[str, Any]]:
        """
        Return the parameters keyed by node name without the leading slash.

        Returns
        -------
        dict
            ``{'controller': {...}, ...}``, the shape of
            :func:`dob_servo.core.config.merge_params_files`.

        """
        return {name.lstrip('/'): dict(params) for name, params in self.nodes.items()}


def encode_parameters(nodes: Mapping[str, Mapping[str, Any]],
                      missing: Mapping[str, str]) -> dict[str, str]:
    """
    Encode the nodes' parameters as the content of the Metadata record.

    Parameters
    ----------
    nodes : dict
        ``{node full name: {parameter: value}}`` (bool, int, float, str or lists).
    missing : dict
        ``{node full name: reason}``.

    Returns
    -------
    dict of str to str
        One JSON object per node, and ``missing``.

    """
    content = {name: json.dumps(dict(sorted(params.items())))
               for name, params in sorted(nodes.items())}
    content[_MISSING_KEY] = json.dumps(dict(sorted(missing.items())))
    return content


def decode_parameters(content: Mapping[str, str], where: str = 'bag') -> RecordedParameters:
    """
    Decode the Metadata record's content.

    Parameters
    ----------
    content : dict of str to str
        As written by :func:`encode_parameters`.
    where : str
        The bag, for messages.

    Returns
    -------
    RecordedParameters

    Raises
    ------
    BagError
        If a value is not the expected JSON object.

    """
    result = RecordedParameters()
    namespaces = {key.rsplit('/', 1)[0] for key in content if key != _MISSING_KEY}
    if len(namespaces) == 1:
        result.namespace = namespaces.pop()

    def node_key(name: str) -> str:
        return name[len(result.namespace):] if name.startswith(result.namespace + '/') else name

    for key, text in content.items():
        try:
            value = json.loads(text)
        except ValueError:
            value = None
        if not isinstance(value, dict):
            raise BagError(f'{where}: metadata {PARAMETERS_RECORD} key {key!r} is not a JSON '
                           'object')
        if key == _MISSING_KEY:
            result.missing = {node_key(str(k)): str(v) for k, v in value.items()}
        else:
            result.nodes[node_key(key)] = value
    return result


def read_parameters(bag: str) -> Optional[RecordedParameters]:
    """
    Read the recorded parameters of a bag.

    Parameters
    ----------
    bag : str
        Bag directory or ``.mcap`` file.

    Returns
    -------
    RecordedParameters or None
        None for a bag without the record (an older recorder, or another tool).

    """
    content = metadata_record(bag, PARAMETERS_RECORD)
    return None if content is None else decode_parameters(content, bag)


def encode_parameter_events(events: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """
    Encode the parameter changes of a run as the content of their Metadata record.

    Parameters
    ----------
    events : list of dict
        ``{'log_time_ns', 'stamp_ns', 'node', 'changed', 'deleted'}`` each.

    Returns
    -------
    dict of str to str
        ``{'events': JSON list}``.

    """
    return {'events': json.dumps([dict(event) for event in events])}


def read_parameter_events(bag: str) -> Optional[list[dict[str, Any]]]:
    """
    Read the parameter changes recorded during a run.

    Parameters
    ----------
    bag : str
        Bag directory or ``.mcap`` file.

    Returns
    -------
    list of dict or None
        The events in arrival order; None for a bag without the record.

    Raises
    ------
    BagError
        If the record is not a JSON list.

    """
    content = metadata_record(bag, PARAMETER_EVENTS_RECORD)
    if content is None:
        return None
    try:
        events = json.loads(content.get('events', ''))
    except ValueError:
        events = None
    if not isinstance(events, list):
        raise BagError(f'{bag}: metadata {PARAMETER_EVENTS_RECORD} has no JSON list of events')
    return events
