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
Runs of the report: the controller and plant states of a bag, joined on the step index.

A run is the controller state (``/servo/controller_state``) and the plant
state (``/servo/plant_state``) of a bag, joined on the step index
``k = round(t / dt)``, so ``delta`` (controller) and ``d`` (plant) belong to
the same step. The states are read by :func:`dob_servo.bag.series.load_states`
(``load_run`` decodes every servo topic, about three times slower on a
recorded run); the reference and the disturbance come from the parameters
recorded in the bag, their samples checked against them, or are recognised
from the samples in a bag without that record
(:func:`dob_servo.report.recorded_signals.run_signals`).

Every value is in SI units: time s, position rad, voltage V.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path

from dob_servo.bag.errors import BagError
from dob_servo.bag.plant_stats import read_plant_stats
from dob_servo.bag.recorded_params import read_parameter_events, read_parameters
from dob_servo.bag.series import load_states
from dob_servo.core.supervisor import FAULT_NAMES
from dob_servo.wire import topics
import numpy as np

from .recognition import SignalInfo
from .recorded_signals import run_signals, RunSignals

__all__ = ['load', 'Run']


@dataclass
class Run:
    """
    One recorded run, controller and plant state joined on the step index.

    Attributes
    ----------
    label : str
        Name in the report (``experiment/variant`` or the bag directory name).
    bag_dir : str
        Where it was read.
    experiment : str or None
        Paper experiment name when known (``--paper``), else None.
    dt : float
        Step (s), median spacing of the controller states.
    t, r, y, u, u_r, delta, d, saturated : ndarray, shape (n,)
        Step time (s), reference (rad), measured output (rad), command (V),
        PID output (V), DOB estimate (V, controller), disturbance (V, plant,
        same step), saturation flag.
    d_previous : ndarray, shape (n,)
        d of step k - 1 (NaN where that step is missing).
    dob : bool
        Whether the DOB compensated (dob_enabled on more than half the steps, or
        until the supervisor switched it off).
    dob_mixed : bool
        dob_enabled changed during the run.
    supervisor_fault : str
        The worst fault the controller's supervisor latched during the run
        (``DOB switched off``, ``command held``), '' if none.
    supervisor_trip_t : float or None
        Time of the first step with a latched fault (s), None if none.
    missing_steps : int
        Steps absent from one of the two state topics within the run.
    topics : dict
        Message count per topic.
    reference, disturbance : SignalInfo
        From the recorded parameters, or recognised from the samples.
    signals : RunSignals
        Both, their recorded profiles and the check of the samples against them.
    command_age : ndarray, shape (n,)
        Age (periods) of the command the plant applied at each step, k minus the
        step of its stamp (``command_t``); NaN where the bag does not say.
    parameters : RecordedParameters or None
        The parameters the nodes ran with, recorded in the bag; None if it holds none.
    plant_stats : dict or None
        The realtime plant's statistics recorded in the bag, ``{kind: statistics}``
        (:mod:`dob_servo.bag.plant_stats`); None if it holds none (lockstep, older bags).

    """

    label: str
    bag_dir: str
    experiment: object
    dt: float
    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    u_r: np.ndarray
    delta: np.ndarray
    d: np.ndarray
    d_previous: np.ndarray
    saturated: np.ndarray
    dob: bool
    dob_mixed: bool
    missing_steps: int
    topics: dict = field(default_factory=dict)
    reference: SignalInfo = None
    disturbance: SignalInfo = None
    parameters: object = None
    plant_stats: object = None
    signals: RunSignals = None
    command_age: np.ndarray = None
    supervisor_fault: str = ''
    supervisor_trip_t: object = None

    @property
    def variant(self):
        """Return ``pid_dob`` or ``pid``."""
        return 'pid_dob' if self.dob else 'pid'

    @property
    def fault_verdict(self):
        """Return the verdict line of a run whose supervisor tripped, '' if it did not."""
        if not self.supervisor_fault:
            return ''
        return (f'{self.supervisor_fault} at {self.supervisor_trip_t:.3f} s: claims about '
                'the DOB do not apply to this run')


