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
Settings from ROS 2 params files, shared by the nodes and the offline simulator.

A params file maps node names (``/plant``, ``plant`` or ``/**``) to
``ros__parameters``; nested keys flatten to dotted names (``dob: {tau: ..}`` is
``dob.tau``). Later files override earlier ones, as with several
``--params-file`` arguments.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import yaml

from .controller import ControllerConfig
from .errors import ConfigError
from .paper import (PAPER_CONTROLLERS, PAPER_DURATION, PAPER_EXPERIMENTS, PAPER_PLANT_DEN,
                    PAPER_PLANT_NUM, PAPER_SAMPLE_TIME)
from .param_tables import (config_values, CONTROLLER_PARAMETERS, NODE_PARAMETERS,
                           PLANT_PARAMETERS, SOURCE_PARAMETERS, unknown_parameters)
from .plant import MeasurementNoise
from .xferfcn import TransferFunction

__all__ = ['check_known_names', 'config_dir', 'controller_config_from_params',
           'CONTROLLER_VARIANTS', 'experiment_files', 'experiment_from_files', 'ExperimentConfig',
           'EXPERIMENTS', 'load_params_file', 'merge_params_files', 'NODE_NAMES',
           'overridden_names', 'paper_experiment', 'PlantConfig', 'profile_spec', 'unknown_names']

#: Parameters of one node, flattened to dotted names.
Params = Dict[str, Any]
PathLike = Union[str, Path]

NODE_NAMES = ('plant', 'controller', 'reference', 'disturbance')
EXPERIMENTS = tuple(PAPER_EXPERIMENTS)
CONTROLLER_VARIANTS = tuple(PAPER_CONTROLLERS)


def config_dir() -> Path:
    """Return the directory of the package's params files (source tree or install share)."""
    here = Path(__file__).resolve().parents[2] / 'config'
    if (here / 'paper.yaml').is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('dob_servo')) / 'config'
    except Exception as error:  # noqa: BLE001 - any lookup failure means "not installed"
        raise ConfigError(f'cannot find the dob_servo config directory: {error}') from None


def _flatten(prefix: str, value: Any, out: Params) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(f'{prefix}.{key}' if prefix else str(key), item, out)
    else:
        out[prefix] = value


def load_params_file(path: PathLike) -> Dict[str, Params]:
    """
    Read one ROS 2 params file.

    Returns
    -------
    dict
        ``{node_name: {parameter: value}}`` with names without the leading
        slash and ``'**'`` for the wildcard section.

    Raises
    ------
    ConfigError
        Missing file, malformed YAML or a section without ``ros__parameters``.

    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as error:
        raise ConfigError(f'{path}: cannot read params file ({error.strerror})') from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ConfigError(f'{path}: malformed YAML{where}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: a params file must map node names to ros__parameters')
    result: Dict[str, Params] = {}
    for node, section in data.items():
        if not isinstance(section, dict) or 'ros__parameters' not in section:
            raise ConfigError(f'{path}: section {node!r} has no ros__parameters')
        params: Params = {}
        _flatten('', section['ros__parameters'] or {}, params)
        result.setdefault(str(node).lstrip('/'), {}).update(params)
    return result


def merge_params_files(paths: Iterable[PathLike]) -> Dict[str, Params]:
    """
    Merge params files in order; returns ``{node: params}`` for NODE_NAMES with '**' applied.

    As rcl does: a later value of a section replaces the earlier one in place, and
    the sections apply in the order they first appear, so a '/**' section that
    comes after a node's own section overrides it.
    """
    merged: Dict[str, Params] = {}
    for path in paths:
        for node, params in load_params_file(path).items():
            merged.setdefault(node, {}).update(params)
    result: Dict[str, Params] = {node: {} for node in NODE_NAMES}
    for node, params in merged.items():
        for target in NODE_NAMES if node == '**' else (node,) if node in result else ():
            result[target].update(params)
    return result


def unknown_names(sections: Mapping[str, Params],
                  nodes: Optional[Iterable[str]] = None) -> List[str]:
    """
    Return what a params file sets that no node knows, one text per name.

    Parameters
    ----------
    sections : dict
        ``{node_name: params}`` as :func:`load_params_file` returns it.
    nodes : iterable of str, optional
        The node sections to check the keys of (default: all); a section of
        another known node is skipped, one of an unknown node is reported.

    Returns
    -------
    list of str
        E.g. ``"unknown parameter 'kp_typo' for node 'controller'"`` or
        ``"unknown node section '/controler'"``.

    """
    wanted = set(NODE_PARAMETERS) if nodes is None else set(nodes)
    found = []
    for node, params in sections.items():
        if node == '**':
            every = [p for table in NODE_PARAMETERS.values() for p in table]
            found += [f"unknown parameter {name!r} in section '/**'"
                      for name in unknown_parameters(every, params)]
        elif node not in NODE_PARAMETERS:
            found.append(f"unknown node section '/{node}' (nodes: {', '.join(NODE_PARAMETERS)})")
        elif node in wanted:
            found += [f'unknown parameter {name!r} for node {node!r}'
                      for name in unknown_parameters(NODE_PARAMETERS[node], params)]
    return found


def overridden_names(paths: Iterable[PathLike],
                     nodes: Optional[Iterable[str]] = None) -> List[str]:
    """
    Return the values of node sections that a ``/**`` section silently overrides.

    rcl applies the sections in the order they first appear, so a node's own
    value loses to ``/**`` when ``/**`` first appeared after that node's
    section: ``sample_time`` in a user's ``/controller`` section after
    ``config/paper.yaml`` (whose ``/**`` comes last) never takes effect.

    Parameters
    ----------
    paths : iterable of path
        The params files, in order.
    nodes : iterable of str, optional
        The node sections to check (default: NODE_NAMES).

    Returns
    -------
    list of str
        One text per overridden value, naming both values and files.

    """
    order: List[str] = []
    values: Dict[str, Dict[str, Tuple[Any, str]]] = {}
    for path in paths:
        for node, params in load_params_file(path).items():
            if node not in values:
                order.append(node)
                values[node] = {}
            values[node].update({key: (value, str(path)) for key, value in params.items()})
    wild = values.get('**', {})
    found = []
    for node in NODE_NAMES if nodes is None else nodes:
        if node not in values or not wild or order.index(node) > order.index('**'):
            continue
        for key, (value, path) in values[node].items():
            if key in wild and wild[key][0] != value:
                found.append(
                    f'{key} {value!r} in /{node} of {path} is overridden by /** '
                    f'({wild[key][0]!r}, {wild[key][1]}): ROS applies sections in the order '
                    f'they first appear; set {key} in a /** section or with -p')
    return found


def check_known_names(paths: Iterable[PathLike]) -> None:
    """
    Raise if a params file names a parameter or node section no node knows.

    Also if a node section's value is overridden by ``/**``
    (:func:`overridden_names`): that value would never take effect.

    Raises
    ------
    ConfigError
        Naming every unknown key and the file.

    """
    paths = list(paths)
    for path in paths:
        found = unknown_names(load_params_file(path))
        if found:
            raise ConfigError(f'{path}: ' + '; '.join(found))
    found = overridden_names(paths)
    if found:
        raise ConfigError('; '.join(found))


def controller_config_from_params(params: Params,
                                  base: Optional[ControllerConfig] = None) -> ControllerConfig:
    """Return a validated ControllerConfig from controller node parameters."""
    changes = config_values(CONTROLLER_PARAMETERS, params)
    return (base or ControllerConfig()).with_changes(**changes)


@dataclass(frozen=True)
class PlantConfig:
    """
    Settings of the simulated plant.

    Attributes
    ----------
    num, den : tuple of float
        P(s) coefficients (rad/V), descending powers of s.
    sample_time : float
        Step dt (s).
    substeps : int
    initial_state : tuple of float
        Empty for zeros.
    noise_stddev : float
        Measurement noise zeta (rad), 0 for none.
    noise_seed : int
    encoder_counts_per_rev : int
        The position is quantised to 2 pi / this (rad) after the noise; 0 for none
        (:class:`~dob_servo.core.plant.MeasurementNoise`).
    duration : float
        Run length (s); 0 = no end.
    input_limit : float
        The amplifier's output limit (V): the command is clipped to it
        (:func:`~dob_servo.core.plausibility.saturate`); inf for none.
    command_plausible_limit : float
        Commands with a larger ``|u|`` (V) are rejected by the plant node;
        > 0 and >= a finite `input_limit`.

    """

    num: Tuple[float, ...] = PAPER_PLANT_NUM
    den: Tuple[float, ...] = PAPER_PLANT_DEN
    sample_time: float = PAPER_SAMPLE_TIME
    substeps: int = 1
    initial_state: Tuple[float, ...] = ()
    noise_stddev: float = 0.0
    noise_seed: int = 0
    encoder_counts_per_rev: int = 0
    duration: float = PAPER_DURATION
    input_limit: float = math.inf
    command_plausible_limit: float = 1e4

    def model(self) -> TransferFunction:
        """Return P(s)."""
        return TransferFunction(self.num, self.den, name='plant model P')

    def steps(self) -> int:
        """Return the number of steps of the run."""
        return int(round(self.duration / self.sample_time))

    def validate(self) -> 'PlantConfig':
        """
        Check the model, the sensor and the run length.

        Raises
        ------
        ConfigError
            With the offending value.

        """
        self.model()
        MeasurementNoise(self.noise_stddev, self.noise_seed, self.encoder_counts_per_rev)
        if not (self.duration >= 0.0 and math.isfinite(self.duration)):
            raise ConfigError(f'plant duration must be >= 0 and finite, got {self.duration}')
        if not self.input_limit > 0.0:
            raise ConfigError(f'plant input_limit must be > 0 V, got {self.input_limit}')
        if not self.command_plausible_limit > 0.0 or (
                math.isfinite(self.input_limit)
                and not self.command_plausible_limit >= self.input_limit):
            raise ConfigError(
                f'plant command_plausible_limit ({self.command_plausible_limit} V) must be >= '
                f'a finite input_limit ({self.input_limit} V) and > 0: a command the amplifier '
                'can apply is plausible')
        return self

    @classmethod
    def from_params(cls, params: Params) -> 'PlantConfig':
        """Build a validated config from plant node parameters (missing ones: defaults)."""
        values = config_values(PLANT_PARAMETERS, params)
        scalars = {'sample_time': float, 'substeps': int, 'noise_stddev': float,
                   'noise_seed': int, 'encoder_counts_per_rev': int, 'duration': float,
                   'input_limit': float, 'command_plausible_limit': float}
        for name, kind in scalars.items():
            if name in values:
                values[name] = kind(values[name])
        if 'initial_state' in values:
            values['initial_state'] = tuple(float(v) for v in values['initial_state'])
        return cls(**values).validate()


def profile_spec(params: Params) -> Params:
    """Return the profile settings of a reference/disturbance parameter dict."""
    return config_values(SOURCE_PARAMETERS, params)


@dataclass(frozen=True)
class ExperimentConfig:
    """
    One run: the plant, the controller, the two signal sources and the command delay.

    Attributes
    ----------
    delay_steps : int
        Constant command delay (steps) between controller and plant
        (:class:`~dob_servo.core.delay.CommandDelay`); from params files, the
        plant's ``command_delay``.
    random_delay : int
        If > 0, each command is delayed by a further 0..random_delay steps,
        drawn with `delay_seed`.
    delay_seed : int

    """

    name: str = 'custom'
    plant: PlantConfig = field(default_factory=PlantConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: Params = field(default_factory=lambda: {'profile': 'none'})
    disturbance: Params = field(default_factory=lambda: {'profile': 'none'})
    delay_steps: int = 0
    random_delay: int = 0
    delay_seed: int = 0


def experiment_from_files(paths: Iterable[PathLike], name: str = 'custom') -> ExperimentConfig:
    """
    Build an ExperimentConfig from params files (the same ones the nodes get).

    Raises
    ------
    ConfigError
        A bad file or value, or a parameter or node section no node knows.

    """
    paths = list(paths)
    check_known_names(paths)
    params = merge_params_files(paths)
    return ExperimentConfig(
        name=name,
        plant=PlantConfig.from_params(params['plant']),
        controller=controller_config_from_params(params['controller']),
        reference=profile_spec(params['reference']),
        disturbance=profile_spec(params['disturbance']),
        delay_steps=int(params['plant'].get('command_delay', 0)),
    )


def experiment_files(experiment: str, variant: str,
                     directory: Optional[PathLike] = None) -> List[Path]:
    """
    Return the params files of one paper experiment and controller variant.

    ``[paper.yaml, controllers/<variant>.yaml, experiments/<experiment>.yaml]``.
    """
    directory = Path(directory) if directory else config_dir()
    if variant not in CONTROLLER_VARIANTS:
        raise ConfigError(f'unknown controller {variant!r}; use one of {CONTROLLER_VARIANTS}')
    files = [directory / 'paper.yaml', directory / 'controllers' / f'{variant}.yaml',
             directory / 'experiments' / f'{experiment}.yaml']
    for path in files:
        if not path.is_file():
            raise ConfigError(f'{path}: no such params file (experiment {experiment!r})')
    return files


def paper_experiment(experiment: str, variant: str) -> ExperimentConfig:
    """Return the ExperimentConfig of a paper experiment for `variant` (pid or pid_dob)."""
    return experiment_from_files(experiment_files(experiment, variant),
                                 name=f'{experiment}/{variant}')
