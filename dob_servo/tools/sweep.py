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
``dob-servo sweep EXPERIMENT``: a grid of parameter values, every case run offline at once.

The cases are the cartesian product of the ``--set`` values over the
experiment's params files (those of ``dob-servo simulate EXPERIMENT
--controller pid_dob``, then ``--params-file``); :mod:`dob_servo.core.sweep`
runs them. A bad name or value is one line on stderr and exit code 2; a case
whose sampled loop is unstable is listed as refused, with its spectral
radius. ``--json`` writes every case; an existing file is kept unless
``--overwrite``.
"""

import argparse
import json
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, TextIO

from dob_servo.core.config import experiment_files, EXPERIMENTS
from dob_servo.core.errors import DobServoError
from dob_servo.core.sweep import parse_setting, sweep
from dob_servo.tools.output import refuse_existing, write_new

__all__ = ['main', 'ProgressBar']

PROG = 'dob-servo sweep'


class ProgressBar:
    """
    A one-line progress bar on a terminal; nothing on anything else.

    Parameters
    ----------
    stream : file
        Where to draw it (stderr); drawn only if it is a terminal.

    """

    WIDTH = 40

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.enabled = stream.isatty()
        self._shown = -1

    def __call__(self, done: int, total: int) -> None:
        """Show `done` of `total` (simulated steps)."""
        if not self.enabled or total <= 0:
            return
        percent = min(100, int(100 * done / total))
        if percent == self._shown:
            return
        self._shown = percent
        filled = self.WIDTH * percent // 100
        self.stream.write(f"\r{PROG}: [{'#' * filled}{'.' * (self.WIDTH - filled)}] "
                          f'{percent:3d}%')
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        if self.enabled and self._shown >= 0:
            self.stream.write('\n')
            self.stream.flush()


def _print_table(cases: List[Dict[str, Any]]) -> None:
    names = list(cases[0]['params']) if cases else []
    header = names + ['radius', 'amp y (t>4s)', 'attenuation', 'peak |u|', 'rms u', 'engine']
    print('  '.join(f'{h:>12}' for h in header))
    for case in cases:
        cells = [f"{case['params'][n]!s:>12}" for n in names]
        radius = case['spectral_radius']
        cells.append(f'{radius:12.6f}' if radius is not None else f"{'-':>12}")
        if case['refused']:
            print('  '.join(cells) + '  refused (unstable sampled loop or invalid design)')
            continue
        attenuation = case['attenuation']
        cells += [f"{case['amplitude_y_after_4s']:12.6g}",
                  f'{attenuation:12.4g}' if attenuation is not None else f"{'-':>12}",
                  f"{case['peak_abs_u']:12.4g}", f"{case['rms_u']:12.4g}", case['engine']]
        print('  '.join(cells))


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``dob-servo sweep`` on `argv` (``sys.argv[1:]`` if None); return 0, or 2 on bad input."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Run a grid of parameter values of one experiment offline, '
        'all cases at once (numpy over the cases).')
    parser.add_argument('experiment', choices=EXPERIMENTS, help='the experiment')
    parser.add_argument('--params-file', action='append', default=[], metavar='FILE',
                        help='ROS 2 params file applied after the experiment files')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUES',
                        dest='settings', help='NAME=V1,V2,... or NAME=MIN:MAX:N; repeat for '
                        'a cartesian product (NAME: a controller or plant parameter)')
    parser.add_argument('--delay', type=int, metavar='N',
                        help='constant command delay of every case (steps)')
    parser.add_argument('--json', metavar='FILE', help='write every case as JSON')
    parser.add_argument('--overwrite', action='store_true', help='replace an existing --json')
    args = parser.parse_args(argv)
    bar = ProgressBar(sys.stderr)
    start = time.perf_counter()
    try:
        if args.json:
            refuse_existing(args.json, args.overwrite)  # before the run, not after it
        if args.delay is not None and args.delay < 0:
            raise DobServoError(f'--delay must be >= 0 steps, got {args.delay}')
        settings = [parse_setting(text) for text in args.settings]
        files = experiment_files(args.experiment, 'pid_dob') + args.params_file
        result = sweep(files, settings, args.delay, args.experiment, bar)
        bar.close()
        result['wall_seconds'] = time.perf_counter() - start
        if args.json:
            write_new(args.json, json.dumps(result, indent=2) + '\n', args.overwrite)
    except (DobServoError, OSError) as error:
        bar.close()
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 2
    _print_table(result['cases'])
    refused = sum(1 for case in result['cases'] if case['refused'])
    print(f"{PROG}: {len(result['cases'])} cases ({refused} refused), {result['runs']} runs "
          f"({result['runs_vectorised']} vectorised), {result['sim_seconds']:.6g} simulated s "
          f"in {result['wall_seconds']:.3g} wall s")
    return 0
