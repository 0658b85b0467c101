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

from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import yaml

from .errors import ConfigError
from .paper import PAPER_CONTROLLERS, PAPER_EXPERIMENTS
from .param_tables import (config_values, CONTROLLER_PARAMETERS, NODE_PARAMETERS,
                           SOURCE_PARAMETERS, unknown_parameters)
from .settings import ControllerConfig, ExperimentConfig, Params, PlantConfig

# ExperimentConfig and PlantConfig live in the data-only settings module; named here too
# because a run's settings are read from params files here.
__all__ = ['check_known_names', 'config_dir', 'controller_config_from_params',
           'CONTROLLER_VARIANTS', 'experiment_files', 'experiment_from_files',
           'experiment_from_params', 'ExperimentConfig',
           'EXPERIMENTS', 'load_params_file', 'merge_params_files', 'NODE_NAMES',
           'overridden_names', 'paper_experiment', 'PlantConfig', 'profile_spec', 'unknown_names']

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


def profile_spec(params: Params) -> Params:
    """Return the profile settings of a reference/disturbance parameter dict."""
    return config_values(SOURCE_PARAMETERS, params)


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
    return experiment_from_params(merge_params_files(paths), name)


def experiment_from_params(params: Mapping[str, Params], name: str = 'custom') -> ExperimentConfig:
    """
    Build an ExperimentConfig from ``{node: params}`` as :func:`merge_params_files` returns it.

    Raises
    ------
    ConfigError
        A bad value.

    """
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
