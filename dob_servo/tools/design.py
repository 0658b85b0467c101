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
``dob-servo design``: a DOB design from a grid of Q filters, on the sampled loop with delay.

Reads ``config/paper.yaml`` and the ``--params-file`` files after it (the
nodes' loader, :mod:`dob_servo.core.config`): the PID, Pn, sample time and the
plant model P. Evaluates every candidate of ``--tau`` x ``--orders`` x
``--inputs`` on the sampled loop with command delay 0..``--delay-max``
(:mod:`dob_servo.core.design`, which documents the figures and the rule of
``recommended``), prints a table and the recommendation, and writes the JSON
(``--json``), a params file the controller loads as it is (``--params-out``)
and figures (``--plots``, :mod:`dob_servo.tools.design_plots`). Bad input is one
line on stderr and exit code 2; no candidate to recommend is exit code 1.
"""

import argparse
import json
import math
import os
import sys
from typing import Any, Dict, List, NoReturn, Optional, Sequence, Tuple
import warnings

from dob_servo.core.config import (check_known_names, config_dir,
                                   controller_config_from_params, load_params_file,
                                   merge_params_files, PlantConfig)
from dob_servo.core.design import Candidate, CandidateResult, DEFAULT_MIN_PHASE_MARGIN
from dob_servo.core.design import design, DesignResult, frequency_key
from dob_servo.core.errors import ConfigError, DobServoError
from dob_servo.core.param_tables import CONTROLLER_PARAMETERS
from dob_servo.core.settings import ControllerConfig
from dob_servo.tools.output import refuse_existing, write_new
import numpy as np
from scipy.linalg import LinAlgWarning

__all__ = ['candidates_from', 'main', 'params_text', 'parse_orders', 'parse_tau']

PROG = 'dob-servo design'
DEFAULT_TAU = '0.0002:0.005:9'
DEFAULT_ORDERS = '2/2,3/2,3/3,4/2'
DOB_INPUTS = ('commanded', 'applied')
#: The figures of ``--plots`` (``tools.design_plots``).
PLOT_NAMES = ('design_tradeoff.png', 'design_bode.png')


def _limits(name: str) -> Tuple[float, float]:
    spec = next(p for p in CONTROLLER_PARAMETERS if p.name == name)
    return spec.minimum, spec.maximum


def parse_tau(text: str) -> List[float]:
    """
    Return the tau grid of ``MIN:MAX:N``: N values log-spaced from MIN to MAX (s).

    Raises
    ------
    ConfigError
        For a malformed text or values outside ``dob.tau``'s range.

    """
    parts = text.split(':')
    try:
        if len(parts) != 3:
            raise ValueError
        low, high, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError:
        raise ConfigError(f'--tau must be MIN:MAX:N (seconds, seconds, a count), got '
                          f'{text!r}') from None
    lo_limit, hi_limit = _limits('dob.tau')
    if not (lo_limit <= low <= high <= hi_limit) or count < 1 or (count == 1 and low != high):
        raise ConfigError(f'--tau {text!r}: need {lo_limit:g} <= MIN <= MAX <= {hi_limit:g} s '
                          'and N >= 1 (N = 1 only with MIN = MAX)')
    if count == 1:
        return [low]
    values = [float(v) for v in np.logspace(math.log10(low), math.log10(high), count)]
    values[0], values[-1] = low, high
    return values


def parse_orders(text: str) -> List[Tuple[int, int]]:
    """
    Return the (N, r) pairs of ``N/r,N/r,...``.

    Raises
    ------
    ConfigError
        For a malformed pair or an order outside ``dob.order``'s range, or r
        outside 1..N.

    """
    pairs = []
    _, max_order = _limits('dob.order')
    for item in text.split(','):
        try:
            order_text, degree_text = item.strip().split('/')
            order, degree = int(order_text), int(degree_text)
        except ValueError:
            raise ConfigError(f'--orders: {item.strip()!r} is not N/r (e.g. 2/2,3/2)') from None
        if not 1 <= degree <= order <= max_order:
            raise ConfigError(f'--orders: unknown order {item.strip()!r}: need 1 <= r <= N <= '
                              f'{max_order:g}')
        pairs.append((order, degree))
    return pairs


def candidates_from(taus: Sequence[float], orders: Sequence[Tuple[int, int]],
                    inputs: Sequence[str]) -> List[Candidate]:
    """Return the grid tau x (N, r) x input, in that nesting."""
    return [Candidate(tau, order, degree, dob_input) for tau in taus
            for order, degree in orders for dob_input in inputs]


def params_text(result: DesignResult, base: ControllerConfig, source: str) -> str:
    """
    Return a params file of the recommended design for ``controller --ros-args --params-file``.

    It sets every controller value the design's numbers depend on (PID, Pn,
    the Q filter and structure) and the check the controller then runs
    (``dob.design_delay`` = D, ``dob.check_gain_margin`` = M), and the
    ``sample_time`` in ``/**``.
    """
    best = result.recommended
    assert best is not None, 'params_text needs a recommendation'
    c = best.candidate
    config = c.config(base)
    frequency = frequency_key(result.frequencies_hz[0])
    attenuation = best.worst_attenuation(frequency)
    lines = [
        f'# DOB design by {PROG} from {source}:',
        f'# tau {c.tau:.6g} s, N/r {c.order}/{c.relative_degree}, input {c.dob_input}; sampled '
        f'loop stable for Pn, Pn x {result.margin:g}, Pn / {result.margin:g}',
        f'# and the plant model at command delays 0..{result.delay_max}; worst-case attenuation '
        f'{attenuation:.4g}x at {frequency} Hz, noise gain {best.noise_gain:.4g} V/rad.',
        '/**/controller:', '  ros__parameters:',
    ]
    values: Dict[str, Any] = {
        'kp': config.kp, 'ki': config.ki, 'kd': config.kd,
        'derivative_filter_time': config.derivative_filter_time,
        'derivative_on': config.derivative_on,
        'nominal.num': list(config.nominal_num), 'nominal.den': list(config.nominal_den),
        'dob.enabled': True, 'dob.tau': config.dob_tau, 'dob.order': config.dob_order,
        'dob.relative_degree': config.dob_relative_degree, 'dob.method': config.dob_method,
        'dob.input': config.dob_input, 'dob.prediction_steps': config.dob_prediction_steps,
        'dob.design_delay': result.delay_max, 'dob.check_gain_margin': result.margin,
    }
    lines += [f'    {name}: {json.dumps(value)}' for name, value in values.items()]
    lines += ['/**:', '  ros__parameters:', f'    sample_time: {json.dumps(config.sample_time)}']
    return '\n'.join(lines) + '\n'


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        print(f'{self.prog}: error: {message}', file=sys.stderr)
        raise SystemExit(2)