def _state_steps(bag_dir, topic, states, dt=None):
    n = states['t'].size
    if n < 2:
        raise BagError(f'{bag_dir}: {topic} has {n} message(s); a run needs at least 2')
    if dt is None:
        steps = np.diff(states['t'])
        dt = round(float(np.median(steps)) * 1e9) / 1e9
        if not (dt > 0.0 and math.isfinite(dt)):
            raise BagError(f'{bag_dir}: {topic} times do not increase (median step {dt!r} s)')
    return np.rint(states['t'] / dt).astype(np.int64), dt


def load(bag_dir, label=None, experiment=None, require=()):
    """
    Read a bag into a :class:`Run`.

    Parameters
    ----------
    bag_dir : str
        Bag directory (or its ``.mcap`` file).
    label : str, optional
        Name in the report; the directory name by default.
    experiment : str, optional
        Paper experiment name.
    require : iterable of str
        Topics required in addition to the controller and plant states.

    Raises
    ------
    BagError
        Missing, truncated or foreign file, missing topic, or no usable steps.

    """
    data = load_states(bag_dir, require)
    c, p = data.controller, data.plant
    kc, dt = _state_steps(bag_dir, topics.CONTROLLER_STATE, c)
    kp, _ = _state_steps(bag_dir, topics.PLANT_STATE, p, dt)
    common, ic, ip = np.intersect1d(kc, kp, return_indices=True)
    if common.size < 2:
        raise BagError(f'{bag_dir}: {topics.CONTROLLER_STATE} and {topics.PLANT_STATE} '
                       'share fewer than 2 steps')
    missing = int(common[-1] - common[0] + 1 - common.size)
    d = p['disturbance'][ip]
    d_previous = np.full(common.size, np.nan)
    consecutive = np.flatnonzero(np.diff(common) == 1) + 1
    d_previous[consecutive] = d[consecutive - 1]
    enabled = c['dob_enabled'][ic] > 0.5
    values = {name: c[name][ic] for name in ('t', 'r', 'y', 'u', 'u_r', 'delta')}
    for name, array in values.items():
        if not np.all(np.isfinite(array)):
            raise BagError(f'{bag_dir}: {topics.CONTROLLER_STATE} field {name!r} has '
                           'non-finite values')
    if not np.all(np.isfinite(d)):
        raise BagError(f'{bag_dir}: {topics.PLANT_STATE} field \'disturbance\' has '
                       'non-finite values')
    run = Run(label=label or Path(data.bag_dir).name, bag_dir=str(data.bag_dir),
              experiment=experiment, dt=dt, d=d, d_previous=d_previous,
              saturated=c['saturated'][ic] > 0.5, dob=bool(np.mean(enabled) > 0.5),
              dob_mixed=bool(enabled.any() and not enabled.all()), missing_steps=missing,
              topics=dict(data.topics), **values)
    faults = c['supervisor_fault'][ic]
    tripped = np.flatnonzero(faults > 0.5)
    if tripped.size:
        run.supervisor_fault = FAULT_NAMES.get(int(np.max(faults)), 'supervisor fault')
        run.supervisor_trip_t = float(values['t'][tripped[0]])
        # The variant is the one configured: on until the supervisor switched it off.
        run.dob = bool(enabled[:tripped[0] + 1].any()) or run.dob
    run.command_age = common - np.floor(p['command_t'][ip] / dt + 1e-6)
    run.parameters = read_parameters(bag_dir)
    run.plant_stats = read_plant_stats(bag_dir)
    events = read_parameter_events(bag_dir) if run.parameters is not None else None
    run.signals = run_signals(run.t, {'reference': run.r, 'disturbance': run.d},
                              run.parameters, events)
    run.reference, run.disturbance = run.signals.reference, run.signals.disturbance
    return run
