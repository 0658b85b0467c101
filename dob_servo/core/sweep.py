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
Many offline runs at once: a grid of parameter values, and the figures of each run.

A sweep is the cartesian product of ``NAME=V1,V2,...`` or ``NAME=MIN:MAX:N``
settings (:func:`parse_setting`; NAME a controller or plant parameter of
``docs/PARAMETERS.md``, checked against the nodes' parameter tables) over an
experiment's params files. Each case is the run ``dob-servo simulate`` makes
of those files with the case's values: the same stability check (a case whose
sampled loop is unstable is refused, with its spectral radius, and not run)
and the same figures (:func:`run_figures`), plus the attenuation against the
same case with the DOB off.

The engine (:func:`run_plans`): a case whose loop is linear
(:func:`~dob_servo.core.loop_model.linear_reason`) runs as its loop model
(:mod:`dob_servo.core.loop_model`), all such cases in one time loop; a case
the supervisor might have tripped on
(:func:`~dob_servo.core.supervisor.may_trip`) and a nonlinear one (clip,
command limits, encoder, random delay) run one by one through
:func:`~dob_servo.core.simulate.simulate`, and each case says which engine
ran it and why.
"""

from dataclasses import dataclass, replace
import itertools
import math
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

from .config import check_known_names, experiment_from_params, merge_params_files
from .errors import ConfigError
from .loop_model import identify_loop, linear_reason, LoopModel, run_inputs, run_loop_models
from .param_tables import CONTROLLER_PARAMETERS, mirror_aliases, Parameter, PLANT_PARAMETERS
from .settings import ControllerConfig, ExperimentConfig, Params
from .simulate import simulate
from .stability import loop_matrix_radius, refuse_unstable, sampled_loop_spectral_radius
from .supervisor import may_trip
from .timebase import step_time

__all__ = ['FIGURES_AFTER', 'parse_setting', 'plan_run', 'plan_sweep', 'run_figures', 'run_plans',
           'simulate_case',
           'RunPlan', 'simulated_figures', 'sweep', 'sweep_cases', 'SweepSetting', 'VECTORISED',
           'PER_CASE']

#: Figures "after 4 s" start here (s): the paper's disturbance starts at 4 s.
FIGURES_AFTER = 4.0
#: Cases stepped together at most (memory: 4 outputs x steps x cases doubles).
CHUNK_CASES = 256
VECTORISED, PER_CASE = 'vectorised', 'per-case'
#: Names that change the time grid of a run, which the cases of a sweep share.
_GRID_NAMES = ('sample_time', 'duration')
_DELAY_NAME = 'command_delay'
#: The controller settings that only the DOB uses.
_DOB_FIELDS = ('dob_tau', 'dob_order', 'dob_relative_degree', 'dob_method', 'nominal_num',
               'nominal_den', 'dob_input', 'dob_prediction_steps')

Progress = Callable[[int, int], None]


def run_figures(t: NDArray[np.float64], y: NDArray[np.float64], u: NDArray[np.float64],
                error: NDArray[np.float64]) -> Dict[str, Any]:
    """
    Return the figures of runs as ``dob-servo simulate`` prints them.

    Parameters
    ----------
    t : ndarray, shape (steps,)
        Time (s).
    y, u, error : ndarray, shape (steps,) or (steps, runs)
        Measured position (rad), command (V), r - y (rad).

    Returns
    -------
    dict
        ``peak_y`` (rad), ``amplitude_y_after_4s`` (half the peak-to-peak of y
        from 4 s on, rad; NaN for a shorter run), ``rms_error_after_4s`` (rad),
        ``peak_abs_u`` and ``rms_u`` (V, over the whole run); floats, or arrays
        of shape (runs,).

    """
    after = t >= FIGURES_AFTER
    window = y[after]
    amplitude = ((window.max(axis=0) - window.min(axis=0)) / 2.0 if window.shape[0]
                 else np.full(y.shape[1:], math.nan))
    figures = {
        'peak_y': np.max(y, axis=0),
        'amplitude_y_after_4s': amplitude,
        'rms_error_after_4s': np.sqrt(np.mean(error[after] ** 2, axis=0)),
        'peak_abs_u': np.max(np.abs(u), axis=0),
        'rms_u': np.sqrt(np.mean(u ** 2, axis=0)),
    }
    if y.ndim == 1:
        return {name: float(value) for name, value in figures.items()}
    return figures


@dataclass(frozen=True)
class SweepSetting:
    """
    One ``--set``: a parameter and its values.

    Attributes
    ----------
    name : str
        The parameter (``dob.tau``, ``kp``, ``input_limit``, ``command_delay``...).
    node : str
        ``controller`` or ``plant``.
    values : tuple
        The values, typed as the parameter.

    """

    name: str
    node: str
    values: Tuple[Any, ...]


def _sweepable() -> Dict[str, Tuple[str, Parameter]]:
    found: Dict[str, Tuple[str, Parameter]] = {}
    for node, table in (('controller', CONTROLLER_PARAMETERS), ('plant', PLANT_PARAMETERS)):
        for entry in table:
            scalar = not entry.type_name.endswith('[]')
            if scalar and entry.name not in _GRID_NAMES and (entry.field
                                                             or entry.name == _DELAY_NAME):
                found[entry.name] = (node, entry)
    return found


def _number(text: str) -> Any:
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    lowered = text.lower()
    return {'true': True, 'false': False}.get(lowered, text)


def _typed(entry: Parameter, value: Any) -> Any:
    """Return `value` as `entry`'s type, or raise ConfigError naming it."""
    kind = entry.type_name
    if kind == 'float' and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
    elif kind == 'int' and isinstance(value, float) and value.is_integer():
        value = int(value)
    error = entry.type_error(value)
    if error:
        raise ConfigError(error)
    if isinstance(value, float) and math.isnan(value):
        raise ConfigError(f'{entry.name} = nan is not a number')
    if isinstance(value, float) and math.isinf(value) and not (
            isinstance(entry.default, float) and math.isinf(entry.default)):
        raise ConfigError(f'{entry.name} = {value} is not finite (only a limit whose default '
                          'is infinite, i.e. none, takes an infinite value)')
    if entry.choices and value not in entry.choices:
        raise ConfigError(f"{entry.name} must be one of {', '.join(entry.choices)}, "
                          f'got {value!r}')
    if ((entry.minimum is not None and value < entry.minimum)
            or (entry.maximum is not None and value > entry.maximum)):
        raise ConfigError(f'{entry.name} = {value!r} is outside its range {entry.range_text()}')
    return value


