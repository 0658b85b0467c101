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
The ``report`` executable.

``report BAG... --out DIR`` reads recorded runs and writes ``DIR/report.md``,
``DIR/report.json`` and PNG figures (``fig_*.png``). ``report --paper OUT --out
OUT`` reads the six runs of ``scripts/paper.sh`` (``OUT/<experiment>/<pid|pid_dob>/``)
and adds the paper's claims. Bad input (missing, truncated or foreign file,
missing topic) is one line on stderr and exit code 2, and so is a DIR that
already holds report files, unless ``--overwrite``. ``report --combined FILE.mcap
BAG...`` writes the runs into one MCAP file instead (:mod:`.combined`).
"""

import argparse
from concurrent.futures import ProcessPoolExecutor
import json
import multiprocessing
import os
from pathlib import Path
import re
import shlex
import sys
import threading
import time

from dob_servo import __version__
from dob_servo.core.config import EXPERIMENTS
from dob_servo.core.errors import DobServoError

from . import claims, figures, markdown
from . import combined
from .designs import designs
from .models import models_for_runs
from .robustness import bode_data
from .runs import load
from .sections import build, json_safe

__all__ = ['build_parser', 'load_runs', 'main', 'PROG', 'report_files', 'REPORT_FILES', 'run',
           'write_figures']

PROG = 'report'
#: The report's own files in its output directory, besides the ``fig_*.png`` figures.
REPORT_FILES = ('report.md', 'report.json')


def build_parser():
    """Return the argument parser."""
    parser = argparse.ArgumentParser(
        prog=PROG, description='Report on recorded dob_servo runs: metrics, comparisons '
        "with and without the DOB, figures, and (--paper) the paper's claims.")
    parser.add_argument('bags', nargs='*', metavar='BAG',
                        help='bag directories (or .mcap files) of the runs to compare')
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='output directory (report.md, report.json, PNG figures)')
    parser.add_argument('--paper', metavar='OUT',
                        help='the output of scripts/paper.sh: OUT/<experiment>/<pid|pid_dob>/')
    parser.add_argument('--params-file', action='append', default=[], metavar='FILE',
                        help='ROS 2 params file(s) with the models (default config/paper.yaml);'
                        ' later files override earlier ones')
    parser.add_argument('--require', action='append', default=[], metavar='TOPIC',
                        help='topic every bag must contain (besides the controller and plant '
                        'states)')
    parser.add_argument('--jobs', type=int, default=0, metavar='N',
                        help='processes reading bags (default: up to 2)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace the files of an earlier report in DIR (report.md, '
                        'report.json, fig_*.png); without it they are refused. Other files '
                        'in DIR are never touched')
    combined.add_argument(parser)
    return parser


def _one_line(error):
    return ' '.join(str(error).split()) or type(error).__name__


def _load_job(job):
    path, label, experiment, require = job
    return load(path, label=label, experiment=experiment, require=require)


def _jobs_for_bags(bags, require):
    jobs = []
    names = [Path(os.path.abspath(b)) for b in bags]
    for path, name in zip(bags, names):
        if name.suffix == '.mcap':
            name = name.parent
        experiment = name.parent.name if name.parent.name in EXPERIMENTS else None
        label = f'{name.parent.name}/{name.name}' if experiment else name.name
        jobs.append([path, label, experiment, tuple(require)])
    labels = [j[1] for j in jobs]
    for job, name in zip(jobs, names):
        if labels.count(job[1]) > 1:
            job[1] = f'{name.parent.name}/{name.name}'
    return [tuple(j) for j in jobs]


def load_runs(jobs, processes):
    """
    Read the bags, in `processes` worker processes when more than one.

    Raises
    ------
    DobServoError
        The first bag error, in the order of `jobs`.

    """
    if processes <= 1 or len(jobs) <= 1:
        return [_load_job(job) for job in jobs]
    # fork is the fastest start, but forking a process that runs threads (a test
    # process with rclpy's) can leave a worker dead on a lock: then a fresh server forks,
    # with this module imported once in the server rather than in every worker.
    if _single_threaded():
        context = multiprocessing.get_context('fork')
    else:
        context = multiprocessing.get_context('forkserver')
        context.set_forkserver_preload([__name__])
    with ProcessPoolExecutor(max_workers=processes, mp_context=context) as pool:
        return list(pool.map(_load_job, jobs))


def _single_threaded():
    """
    Return True if this process runs one OS thread.

    The middleware's threads (Fast DDS's, C++) are not Python threads, so
    ``threading.active_count()`` misses them: CI forked such a test process, and
    a worker died (``BrokenProcessPool``).
    """
    try:
        return len(os.listdir('/proc/self/task')) == 1
    except OSError:
        return threading.active_count() == 1


def _safe_name(key):
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', key).strip('_') or 'group'


def report_files(out):
    """
    Return the files in `out` that a report writes (and would replace).

    Returns
    -------
    list of str
        Sorted names: ``report.md``, ``report.json``, ``fig_*.png``.

    """
    if not os.path.isdir(out):
        return []
    return sorted(n for n in os.listdir(out) if n in REPORT_FILES
                  or (n.startswith('fig_') and n.endswith('.png')))


def write_figures(runs, report, out, models=None):
    """
    Write the PNG figures and return their file names relative to `out`.

    Parameters
    ----------
    runs : list of Run
        The loaded runs, in the order of ``report['runs']``.
    report : dict
        From :func:`dob_servo.report.sections.build`.
    out : Path
        The output directory.
    models : Models or list of Models, optional
        Of every run, or one per run; ``report['_models']`` if None.

    Returns
    -------
    dict
        ``{'bode': [name per design], group: {'response': name, 'estimate': name}}``.

    """
    models = report['_models'] if models is None else models
    per_run = list(models) if isinstance(models, (list, tuple)) else [models] * len(runs)
    styles = {s['label']: s['style'] for s in report['runs'] if 'style' in s}
    names = {}
    groups = {}
    for run, section in zip(runs, report['runs']):
        groups.setdefault(section['group'], []).append(run)
    for key, members in groups.items():
        members = sorted(members, key=lambda r: r.dob)
        stem = _safe_name(key)
        title = f'{key}: ' + ', '.join(f'{r.label}' for r in members)
        names[key] = {'response': f'fig_{stem}_response.png',
                      'estimate': f'fig_{stem}_estimate.png'}
        figures.response_figure(members, str(out / names[key]['response']), title, styles)
        figures.estimate_figure(members, str(out / names[key]['estimate']),
                                f'{key}: u and δ against d, estimate error', styles)
    analysed = designs(report['runs'], per_run)
    names['bode'] = []
    for i, ((name, design_models, _), design) in enumerate(zip(analysed, report['designs']), 1):
        file = 'fig_bode.png' if len(analysed) == 1 else f'fig_bode_{i}.png'
        figures.bode_figure(bode_data(design_models), design['robust_stability'],
                            str(out / file), name)
        names['bode'].append(file)
    return names


def run(args, argv):
    """
    Produce the report for parsed arguments.

    Returns
    -------
    int
        Exit code.

    """
    start = time.perf_counter()
    if args.paper and args.bags:
        raise DobServoError('give either BAG... or --paper OUT, not both')
    if not args.paper and not args.bags:
        raise DobServoError('no bags given (BAG... or --paper OUT)')
    earlier = report_files(args.out)
    if earlier and not args.overwrite:
        raise DobServoError(f'{args.out}: holds {earlier[0]} of an earlier report, will not '
                            'overwrite it; --overwrite replaces the report files and keeps '
                            'the rest')
    if args.paper:
        jobs = [(path, f'{experiment}/{variant}', experiment, tuple(args.require))
                for experiment, variant, path in claims.paper_bags(args.paper)]
    else:
        jobs = _jobs_for_bags(args.bags, args.require)
    processes = args.jobs or min(2, os.cpu_count() or 1)
    runs = load_runs(jobs, processes)
    if args.paper:
        for run_, (path, label, _, _) in zip(runs, jobs):
            variant = label.split('/')[-1]
            if run_.dob != (variant == 'pid_dob'):
                raise DobServoError(f'{path}: dob_enabled is {int(run_.dob)} in the bag but the '
                                    f'directory name says {variant}')
    models = models_for_runs(runs, args.params_file)
    report = build(runs, models)
    verdicts = claims.evaluate(report) if args.paper else None
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise DobServoError(f'{out}: cannot create the output directory '
                            f'({error.strerror})') from None
    names = {} if args.no_figures else write_figures(runs, report, out, models)
    elapsed = time.perf_counter() - start
    arguments = sys.argv[1:] if argv is None else list(argv)
    command = ' '.join(shlex.quote(a) for a in [PROG] + arguments)
    text = markdown.render(report, verdicts, names, command, args.params_file, elapsed)
    document = dict(tool=f'dob_servo report {__version__}', command=command,
                    mode='paper' if args.paper else 'bags', elapsed_s=elapsed, **report,
                    claims=verdicts, figures=names,
                    notes={'non_finite': '"inf" = not reached within the record; "nan" = '
                           'undefined', 'estimate_error': 'delayed = delta_k - d_(k-1) (used);'
                           ' raw = delta_k - d_k'})
    try:
        (out / 'report.md').write_text(text, encoding='utf-8')
        (out / 'report.json').write_text(
            json.dumps(json_safe(document), indent=1, allow_nan=False) + '\n',
            encoding='utf-8')
    except OSError as error:
        raise DobServoError(f'{error.filename or out}: cannot write ({error.strerror})') \
            from None
    print(markdown.terminal_summary(report, verdicts))
    figure_count = sum(len(v) if isinstance(v, dict) else 1 for v in names.values())
    md_path, json_path = out / 'report.md', out / 'report.json'
    print(f'{PROG}: wrote {md_path}, {json_path} and {figure_count} '
          f'figure(s) in {time.perf_counter() - start:.2f} s')
    return 0


def main(argv=None):
    """
    Run the ``report`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 on success, 2 for bad input or arguments, 130 on Ctrl-C.

    """
    if combined.requested(sys.argv[1:] if argv is None else argv):
        return combined.main(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return run(args, argv)
    except DobServoError as error:
        print(f'{PROG}: error: {_one_line(error)}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
