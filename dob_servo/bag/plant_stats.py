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
The realtime plant's statistics, as an MCAP Metadata record of a bag.

The realtime plant publishes two JSON objects on ``/servo/plant_stats`` (latched):
its start-up self-check (``"kind": "self_check"``: host, timer floor, round trip
to the controller, CPU latency request, the problems it warned about) and, at the
end of the run, the run's statistics (``"kind": "run"``: missed periods, command
age, period error, faults, the self-check again). The recorder stores the last of
each kind in the record :data:`PLANT_STATS_RECORD`, one key per kind whose value
is the JSON text as published. Lockstep runs publish none (their timing is exact),
and bags recorded before this record have none either.
"""

import json
from typing import Any, Mapping, Optional

from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import metadata_record

__all__ = ['decode_plant_stats', 'encode_plant_stats', 'PLANT_STATS_RECORD',
           'read_plant_stats']

#: Name of the Metadata record of the realtime plant's statistics.
PLANT_STATS_RECORD = 'dob_servo.plant_stats'


def encode_plant_stats(stats: Mapping[str, Mapping[str, Any]]) -> dict[str, str]:
    """Return the record's content for ``{kind: statistics}`` (each kind's JSON text)."""
    return {kind: json.dumps(value, sort_keys=True) for kind, value in stats.items()}


def decode_plant_stats(content: Mapping[str, str], where: str = 'bag') -> dict[str, Any]:
    """
    Return ``{kind: statistics}`` of a record's content.

    Raises
    ------
    BagError
        If a value is not a JSON object.

    """
    stats = {}
    for kind, text in content.items():
        try:
            value = json.loads(text)
        except ValueError as error:
            raise BagError(f'{where}: metadata {PLANT_STATS_RECORD} key {kind!r} is not JSON '
                           f'({error})') from None
        if not isinstance(value, dict):
            raise BagError(f'{where}: metadata {PLANT_STATS_RECORD} key {kind!r} is not a '
                           'JSON object')
        stats[kind] = value
    return stats


def read_plant_stats(bag: str) -> Optional[dict[str, Any]]:
    """
    Read the plant's statistics of a bag: ``{kind: statistics}``, or None without the record.

    Parameters
    ----------
    bag : str
        Bag directory or ``.mcap`` file.

    """
    content = metadata_record(bag, PLANT_STATS_RECORD)
    return None if content is None else decode_plant_stats(content, bag)