def parse_setting(text: str) -> SweepSetting:
    """
    Parse ``NAME=V1,V2,...`` or ``NAME=MIN:MAX:N`` (N values, evenly spaced).

    Raises
    ------
    ConfigError
        An unknown or unsweepable name, or a value of the wrong type or out of
        the parameter's range (one line, naming it).

    """
    name, sep, spec = text.partition('=')
    name, spec = name.strip(), spec.strip()
    if not sep or not name or not spec:
        raise ConfigError(f'--set {text!r}: write NAME=V1,V2,... or NAME=MIN:MAX:N')
    sweepable = _sweepable()
    if name not in sweepable:
        why = ('changes the time grid the cases share; set it in a --params-file'
               if name in _GRID_NAMES else 'is not a scalar controller or plant parameter '
               'the offline run uses (docs/PARAMETERS.md)')
        raise ConfigError(f'--set {name}: {why}')
    node, entry = sweepable[name]
    parts = spec.split(':')
    if len(parts) == 3:
        try:
            low, high, count = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ConfigError(f'--set {name}={spec}: MIN:MAX:N needs two numbers and a '
                              'whole count') from None
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ConfigError(f'--set {name}={spec}: MIN and MAX must be finite numbers')
        if count < 1 or low > high or (count == 1 and low != high):
            raise ConfigError(f'--set {name}={spec}: MIN:MAX:N needs MIN <= MAX and N >= 1 '
                              '(N = 1 only with MIN = MAX)')
        raw: List[Any] = [float(v) for v in np.linspace(low, high, count)]
    elif len(parts) == 1:
        raw = [_number(v.strip()) for v in spec.split(',')]
    else:
        raise ConfigError(f'--set {name}={spec}: write V1,V2,... or MIN:MAX:N')
    try:
        values = tuple(_typed(entry, value) for value in raw)
    except ConfigError as error:
        raise ConfigError(f'--set {name}={spec}: {error}') from None
    return SweepSetting(name, node, values)


