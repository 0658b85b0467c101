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
``report --combined FILE.mcap RUN...``: the compared runs in one MCAP file, with layouts.

Each run's topics go under a prefix made of its name (``runs/pid`` -> ``/pid``,
``paper/sine_disturbance/pid`` -> ``/sine_disturbance/pid`` when two runs share a
name; ``LABEL=BAG`` names it), each run timed from its own start
(:mod:`dob_servo.bag.combine`). Beside the file go ``FILE.foxglove.json`` and
``FILE.plotjuggler.xml``, the layouts of :mod:`dob_servo.report.layouts` with
each view overlaying the runs; the PlotJuggler one loads the file with it. An
existing output is refused (one line, exit 2) unless ``--overwrite``.
"""

import argparse
import os
import re
import sys

from dob_servo.bag.combine import combine_runs
from dob_servo.bag.writer import COMPRESSIONS
from dob_servo.core.errors import DobServoError

from .layouts import foxglove_layout, foxglove_text, plotjuggler_layout

__all__ = ['add_argument', 'build_parser', 'layout_paths', 'main', 'OPTION', 'requested',
           'run', 'run_prefixes']

OPTION = '--combined'
PROG = 'report'


def add_argument(parser):
    """Add ``--combined`` to the report's parser (for its help; :func:`main` parses it)."""
    parser.add_argument(OPTION, metavar='FILE.mcap',
                        help='write the runs BAG... (or LABEL=BAG) into one MCAP file, each '
                        'under the topic prefix /<run name>, timed from its own start, with '
                        'FILE.foxglove.json and FILE.plotjuggler.xml overlaying them '
                        '(no --out; see docs/USAGE.md)')


def requested(argv):
    """Return whether the arguments ask for a combined file."""
    return any(a == OPTION or a.startswith(OPTION + '=') for a in argv)


def build_parser():
    """Return the parser of ``report --combined``."""
    parser = argparse.ArgumentParser(
        prog=f'{PROG} {OPTION}', description='Write recorded runs into one MCAP file under '
        'topic prefixes, with Foxglove and PlotJuggler layouts that overlay them.')
    parser.add_argument(OPTION, required=True, metavar='FILE.mcap', dest='combined',
                        help='the MCAP file to write')
    parser.add_argument('runs', nargs='+', metavar='RUN',
                        help='bag directories or .mcap files; LABEL=BAG sets the prefix')
    parser.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd',
                        help='chunk compression (default zstd)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace FILE.mcap and its two layout files if they exist')
    return parser


def layout_paths(path):
    """Return the Foxglove and PlotJuggler layout files written beside `path`."""
    stem = path[:-len('.mcap')] if path.endswith('.mcap') else path
    return stem + '.foxglove.json', stem + '.plotjuggler.xml'


def _topic_token(text):
    """Return `text` as a ROS name token: letters, digits, underscores, not a digit first."""
    token = re.sub(r'[^A-Za-z0-9_]+', '_', text).strip('_') or 'run'
    return 'run_' + token if token[0].isdigit() else token


def run_prefixes(runs):
    """
    Return ``(prefix, label, bag)`` for each RUN argument.

    The label is ``LABEL`` of ``LABEL=BAG``, else the bag's directory name (the
    parent's and its own when two runs share it); the prefix is ``/`` and the
    label's tokens made ROS names.

    Raises
    ------
    DobServoError
        If two runs would get the same prefix.

    """
    entries = []
    for arg in runs:
        label, bag = None, arg
        if '=' in arg and not os.path.exists(arg):
            label, bag = arg.split('=', 1)
        entries.append([label, bag])
    names = []
    for label, bag in entries:
        directory = os.path.abspath(bag)
        if directory.endswith('.mcap'):
            directory = os.path.dirname(directory)
        names.append((os.path.basename(os.path.dirname(directory)), os.path.basename(directory)))
    own = [name for _, name in names]
    out = []
    for (label, bag), (parent, name) in zip(entries, names):
        if label is None:
            label = f'{parent}/{name}' if own.count(name) > 1 else name
        prefix = '/' + '/'.join(_topic_token(part) for part in label.split('/') if part)
        out.append((prefix, label, bag))
    prefixes = [prefix for prefix, _, _ in out]
    for prefix, label, _ in out:
        if prefixes.count(prefix) > 1:
            raise DobServoError(f'two runs get the topic prefix {prefix} ({label}); name them '
                                'with LABEL=BAG')
    return out


def run(args):
    """Write the combined file and its layouts; return the exit code."""
    path = args.combined
    outputs = (path, *layout_paths(path))
    existing = [p for p in outputs if os.path.exists(p)]
    if existing and not args.overwrite:
        raise DobServoError(f'{existing[0]}: exists, will not overwrite it; --overwrite '
                            'replaces the combined file and its layouts')
    runs = run_prefixes(args.runs)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise DobServoError(f'{directory}: no such directory')
    counts = combine_runs([(prefix, bag) for prefix, _, bag in runs], path, args.compression)
    named = [(prefix, label) for prefix, label, _ in runs]
    fox_path, pj_path = layout_paths(path)
    try:
        with open(fox_path, 'w', encoding='utf-8') as stream:
            stream.write(foxglove_text(foxglove_layout(named)))
        with open(pj_path, 'w', encoding='utf-8') as stream:
            stream.write(plotjuggler_layout(named, data_file=os.path.basename(path),
                                            data_topics=sorted(counts)))
    except OSError as error:
        raise DobServoError(f'{error.filename}: cannot write ({error.strerror})') from None
    total = sum(counts.values())
    print(f'{PROG}: wrote {path} ({len(runs)} runs, {len(counts)} topics, {total} messages: '
          + ', '.join(f'{label} under {prefix}' for prefix, label, _ in runs)
          + f'), {fox_path} and {pj_path}')
    return 0


def main(argv=None):
    """
    Run ``report --combined``.

    Returns
    -------
    int
        0 on success, 2 for bad input or arguments, 130 on Ctrl-C.

    """
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except DobServoError as error:
        print(f'{PROG}: error: ' + ' '.join(str(error).split()), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
