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
Recorded runs as numpy arrays, for the report and for tests.

:func:`load_run` reads a bag of one experiment and returns a :class:`RunData`
with one dict of equal-length float64 arrays per servo topic;
:func:`load_states` reads only the controller and plant states (what the
report needs, about three times faster on a recorded run). Times ``t`` are
seconds (from the message: header stamp, or the ``t`` field of the state
arrays); ``log_t`` is the bag's log (receive) time in seconds.

Examples
--------
>>> run = load_run('bags/dob_on')  # doctest: +SKIP
>>> run.controller['u'].shape, run.topics['/servo/command']  # doctest: +SKIP
((5000,), 5000)

"""

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

from dob_servo.bag.errors import BagError
from dob_servo.bag.reader import BagReader
from dob_servo.wire import cdr, topics
from dob_servo.wire.errors import WireError
import numpy as np
from numpy.typing import NDArray

__all__ = ['DEFAULT_REQUIRED', 'load_run', 'load_states', 'RunData']

#: Topics :func:`load_run` requires by default.
DEFAULT_REQUIRED = (topics.CONTROLLER_STATE, topics.PLANT_STATE)

#: Field layout of each state topic.
_STATE_FIELDS = {topics.CONTROLLER_STATE: topics.CONTROLLER_STATE_FIELDS,
                 topics.PLANT_STATE: topics.PLANT_STATE_FIELDS}
#: Topics of JointState messages.
_JOINT_TOPICS = (topics.JOINT_STATES, topics.REFERENCE, topics.DISTURBANCE, topics.COMMAND)

Series = dict[str, NDArray[np.float64]]


@dataclass
class RunData:
    """
    One recorded run.

    Attributes
    ----------
    controller : dict of str to numpy.ndarray
        ``/servo/controller_state`` by ``CONTROLLER_STATE_FIELDS`` (+ ``log_t``), shape (n,);
        the PID's derivative term is ``d_term`` (``d`` in older bags).
    plant : dict of str to numpy.ndarray
        ``/servo/plant_state`` by ``PLANT_STATE_FIELDS`` (+ ``log_t``); the
        fields an older layout lacks (``command_t``) are NaN; the disturbance
        applied is ``disturbance`` (``d`` in older bags), u + d is ``u_plus_d``.
    joint_states : dict of str to numpy.ndarray
        ``t``, ``position``, ``velocity``, ``effort`` (first joint: the command
        applied over the previous step, V; u + d in bags before ``command_t``), ``log_t``.
    reference : dict of str to numpy.ndarray
        ``t``, ``position`` (r), ``velocity``, ``log_t``.
    disturbance : dict of str to numpy.ndarray
        ``t``, ``value`` (d, from ``effort[0]``), ``log_t``.
    command : dict of str to numpy.ndarray
        ``t``, ``value`` (u, from ``effort[0]``), ``log_t``.
    clock : dict of str to numpy.ndarray
        ``t`` of every ``/clock`` message, ``log_t``.
    metadata : dict
        ``metadata.yaml`` (``rosbag2_bagfile_information``).
    topics : dict of str to int
        Message count per topic, the run's own without its namespace.
    namespace : str
        The namespace of the run's topics (``''``: the root), e.g. ``'/axis1'``;
        the series above are its topics.
    bag_dir : str
        Where it was read from.

    """

    controller: Series = field(default_factory=dict)
    plant: Series = field(default_factory=dict)
    joint_states: Series = field(default_factory=dict)
    reference: Series = field(default_factory=dict)
    disturbance: Series = field(default_factory=dict)
    command: Series = field(default_factory=dict)
    clock: Series = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    topics: dict[str, int] = field(default_factory=dict)
    namespace: str = ''
    bag_dir: str = ''


def _first(values: NDArray[np.float64]) -> float:
    return values[0] if len(values) else np.nan


def _joint_series(rows: Sequence[Sequence[float]], names: Sequence[str]) -> Series:
    arrays = {name: np.array([r[i] for r in rows], dtype=float) for i, name in enumerate(names)}
    return arrays


def _recorded_fields(bag_dir: str, topic: str, labels: Sequence[str]) -> tuple[str, ...]:
    """
    Return the current names of a recorded state layout's fields (from its labels).

    Fields are only ever added at the end, so an older bag's layout is a
    prefix of the current one (e.g. ``/servo/plant_state`` before
    ``command_t``), once the names it used are mapped by
    ``topics.RENAMED_FIELDS`` (``d``); an unlabelled message has the current layout.
    """
    fields = _STATE_FIELDS[topic]
    if not (labels and labels[0]):
        return fields
    renamed = topics.RENAMED_FIELDS[topic]
    recorded = tuple(renamed.get(name, name) for name in labels[0].split(','))
    if recorded != fields[:len(recorded)]:
        expected = ','.join(fields)
        raise BagError(f'{bag_dir}: {topic} labels {labels[0]!r} do not match {expected}')
    return recorded


def _state_series(bag_dir: str, topic: str, rows: Sequence[Any]) -> Series:
    fields = _STATE_FIELDS[topic]
    if not rows:
        return {name: np.zeros(0) for name in fields + ('log_t',)}
    labels, _ = rows[0][1]
    recorded = _recorded_fields(bag_dir, topic, labels)
    width = len(recorded)
    data = np.full((len(rows), len(fields)), np.nan)  # fields the bag lacks stay NaN
    for k, (_, (_, values)) in enumerate(rows):
        if len(values) != width:
            raise BagError(f'{bag_dir}: {topic} message {k} has {len(values)} values, '
                           f'expected {width}')
        data[k, :width] = values
    series = {name: data[:, i].copy() for i, name in enumerate(fields)}
    series['log_t'] = np.array([r[0] for r in rows], dtype=float) * 1e-9
    return series


def _decode(topic: str, log_time: int, data: bytes) -> tuple[Any, ...]:
    """Return the row of one message of a servo topic (times in s, state log time in ns)."""
    if topic in _STATE_FIELDS:
        return log_time, cdr.decode_float64_multi_array(data)
    if topic == topics.CLOCK:
        return log_time * 1e-9, cdr.decode_clock(data) * 1e-9
    stamp, _, pos, vel, eff = cdr.decode_joint_state(data)
    return log_time * 1e-9, stamp * 1e-9, _first(pos), _first(vel), _first(eff)


def _read(bag_dir: str, wanted: Iterable[str],
          require: Iterable[str]) -> tuple[RunData, dict[str, list[Any]]]:
    """Read the rows of the `wanted` topics present in a bag; return (RunData, rows)."""
    with BagReader(bag_dir) as bag:
        try:
            namespace = topics.servo_namespace(bag.topics)
        except ValueError as error:
            raise BagError(f'{bag.bag_dir}: {error}') from None
        bag.require_topics(namespace + t for t in require)
        servo_name = {namespace + t: t for t in wanted}
        present = [name for name in servo_name if name in bag.topics]
        rows: dict[str, list[Any]] = {servo_name[name]: [] for name in present}
        for name, log_time, data, _ in bag.messages(present):
            topic = servo_name[name]
            try:
                rows[topic].append(_decode(topic, log_time, data))
            except WireError as error:
                raise BagError(f'{bag.bag_dir}: cannot decode a {topic} message '
                               f'({error})') from None
        run = RunData(metadata=bag.metadata, bag_dir=bag.bag_dir, namespace=namespace,
                      topics={name[len(namespace):] if name.startswith(namespace + '/')
                              else name: info.count for name, info in bag.topics.items()})
    run.controller = _state_series(run.bag_dir, topics.CONTROLLER_STATE,
                                   rows.get(topics.CONTROLLER_STATE, []))
    run.plant = _state_series(run.bag_dir, topics.PLANT_STATE, rows.get(topics.PLANT_STATE, []))
    return run, rows


def load_run(bag_dir: str, require: Iterable[str] = DEFAULT_REQUIRED) -> RunData:
    """
    Load a recorded run into numpy arrays.

    Parameters
    ----------
    bag_dir : str
        Bag directory.
    require : iterable of str
        Topics that must be in the bag.

    Returns
    -------
    RunData
        The series; topics absent from the bag give empty arrays.

    Raises
    ------
    BagError
        If the bag is unreadable or a required topic is missing (naming both).

    """
    run, rows = _read(bag_dir, _JOINT_TOPICS + tuple(_STATE_FIELDS) + (topics.CLOCK,), require)
    joint_names = ('log_t', 't', 'position', 'velocity', 'effort')
    joints = {t: _joint_series(rows.get(t, []), joint_names) for t in _JOINT_TOPICS}
    run.joint_states = joints[topics.JOINT_STATES]
    ref = joints[topics.REFERENCE]
    run.reference = {k: ref[k] for k in ('t', 'position', 'velocity', 'log_t')}
    for name, topic in (('disturbance', topics.DISTURBANCE), ('command', topics.COMMAND)):
        src = joints[topic]
        setattr(run, name, {'t': src['t'], 'value': src['effort'], 'log_t': src['log_t']})
    run.clock = _joint_series(rows.get(topics.CLOCK, []), ('log_t', 't'))
    return run


def load_states(bag_dir: str, require: Sequence[str] = ()) -> RunData:
    """
    Load only the controller and plant states of a run, with the checks of :func:`load_run`.

    Parameters
    ----------
    bag_dir : str
        Bag directory (or its ``.mcap`` file).
    require : sequence of str
        Topics that must be in the bag besides the two states.

    Returns
    -------
    RunData
        ``controller``, ``plant``, ``metadata``, ``topics`` and ``bag_dir``
        filled; the other series are empty dicts.

    Raises
    ------
    BagError
        Unreadable bag, missing topic, undecodable message or wrong labels.

    """
    run, _ = _read(bag_dir, tuple(_STATE_FIELDS), DEFAULT_REQUIRED + tuple(require))
    return run