def sweep_cases(settings: Sequence[SweepSetting]) -> List[Dict[str, Any]]:
    """Return the cartesian product of the settings, one ``{name: value}`` per case."""
    names = [s.name for s in settings]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(f"--set names a parameter twice: {', '.join(repeated)}")
    return [dict(zip(names, values)) for values in
            itertools.product(*(s.values for s in settings))]


@dataclass(frozen=True)
class RunPlan:
    """
    One run and how it is stepped.

    Attributes
    ----------
    experiment : ExperimentConfig
    model : LoopModel or None
        Its loop model; None if the loop is not linear.
    reason : str
        Why it runs per case ('' for the loop model).

    """

    experiment: ExperimentConfig
    model: Optional[LoopModel]
    reason: str

    def stability(self) -> Tuple[float, str]:
        """
        Return the spectral radius ``dob-servo simulate`` checks and its refusal ('' if none).

        The radius is the largest over the run's delays (a random delay: each
        of its values). With one sub-step the loop model's Phi is the stability
        check's matrix (:func:`~dob_servo.core.stability.sampled_loop_matrix`
        with the plant's model), so its radius is that check's; otherwise the
        check is run. The refusal is ``dob-servo simulate``'s message.
        """
        e = self.experiment
        plant = e.plant.model()
        if self.model is not None and e.plant.substeps == 1:
            n = self.model.states
            radii = [(e.delay_steps, loop_matrix_radius(self.model.matrix[:n, :n]))]
        else:
            radii = [(steps, sampled_loop_spectral_radius(e.controller, steps, plant))
                     for steps in range(e.delay_steps, e.delay_steps + e.random_delay + 1)]
        refusal = ''
        for steps, radius in radii:
            try:
                refuse_unstable(radius, e.controller, steps, plant)
            except ConfigError as error:
                refusal = refusal or str(error)
        return max(radius for _, radius in radii), refusal


def plan_run(experiment: ExperimentConfig) -> RunPlan:
    """Return the plan of `experiment`: its loop model if linear, else why not."""
    reason = linear_reason(experiment)
    if reason:
        return RunPlan(experiment, None, f'nonlinear: {reason}')
    return RunPlan(experiment, identify_loop(experiment), '')


def simulated_figures(experiment: ExperimentConfig) -> Dict[str, Any]:
    """
    Run `experiment` through :func:`~dob_servo.core.simulate.simulate`; return its figures.

    The figures of ``dob-servo simulate``: :func:`run_figures`, ``supervisor_fault``
    (the largest latched code) and ``supervisor_trip_t`` (s of the first trip, or None).
    """
    result = simulate(experiment)
    tripped = np.flatnonzero(result.supervisor_fault)
    figures = run_figures(result.t, result.y, result.u, result.error)
    figures.update(supervisor_fault=int(np.max(result.supervisor_fault, initial=0)),
                   supervisor_trip_t=float(result.t[tripped[0]]) if tripped.size else None)
    return figures


def simulate_case(experiment: ExperimentConfig, exact: bool = False
                  ) -> Tuple[Dict[str, Any], float]:
    """
    Run one case as ``dob-servo simulate`` does; return its figures and spectral radius.

    A linear case runs as its sampled loop model (:func:`run_plans`, equal to
    the step objects to 1e-9), any other, or every one with `exact`, through
    the step objects (:func:`simulated_figures`, the nodes' lockstep path bit
    for bit). The figures are :func:`run_plans`' (``engine``, ``engine_reason``
    included); the radius is the largest over the case's delays.

    Raises
    ------
    ConfigError
        The sampled loop is unstable at one of its delays (the controller's message).

    """
    plan = plan_run(experiment)
    radius, refusal = plan.stability()
    if refusal:
        raise ConfigError(refusal)
    if exact:
        return dict(simulated_figures(experiment), engine=PER_CASE,
                    engine_reason='exact: the step objects'), radius
    return run_plans([plan])[0], radius


def _group_key(experiment: ExperimentConfig) -> Tuple[Any, ...]:
    plant = experiment.plant
    return (plant.steps(), plant.sample_time, plant.noise_stddev, plant.noise_seed)


