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
The configured models of the report: P, C, Pn and Q from params files.

Used for the predictions and the robust-stability check; ``config/paper.yaml``
by default.
"""

from dataclasses import dataclass
from pathlib import Path

from dob_servo.core import loops
from dob_servo.core.config import (config_dir, controller_config_from_params,
                                   merge_params_files, PlantConfig)

__all__ = ['Models']


@dataclass
class Models:
    """
    The configured models: P, C (PID with its derivative filter), Pn and Q.

    Attributes
    ----------
    source : list of str
        The params files read.
    default : bool
        True when they are the package default (config/paper.yaml).
    plant, nominal, q : TransferFunction
        P(s), Pn(s), Q(s).
    controller : TransferFunction
        C(s).
    config : ControllerConfig
        The controller settings.

    """

    source: list
    default: bool
    plant: object
    nominal: object
    q: object
    controller: object
    config: object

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
        files = [config_dir() / 'paper.yaml'] if default else [Path(f) for f in params_files]
        params = merge_params_files(files)
        plant = PlantConfig.from_params(params['plant'])
        config = controller_config_from_params(params['controller'])
        controller = loops.pid_controller(config.kp, config.ki, config.kd,
                                          config.derivative_filter_time)
        return cls(source=[str(f) for f in files], default=default, plant=plant.model(),
                   nominal=config.nominal(), q=config.q_filter(), controller=controller,
                   config=config)

    def loop(self, dob):
        """Return the continuous :class:`loops.ClosedLoop` with or without the DOB."""
        if dob:
            return loops.closed_loop(self.plant, self.controller, self.nominal, self.q)
        return loops.closed_loop(self.plant, self.controller)

    def describe(self):
        """Return the models as a dict of coefficient lists and settings."""
        c = self.config
        return {
            'source': self.source, 'default': self.default,
            'plant': {'num': list(self.plant.num), 'den': list(self.plant.den)},
            'nominal': {'num': list(c.nominal_num), 'den': list(c.nominal_den)},
            'q': {'num': self.q.num.tolist(), 'den': self.q.den.tolist(), 'tau': c.dob_tau,
                  'order': c.dob_order, 'relative_degree': c.dob_relative_degree},
            'pid': {'kp': c.kp, 'ki': c.ki, 'kd': c.kd,
                    'derivative_filter_time': c.derivative_filter_time},
            'sample_time': c.sample_time,
        }
