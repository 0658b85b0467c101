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
Report time for the six paper bags (target < 10 s).

The end-to-end wall time of ``report --paper DIR --out OUT`` (a fresh process:
interpreter start, imports, reading the six bags, metrics, predictions,
claims, 7 figures, report.md/json) is measured ``--repeats`` times; then one
in-process run is split into phases (read bags, compute, figures). The bags
are the recorded ones of ``scripts/paper.sh`` when ``--paper DIR`` is given
(or ``runs/paper`` exists); otherwise the six runs are simulated offline and
written as bags with only the two state topics (reading those is faster than
a real recording of seven topics; the result says which). Medians and minima
go to ``bench/results/report.json`` with the host load average, since the
machine may be shared.

Run: ``python bench/bench_report.py [--paper runs/paper]`` (inside the .venv).
"""

import argparse
import json
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from provenance import provenance  # noqa: E402, I100
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

TARGET_S = 10.0


def time_cli(paper_dir, out, repeats):
    """Return the wall times (s) of ``report --paper paper_dir --out out`` subprocesses."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, '-m', 'dob_servo.report', '--paper', paper_dir,
                               '--out', out, '--overwrite'], capture_output=True, text=True,
                              cwd=REPO)
        times.append(time.perf_counter() - start)
        if proc.returncode != 0:
            raise SystemExit(f'report failed ({proc.returncode}): {proc.stderr.strip()}')
    return times


def time_phases(paper_dir, out):
    """Return the seconds of each phase of one in-process report (modules already imported)."""
    from dob_servo.report import cli, claims
    from dob_servo.report.models import Models
    from dob_servo.report.sections import build
    phases = {}
    start = time.perf_counter()
    jobs = [(path, f'{e}/{v}', e, ()) for e, v, path in claims.paper_bags(paper_dir)]
    models = Models.from_files()
    runs = cli.load_runs(jobs, min(2, os.cpu_count() or 1))
    phases['read_bags_s'] = time.perf_counter() - start
    start = time.perf_counter()
    report = build(runs, models)
    claims.evaluate(report)
    phases['compute_s'] = time.perf_counter() - start
    start = time.perf_counter()
    os.makedirs(out, exist_ok=True)
    cli.write_figures(runs, report, Path(out), models)
    phases['figures_s'] = time.perf_counter() - start
    messages = sum(sum(r.topics.values()) for r in runs)
    return {k: round(v, 3) for k, v in phases.items()}, messages


def main():
    """Time the paper report and write bench/results/report.json."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    parser.add_argument('--paper', help='recorded paper runs (OUT of scripts/paper.sh)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--output', default=os.path.join(HERE, 'results', 'report.json'))
    options = parser.parse_args()
    paper_dir = options.paper
    if paper_dir is None and os.path.isdir(os.path.join(REPO, 'runs', 'paper', 'sine_tracking')):
        paper_dir = os.path.join(REPO, 'runs', 'paper')
    with tempfile.TemporaryDirectory(prefix='bench_report_') as tmp:
        if paper_dir is None:
            from dob_servo.report import synthetic
            paper_dir = os.path.join(tmp, 'bags')
            synthetic.write_paper_bags(paper_dir)
            source = 'simulator-written bags (controller and plant states only)'
        else:
            source = f'recorded bags in {paper_dir}'
        load_before = os.getloadavg()
        wall = time_cli(paper_dir, os.path.join(tmp, 'out'), options.repeats)
        phases, messages = time_phases(paper_dir, os.path.join(tmp, 'out_phases'))
        load_after = os.getloadavg()
    median = statistics.median(wall)
    result = {
        'benchmark': 'report --paper: six paper bags to report.md, report.json and 7 figures',
        'bags': source,
        'messages_in_bags': messages,
        'wall_s': {'median': round(median, 3), 'min': round(min(wall), 3),
                   'max': round(max(wall), 3), 'all': [round(w, 3) for w in wall]},
        'target_s': TARGET_S,
        'meets_target': median < TARGET_S,
        'phases_in_process': phases,
        'load_average_1min': {'before': round(load_before[0], 2),
                              'after': round(load_after[0], 2)},
        'host': {'python': platform.python_version(), 'machine': platform.machine(),
                 'cpus': os.cpu_count()},
        'provenance': provenance(),
    }
    text = json.dumps(result, indent=2) + '\n'
    print(text, end='')
    output = Path(options.output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(text, encoding='utf-8')
    print(f'wrote {output}')


if __name__ == '__main__':
    main()