def run_plans(plans: Sequence[RunPlan], progress: Optional[Progress] = None
              ) -> List[Dict[str, Any]]:
    """
    Run every plan; return the figures of each, with ``engine`` and ``engine_reason``.

    Parameters
    ----------
    plans : sequence of RunPlan
        Runs of one experiment's signals (the reference and disturbance of the
        first plan of each group of equal time grid and noise are used).
    progress : callable, optional
        ``progress(done, total)`` in simulated steps.

    Returns
    -------
    list of dict
        :func:`run_figures`, ``supervisor_fault``, ``supervisor_trip_t`` (s or
        None), ``engine`` (``vectorised`` or ``per-case``) and ``engine_reason``.

    """
    total = sum(p.experiment.plant.steps() for p in plans)
    done = 0
    results: List[Optional[Dict[str, Any]]] = [None] * len(plans)
    groups: Dict[Tuple[Any, ...], List[int]] = {}
    for index, plan in enumerate(plans):
        if plan.model is not None:
            groups.setdefault(_group_key(plan.experiment), []).append(index)
    retry: List[Tuple[int, str]] = []
    for indices in groups.values():
        first = plans[indices[0]].experiment
        inputs = run_inputs(first)
        t = np.array([step_time(k, first.plant.sample_time) for k in range(inputs.shape[0])])
        for start in range(0, len(indices), CHUNK_CASES):
            chunk = indices[start:start + CHUNK_CASES]
            base = done

            def report(k: int, base: int = base, width: int = len(chunk)) -> None:
                if progress is not None:
                    progress(base + k * width, total)

            models = [plans[i].model for i in chunk]
            out = run_loop_models([m for m in models if m is not None], inputs, report)
            done += inputs.shape[0] * len(chunk)
            if progress is not None:
                progress(done, total)
            figures = run_figures(t, out['y'], out['u'], out['error'])
            trips = _screen([plans[i].experiment for i in chunk], out['delta'], out['u'])
            for column, index in enumerate(chunk):
                if trips[column]:
                    retry.append((index, 'the supervisor might trip (screen of the loop model)'))
                    continue
                entry: Dict[str, Any] = {name: float(values[column])
                                         for name, values in figures.items()}
                entry.update(supervisor_fault=0, supervisor_trip_t=None, engine=VECTORISED,
                             engine_reason='')
                results[index] = entry
    retry += [(i, p.reason) for i, p in enumerate(plans) if p.model is None]
    for index, reason in sorted(retry):
        results[index] = dict(simulated_figures(plans[index].experiment), engine=PER_CASE,
                              engine_reason=reason)
        done += plans[index].experiment.plant.steps()
        if progress is not None:
            progress(done, total)
    return [r for r in results if r is not None]


def _screen(experiments: Sequence[ExperimentConfig], delta: NDArray[np.float64],
            u: NDArray[np.float64]) -> NDArray[np.bool_]:
    trips = np.zeros(len(experiments), dtype=bool)
    by_limits: Dict[Any, List[int]] = {}
    for column, experiment in enumerate(experiments):
        by_limits.setdefault(experiment.controller.supervisor_limits(), []).append(column)
    for limits, columns in by_limits.items():
        enabled = np.array([experiments[c].controller.dob_enabled for c in columns])
        trips[columns] = may_trip(limits, delta[:, columns], u[:, columns], enabled)
    return trips


def _case_experiment(params: Mapping[str, Params], settings: Sequence[SweepSetting],
                     case: Mapping[str, Any], delay: Optional[int], name: str
                     ) -> ExperimentConfig:
    changed = {node: dict(values) for node, values in params.items()}
    nodes = {s.name: s.node for s in settings}
    for key, value in case.items():
        node = nodes[key]
        # A swept name moves its control_toolbox alias with it (the files set both alike).
        changed[node].update(mirror_aliases({key: value}) if node == 'controller'
                             else {key: value})
    experiment = experiment_from_params(changed, name)
    if delay is not None:
        experiment = replace(experiment, delay_steps=delay)
    return experiment


def _dob_off(controller: ControllerConfig, files_controller: ControllerConfig
             ) -> ControllerConfig:
    """
    Return `controller` with the DOB off, its DOB settings those of the params files.

    With the DOB off its settings change neither y nor u (the estimate is not
    compensated, and the supervisor then acts on non-finite values only), so
    the cases of a tau x order grid share one DOB-off run. A case whose other
    settings do not go with the files' DOB keeps its own.
    """
    try:
        return controller.with_changes(dob_enabled=False, **{
            name: getattr(files_controller, name) for name in _DOB_FIELDS})
    except ConfigError:
        return controller.with_changes(dob_enabled=False)