def _parser() -> _Parser:
    parser = _Parser(
        prog=PROG, description='Evaluate a grid of DOB Q filters on the sampled loop with '
        'command delay and recommend one the controller accepts.')
    parser.add_argument('--params-file', action='append', default=[], metavar='F',
                        help='params file applied after config/paper.yaml (repeatable): '
                        'PID, nominal model Pn, sample_time, plant model P')
    parser.add_argument('--tau', default=DEFAULT_TAU, metavar='MIN:MAX:N',
                        help=f'Q time constants: N log-spaced values (s) (default {DEFAULT_TAU})')
    parser.add_argument('--orders', default=DEFAULT_ORDERS, metavar='N/r,...',
                        help=f'Q filter orders N and relative degrees r (default '
                        f'{DEFAULT_ORDERS})')
    parser.add_argument('--inputs', default=','.join(DOB_INPUTS), metavar='STRUCTURES',
                        help='DOB structures, commanded and/or applied (default both)')
    parser.add_argument('--delay-max', type=int, default=2, metavar='D',
                        help='command delays 0..D steps every design must hold (default 2)')
    parser.add_argument('--margin', type=float, metavar='M',
                        help='model gain error: stable for Pn x M and Pn / M too (default: '
                        "the params files' dob.check_gain_margin, 1.25)")
    parser.add_argument('--freq', type=float, nargs='+', default=[1.0], metavar='HZ',
                        help='disturbance frequencies of the attenuation (Hz); the first ranks '
                        '(default 1)')
    parser.add_argument('--max-noise-gain', type=float, metavar='V/RAD',
                        help='bound of the noise gain (H2, measurement to u) of the '
                        "recommended design (default: the params files' design's; inf: none)")
    parser.add_argument('--min-phase-margin', type=float, default=DEFAULT_MIN_PHASE_MARGIN,
                        metavar='DEG', help='smallest phase margin of the recommended design '
                        'with the plant model at every delay (default '
                        f'{DEFAULT_MIN_PHASE_MARGIN:g})')
    parser.add_argument('--json', metavar='FILE', help='write every candidate as JSON')
    parser.add_argument('--plots', metavar='DIR', help='write the PNG figures into DIR')
    parser.add_argument('--params-out', metavar='FILE',
                        help='write the recommended design as a params file for the controller')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace existing --json / --params-out files and figures')
    return parser


def _load(paths: Sequence[str]) -> Tuple[ControllerConfig, PlantConfig, Dict[str, Any]]:
    files = [str(config_dir() / 'paper.yaml')] + list(paths)
    check_known_names(files)
    params = merge_params_files(files)
    return (controller_config_from_params(params['controller']),
            PlantConfig.from_params(params['plant']), params['controller'])


def _plant_note(paths: Sequence[str]) -> str:
    """Return a note if no params file sets the plant model ('' if one does)."""
    for path in paths:
        sections = load_params_file(path)
        if any(name in sections.get(node, {}) for node in ('plant', '**')
               for name in ('model.num', 'model.den')):
            return ''
    return (f'{PROG}: note: plant_spectral_radius, attenuation and margins use '
            "config/paper.yaml's plant model (the paper's P); set /plant model.num and "
            'model.den in a params file for your axis')


