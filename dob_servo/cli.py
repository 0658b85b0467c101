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
``dob-servo``: the package's command line, no ROS graph needed.

Sub-commands::

    dob-servo simulate [EXPERIMENT ...] [--controller pid|pid_dob|both] [--params-file F ...]
                       [--delay N] [--random-delay MAX --seed S]
                       [--dob-input commanded|applied] [--dob-prediction STEPS] [--exact]
                       [--json FILE]
    dob-servo sweep EXPERIMENT [--set NAME=V1,V2,...|NAME=MIN:MAX:N ...] [--params-file F ...]
                       [--delay N] [--json FILE] [--overwrite]
    dob-servo identify BAG [--joint NAME] [--command-topic TOPIC] [--order 2|3]
                       [--start S] [--end S] [--json FILE] [--params-out FILE]
    dob-servo design [--params-file F ...] [--tau MIN:MAX:N] [--orders N/r,...]
                     [--inputs commanded,applied] [--delay-max D] [--margin M]
                     [--freq HZ ...] [--max-noise-gain V/RAD] [--json FILE]
                     [--plots DIR] [--params-out FILE]
    dob-servo bag info BAG
    dob-servo bag recover BAG [-o DIR | --in-place] [--overwrite]   (writes BAG.recovered/)
    dob-servo params [--markdown] [NODE ...]
    dob-servo report ...          (same as the ``report`` executable)
