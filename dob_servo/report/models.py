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
The models of the report: P, C, Pn and Q of the loop a run was recorded with.

Used for the predictions and the robust-stability check. For each run they
come from the parameters the nodes ran with, recorded in its bag
(:func:`dob_servo.bag.recorded_params.read_parameters`); ``--params-file`` files
override them for every run; a bag without recorded parameters falls back
to ``config/paper.yaml``, with a note. They are built through the mapping
the simulator uses (:func:`controller_config_from_params`,
:meth:`PlantConfig.from_params`).
"""

from dataclasses import dataclass
import json
from pathlib import Path

from dob_servo.core import loops
from dob_servo.core.config import (config_dir, controller_config_from_params,
                                   merge_params_files, PlantConfig)

__all__ = ['loop_key', 'Models', 'models_for_runs', 'NO_RECORD_NOTE']

#: The report's note for a bag without recorded parameters.
NO_RECORD_NOTE = 'predictions from config/paper.yaml: the bag holds no recorded parameters'
#: The nodes whose parameters make the models.
MODEL_NODES = ('plant', 'controller')


@dataclass
class Models:
    """
    The configured models: P, C (PID with its derivative filter), Pn and Q.

    Attributes
    ----------
    source : list of str
        The params files read, or the bag whose recorded parameters were used.
    default : bool
        True when they are the package default (config/paper.yaml).
    origin : str
        ``recorded`` (the bag's parameters), ``files`` (``--params-file``)
        or ``default``.
    note : str
        Where the models come from, in one sentence for the report.
    plant, nominal, q : TransferFunction
        P(s), Pn(s), Q(s).
    controller : TransferFunction
        C(s).
    config : ControllerConfig
        The controller settings.
    plant_config : PlantConfig
        The plant settings (the sampled prediction of a realtime run simulates them).
    command_delay : int
        The plant's lockstep ``command_delay`` (steps): a run with one is predicted
        by the sampled loop at that delay.

    """

    source: list
    default: bool
    plant: object
    nominal: object
    q: object
    controller: object
    config: object
    origin: str = 'default'
    note: str = ''
    plant_config: object = None
    command_delay: int = 0

    @classmethod
    def from_params(cls, params, source, origin, note=''):
        """
        Build from node parameters, ``{node: {parameter: value}}``.

        Raises
        ------
        ConfigError
            Invalid model or controller settings.

        """
        plant_params = dict(params.get('plant', {}))
        if not any(float(v) for v in plant_params.get('initial_state', ())):
            plant_params['initial_state'] = []   # as the plant node: [0.0] means zeros
        plant = PlantConfig.from_params(plant_params)
        config = controller_config_from_params(params.get('controller', {}))
        controller = loops.pid_controller(config.kp, config.ki, config.kd,
                                          config.derivative_filter_time)
        return cls(source=[str(f) for f in source], default=origin == 'default',
                   plant=plant.model(), nominal=config.nominal(), q=config.q_filter(),
                   controller=controller, config=config, origin=origin, note=note,
                   plant_config=plant,
                   command_delay=int(plant_params.get('command_delay', 0) or 0))

    @classmethod
    def from_files(cls, params_files=None):
        """
        Build from params files (config/paper.yaml when none is given).

        Raises
        ------
        ConfigError
            Missing or malformed file, invalid model.

        """
        default = not params_files
        files = [_default_file()] if default else [Path(f) for f in params_files]
        note = ('models from config/paper.yaml' if default else
                'models from --params-file ' + ', '.join(str(f) for f in files) +
                ' (overriding any parameters recorded in the bags)')
        return cls.from_params(merge_params_files(files), files,
                               'default' if default else 'files', note)

    @classmethod
    def from_recorded(cls, recorded, bag_dir):
        """
        Build from the parameters recorded in a bag; a missing node falls back to the default.

        Parameters
        ----------
        recorded : RecordedParameters
            From :func:`dob_servo.bag.recorded_params.read_parameters`.
        bag_dir : str
            The bag, named in the note.

        Raises
        ------
        ConfigError
            If the recorded parameters describe an invalid model.

        """
        params = merge_params_files([_default_file()])
        by_node = recorded.params_by_node()
        fallbacks = []
        for node in MODEL_NODES:
            if node in by_node:
                params[node].update(by_node[node])
            else:
                why = recorded.missing.get(f'/{node}', 'not recorded')
                fallbacks.append(f'/{node} ({why}) from config/paper.yaml')
        note = f'models from the parameters recorded in {bag_dir}'
        if fallbacks:
            note += '; ' + ', '.join(fallbacks)
        return cls.from_params(params, [bag_dir], 'recorded', note)

    def key(self):
        """Return what identifies the loop (the models, not their source)."""
        return loop_key(self.describe())

    def loop(self, dob):
        """Return the continuous :class:`loops.ClosedLoop` with or without the DOB."""
        if dob:
            return loops.closed_loop(self.plant, self.controller, self.nominal, self.q)
        return loops.closed_loop(self.plant, self.controller)

    def describe(self):
        """Return the models as a dict of coefficient lists and settings."""
        c = self.config
        return {
            'source': self.source, 'default': self.default, 'origin': self.origin,
            'note': self.note,
            'plant': {'num': list(self.plant.num), 'den': list(self.plant.den)},
            'nominal': {'num': list(c.nominal_num), 'den': list(c.nominal_den)},
            'q': {'num': self.q.num.tolist(), 'den': self.q.den.tolist(), 'tau': c.dob_tau,
                  'order': c.dob_order, 'relative_degree': c.dob_relative_degree},
            'pid': {'kp': c.kp, 'ki': c.ki, 'kd': c.kd,
                    'derivative_filter_time': c.derivative_filter_time},
            'dob_method': c.dob_method, 'dob_input': c.dob_input,
            'dob_prediction_steps': c.dob_prediction_steps, 'sample_time': c.sample_time,
            'command_delay': self.command_delay,
        }


def loop_key(description):
    """
    Return what identifies a loop in :meth:`Models.describe` output.

    Returns
    -------
    str
        JSON of the models and settings, without where they come from.

    """
    return json.dumps({k: v for k, v in description.items()
                       if k not in ('source', 'default', 'origin', 'note')}, sort_keys=True)


def _default_file():
    return config_dir() / 'paper.yaml'


def models_for_runs(runs, params_files=()):
    """
    Return the models of each run.

    ``params_files`` (``--params-file``) give every run the same models; without
    them each run gets the parameters recorded in its bag, or the default
    (:data:`NO_RECORD_NOTE`) when its bag holds none.

    Parameters
    ----------
    runs : list of Run
        The loaded runs (``parameters`` from their bags).
    params_files : sequence of str
        ``--params-file`` arguments.

    Returns
    -------
    list of Models
        One per run, in order; runs with the same source share one object.

    Raises
    ------
    ConfigError
        Bad params files or recorded parameters.

    """
    if params_files:
        shared = Models.from_files(params_files)
        return [shared for _ in runs]
    default = None
    out = []
    for run in runs:
        if run.parameters is None:
            if default is None:
                default = Models.from_files()
                default.note = NO_RECORD_NOTE
            out.append(default)
        else:
            out.append(Models.from_recorded(run.parameters, run.bag_dir))
    return out