def _json(result: DesignResult, base: ControllerConfig, plant: PlantConfig,
          files: Sequence[str]) -> Dict[str, Any]:
    return {
        'candidates': [r.as_dict() for r in result.candidates],
        'recommended': result.recommended.as_dict() if result.recommended else None,
        'reason': result.reason, 'delay_max': result.delay_max, 'margin': result.margin,
        'min_phase_margin_deg': result.min_phase_margin,
        'frequencies_hz': result.frequencies_hz,
        'noise_bound': result.noise_bound if math.isfinite(result.noise_bound) else None,
        'sample_time': base.sample_time, 'params_files': list(files),
        'nominal': {'num': list(base.nominal_num), 'den': list(base.nominal_den)},
        'plant': {'num': list(plant.num), 'den': list(plant.den)},
        'pid': {'kp': base.kp, 'ki': base.ki, 'kd': base.kd},
        'pid_disturbance_gain': result.pid_attenuation_reference,
    }


def _number(value: Optional[float], spec: str = '.4g') -> str:
    return '-' if value is None or not math.isfinite(value) else format(value, spec)


def _print_table(result: DesignResult) -> None:
    frequency = frequency_key(result.frequencies_hz[0])
    header = ('tau (ms)', 'N/r', 'input', 'max rho Pn set', 'max rho P', 'stable',
              f'att @{frequency} Hz by delay', 'noise', 'GM', 'PM')
    print('{:>9} {:>5} {:9} {:>14} {:>9} {:6} {:>28} {:>9} {:>6} {:>6}'.format(*header))
    for r in result.candidates:
        c = r.candidate
        worst = max(max(values) for values in r.spectral_radius.values())
        att = ' '.join(_number(v, '.3g') for v in r.attenuation[frequency])
        print(f'{c.tau * 1e3:9.4g} {c.order:>2}/{c.relative_degree:<1} {c.dob_input:9} '
              f'{worst:14.5f} {max(r.plant_spectral_radius):9.5f} {str(r.stable):6} '
              f"{att:>28} {_number(r.noise_gain, '.3g'):>9} "
              f"{_number(r.margins['gain_margin'][0], '.3g'):>6} "
              f"{_number(r.margins['phase_margin_deg'][0], '.3g'):>6}")


def _describe(best: CandidateResult, result: DesignResult) -> str:
    c = best.candidate
    rho = max(max(values) for values in best.spectral_radius.values())
    return (f'{PROG}: recommended: dob.tau {c.tau:.6g} s, dob.order {c.order}, '
            f'dob.relative_degree {c.relative_degree}, dob.input {c.dob_input} '
            f'(largest spectral radius {rho:.5f} over Pn, Pn x {result.margin:g}, '
            f'Pn / {result.margin:g} and delays 0..{result.delay_max}; '
            f'||Delta Q||_inf {best.delta_q_hinf:.3g}, eq. (12) '
            f"{'met' if best.small_gain else 'not met (sufficient only)'})")


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``dob-servo design``; return the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 with a recommendation, 1 without one, 2 for bad arguments or settings.

    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as stop:
        return int(stop.code or 0)
    try:
        base, plant, controller_params = _load(args.params_file)
        note = _plant_note(args.params_file)
        inputs = [name.strip() for name in args.inputs.split(',')]
        unknown = [name for name in inputs if name not in DOB_INPUTS]
        if unknown:
            raise ConfigError(f'--inputs: unknown DOB structure(s) {unknown}; use '
                              f"{', '.join(DOB_INPUTS)}")
        margin = (args.margin if args.margin is not None
                  else float(controller_params.get('dob.check_gain_margin', 1.25)))
        candidates = candidates_from(parse_tau(args.tau), parse_orders(args.orders), inputs)
        figures = ([os.path.join(args.plots, name) for name in PLOT_NAMES]
                   if args.plots else [])
        for path in [args.json, args.params_out] + figures:
            if path:
                refuse_existing(path, args.overwrite)
        with warnings.catch_warnings():
            # The controller's own Tustin discretisation of Q Pn^-1 warns for N >= 4 at
            # small tau; the design reports what that controller would run.
            warnings.simplefilter('ignore', LinAlgWarning)
            result = design(base, plant.model(), candidates, args.delay_max, margin,
                            args.freq, args.max_noise_gain, args.min_phase_margin)
        if args.json:
            text = json.dumps(_json(result, base, plant, args.params_file), indent=2)
            write_new(args.json, text + '\n', args.overwrite)
        if args.params_out and result.recommended is not None:
            source = ', '.join(['config/paper.yaml'] + args.params_file)
            write_new(args.params_out, params_text(result, base, source), args.overwrite)
        if args.plots:
            from dob_servo.tools.design_plots import write_plots
            write_plots(result, base, plant.model(), args.plots, args.overwrite)
    except (DobServoError, OSError) as error:
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 2
    if note:
        print(note, file=sys.stderr)
    _print_table(result)
    if result.recommended is None:
        unwritten = f' ({args.params_out} not written)' if args.params_out else ''
        print(f'{PROG}: {result.reason}{unwritten}', file=sys.stderr)
        return 1
    print(_describe(result.recommended, result))
    print(f'  why: {result.reason}')
    return 0