def plan_sweep(files: Sequence[Any], settings: Sequence[SweepSetting],
               delay: Optional[int] = None, name: str = 'sweep'
               ) -> Tuple[List[Dict[str, Any]], List[RunPlan]]:
    """
    Return the cases of the grid and the runs they need, checked but not run.

    Parameters
    ----------
    files, settings, delay, name
        As :func:`sweep`.

    Returns
    -------
    entries : list of dict
        Per case its ``params``, ``stable``, ``spectral_radius`` and
        ``refused``; a stable case also ``run`` and ``baseline``, the indices
        of its run and of its DOB-off run in `plans` (-1: none stable).
    plans : list of RunPlan
        Every run, the DOB-off ones included (one per distinct DOB-off loop).

    Raises
    ------
    ConfigError
        A bad params file, or a --set that conflicts with `delay`.

    """
    if delay is not None and any(s.name == _DELAY_NAME for s in settings):
        raise ConfigError(f'--delay and --set {_DELAY_NAME} both set the command delay')
    check_known_names(files)
    params = merge_params_files(files)
    files_controller = experiment_from_params(params, name).controller  # a bad file fails here
    entries: List[Dict[str, Any]] = []
    plans: List[RunPlan] = []
    baselines: Dict[Tuple[Any, ...], int] = {}
    for number, case in enumerate(sweep_cases(settings)):
        entry: Dict[str, Any] = {'params': dict(case)}
        entries.append(entry)
        try:
            experiment = _case_experiment(params, settings, case, delay, f'{name} case {number}')
            plan = plan_run(experiment)
        except ConfigError as error:
            entry.update(stable=False, spectral_radius=None, refused=str(error))
            continue
        radius, refusal = plan.stability()
        entry.update(stable=not refusal, spectral_radius=radius, refused=refusal or None)
        if refusal:
            continue
        entry['run'] = len(plans)
        plans.append(plan)
        off = replace(experiment, controller=_dob_off(experiment.controller, files_controller))
        key = (off.controller, off.plant, off.delay_steps, off.random_delay)
        if key not in baselines:
            off_plan = plan_run(off)
            baselines[key] = -1 if off_plan.stability()[1] else len(plans)
            if baselines[key] >= 0:
                plans.append(off_plan)
        entry['baseline'] = baselines[key]
    return entries, plans


def sweep(files: Sequence[Any], settings: Sequence[SweepSetting], delay: Optional[int] = None,
          name: str = 'sweep', progress: Optional[Progress] = None) -> Dict[str, Any]:
    """
    Run the grid of `settings` over the params `files`; return the sweep's JSON object.

    Parameters
    ----------
    files : sequence of path
        The params files of the runs, in order (experiment, controller, the user's).
    settings : sequence of SweepSetting
        The grid (cartesian product).
    delay : int, optional
        Constant command delay of every case (steps); the files' ``command_delay`` if None.
    name : str
        The experiment's name, for messages.
    progress : callable, optional
        ``progress(done, total)`` in simulated steps.

    Returns
    -------
    dict
        ``cases``: per case its ``params``, ``stable``, ``spectral_radius``
        (None if refused before a radius), ``refused`` (the refusal or None),
        the figures of :func:`run_figures`, ``attenuation`` (amplitude of y
        after 4 s with the DOB off over with it on; None without a stable run
        of both), the supervisor's fault and the engine; ``runs`` (simulated
        runs, the DOB-off ones included), ``sim_seconds`` (their simulated
        time, s). The caller adds ``wall_seconds``.

    Raises
    ------
    ConfigError
        A bad params file, or a --set that conflicts with ``delay``.

    """
    entries, plans = plan_sweep(files, settings, delay, name)
    results = run_plans(plans, progress)
    for entry in entries:
        run = entry.pop('run', None)
        baseline = entry.pop('baseline', -1)
        if run is None:
            continue
        entry.update(results[run])
        amplitude = results[run]['amplitude_y_after_4s']
        entry['attenuation'] = (results[baseline]['amplitude_y_after_4s'] / amplitude
                                if baseline >= 0 and amplitude > 0.0 else None)
    return {'experiment': name, 'files': [str(f) for f in files],
            'set': {s.name: list(s.values) for s in settings},
            'delay_steps': delay, 'cases': entries, 'runs': len(plans),
            'runs_vectorised': sum(r['engine'] == VECTORISED for r in results),
            'sim_seconds': sum(p.experiment.plant.steps() * p.experiment.plant.sample_time
                               for p in plans)}