"""

import argparse
import dataclasses
import json
import sys

from .core.config import CONTROLLER_VARIANTS, experiment_files, EXPERIMENTS
from .core.config import experiment_from_files, load_params_file
from .core.errors import DobServoError
from .core.param_tables import NODE_PARAMETERS, parameter_help, parameters_markdown
from .core.supervisor import FAULT_NAMES
from .core.sweep import simulate_case

__all__ = ['main', 'params_main', 'simulate_main']


def _files_setting_dob_enabled(paths):
    """Return (path, value) for each params file whose /controller or /** sets dob.enabled."""
    found = []
    for path in paths:
        sections = load_params_file(path)
        for section in ('controller', '**'):
            if 'dob.enabled' in sections.get(section, {}):
                found.append((path, sections[section]['dob.enabled']))
    return found


def simulate_main(argv=None):
    """Run paper experiments offline and print their figures; return the exit code."""
    parser = argparse.ArgumentParser(
        prog='dob-servo simulate',
        description='Run the paper experiments with the offline simulator (no ROS).')
    parser.add_argument('experiments', nargs='*', default=list(EXPERIMENTS),
                        help='experiments to run (default: all of %s)' % ', '.join(EXPERIMENTS))
    parser.add_argument('--controller', default='both',
                        choices=list(CONTROLLER_VARIANTS) + ['both'])
    parser.add_argument('--params-file', action='append', default=[],
                        help='extra ROS 2 params file applied after the experiment files')
    parser.add_argument('--delay', type=int, metavar='N',
                        help="constant command delay (steps; default: the plant's "
                             'command_delay of the params files, 0)')
    parser.add_argument('--random-delay', type=int, default=0, metavar='MAX',
                        help='further random command delay of 0..MAX steps per command')
    parser.add_argument('--seed', type=int, default=0, help='seed of the random delay')
    parser.add_argument('--dob-input', choices=('commanded', 'applied'),
                        help="DOB structure (default: the params files', commanded)")
    parser.add_argument('--dob-prediction', type=float, metavar='STEPS',
                        help='prediction horizon of the applied-input DOB (steps)')
    parser.add_argument('--exact', action='store_true',
                        help="step the nodes' own objects (the lockstep run bit for bit) even "
                             'where the loop is linear (default: the loop model there, equal '
                             'to 1e-9 and about 6x faster)')
    parser.add_argument('--json', help='write the figures to this JSON file')
    args = parser.parse_args(argv)
    controller_changes = {name: value for name, value in (
        ('dob_input', args.dob_input), ('dob_prediction_steps', args.dob_prediction))
        if value is not None}
    variants = CONTROLLER_VARIANTS if args.controller == 'both' else (args.controller,)
    rows = []
    try:
        # A `ros2 param dump` of a running controller sets dob.enabled: it would make
        # every variant that one. Each variant keeps its own, and this says so.
        for path, value in _files_setting_dob_enabled(args.params_file):
            overruled = [v for v in variants if value is not (v == 'pid_dob')]
            if overruled:
                print(f'dob-servo simulate: note: {path} sets dob.enabled: {value!r}; kept '
                      f"only where the variant has it: {', '.join(overruled)} keeps its own "
                      '(pid: false, pid_dob: true)', file=sys.stderr)
        for experiment in args.experiments:
            for variant in variants:
                files = experiment_files(experiment, variant) + args.params_file
                config = experiment_from_files(files, f'{experiment}/{variant}')
                delay = config.delay_steps if args.delay is None else args.delay
                changes = dict(controller_changes, dob_enabled=variant == 'pid_dob')
                config = dataclasses.replace(
                    config, controller=config.controller.with_changes(**changes),
                    delay_steps=delay, random_delay=args.random_delay,
                    delay_seed=args.seed)
                figures, radius = simulate_case(config, exact=args.exact)
                row = {'experiment': experiment, 'controller': variant,
                       'delay_steps': delay, 'random_delay': args.random_delay,
                       'supervisor_fault': figures.pop('supervisor_fault'),
                       'supervisor_trip_t': figures.pop('supervisor_trip_t')}
                row.update(figures, spectral_radius=radius)
                rows.append(row)
    except DobServoError as error:
        print(f'dob-servo simulate: {error}', file=sys.stderr)
        return 2
    header = ('experiment', 'controller', 'peak y', 'amp y (t>4s)', 'rms e (t>4s)', 'peak |u|',
              'supervisor')
    print('{:18} {:10} {:>10} {:>13} {:>13} {:>9}  {}'.format(*header))
    for row in rows:
        trip = row['supervisor_trip_t']
        supervisor = ('ok' if trip is None else
                      f"{FAULT_NAMES[row['supervisor_fault']]} (tripped at t={trip:.3f} s)")
        print('{experiment:18} {controller:10} {peak_y:10.5f} {amplitude_y_after_4s:13.6f} '
              '{rms_error_after_4s:13.6f} {peak_abs_u:9.2f}  '.format(**row) + supervisor)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as handle:
            json.dump(rows, handle, indent=2)
    return 0


def params_main(argv=None):
    """Print the parameter tables of the nodes; return the exit code."""
    parser = argparse.ArgumentParser(
        prog='dob-servo params',
        description='Print the parameters of the nodes (from dob_servo/core/param_tables.py).')
    parser.add_argument('nodes', nargs='*', metavar='NODE',
                        help='nodes to list (default: all of %s)' % ', '.join(NODE_PARAMETERS))
    parser.add_argument('--markdown', action='store_true',
                        help='print docs/PARAMETERS.md (every node, as markdown)')
    args = parser.parse_args(argv)
    unknown = [node for node in args.nodes if node not in NODE_PARAMETERS]
    if unknown:
        parser.error(f'unknown node(s) {unknown}; use one of {list(NODE_PARAMETERS)}')
    if args.markdown:
        print(parameters_markdown(), end='')
        return 0
    for node in args.nodes or NODE_PARAMETERS:
        print(f'/{node}:\n{parameter_help(NODE_PARAMETERS[node])}\n')
    return 0


BAG_USAGE = """usage: dob-servo bag {info,recover} [-h] BAG

  info BAG      print a ros2 bag info-like summary of a bag
  recover BAG   finalise a bag whose recorder was killed"""


def main(argv=None):
    """Dispatch ``dob-servo`` sub-commands; return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = ('usage: dob-servo {simulate,sweep,identify,design,bag info,bag recover,params,'
             'report} ...')
    if not argv or argv[0] in ('-h', '--help'):
        print(usage + '\n\n' + __doc__.strip())
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == 'simulate':
        return simulate_main(rest)
    if command == 'params':
        return params_main(rest)
    if command == 'sweep':
        from .tools.sweep import main as sweep_main
        return sweep_main(rest)
    if command == 'identify':
        from .tools.identify import main as identify_main
        return identify_main(rest)
    if command == 'design':
        from .tools.design import main as design_main
        return design_main(rest)
    if command == 'bag' and (not rest or rest[0] in ('-h', '--help')):
        print(BAG_USAGE, file=sys.stdout if rest else sys.stderr)
        return 0 if rest else 2
    if command == 'bag' and rest and rest[0] in ('info', 'recover'):
        if rest[0] == 'info':
            from .bag.reader import info_main
            return info_main(rest[1:])
        from .bag.recover import main as recover_main
        return recover_main(rest[1:])
    if command == 'report':
        from .report.cli import main as report_main
        return report_main(rest)
    unknown = ' '.join(argv[:2])
    print(f'dob-servo: unknown command {unknown!r}\n{usage}', file=sys.stderr)
    return 2


if __name__ == '__main__':
    raise SystemExit(main())
