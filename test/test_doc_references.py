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
The docs name only what exists: modules, their names, files, script options, executables.

Checked in README.md and docs/*.md (not CHANGELOG.md or docs/decisions/, which tell
history and name what was). A reference is a code span (backticks) such as
``core.timebase.SampleTimeCheck``, ``runtime/replay_qos.py`` or ``scripts/paper.sh``.
"""

from pathlib import Path
import re

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'dob_servo'
LAYERS = ('core', 'wire', 'runtime', 'nodes', 'bag', 'report')
DOCS = [ROOT / 'README.md'] + sorted((ROOT / 'docs').glob('*.md'))
#: The README's size limit (bytes): a map, not a manual.
README_LIMIT = 8192
#: Report output files, spelled like a report module (``report.md``).
FILE_SUFFIXES = {'md', 'json', 'png', 'yaml', 'log', 'mcap'}
#: ``layer.module[.name]`` or ``layer/module.py``, optionally after ``dob_servo``.
MODULE_REF = re.compile(r'(?<![\w.])(?:dob_servo[./])?(%s)[./](\w+)(?:\.py)?(?:\.(\w+))?'
                        % '|'.join(LAYERS))
#: A repository file: ``scripts/run_experiment.sh``, ``config/paper.yaml``, ...
FILE_REF = re.compile(r'(?<![\w./])((?:scripts|test|bench|config|\.ci)/[\w./-]+)')


def code_spans(path):
    """Return the code spans of a markdown file, inline and fenced."""
    text = path.read_text(encoding='utf-8')
    fenced = re.findall(r'```[^\n]*\n(.*?)```', text, re.S)
    inline = re.findall(r'`([^`\n]+)`', re.sub(r'```.*?```', '', text, flags=re.S))
    return fenced + inline


def module_problems(span):
    """List what a code span names in the package that does not exist."""
    problems = []
    for layer, module, name in MODULE_REF.findall(span):
        if module in FILE_SUFFIXES:
            continue
        path = PACKAGE / layer / f'{module}.py'
        if not path.exists():
            problems.append(f'{layer}.{module}: no {path.relative_to(ROOT)}')
        elif name and name not in FILE_SUFFIXES and \
                not re.search(rf'\b{name}\b', path.read_text(encoding='utf-8')):
            problems.append(f'{layer}.{module}.{name}: not in {path.relative_to(ROOT)}')
    return problems


def file_problems(span):
    """List the repository files a code span names that do not exist (placeholders aside)."""
    problems = []
    for ref in FILE_REF.findall(span):
        ref = ref.rstrip('.,')
        if Path(ref).stem.isupper() or '<' in ref:
            continue
        if not (ROOT / ref).exists():
            problems.append(f'{ref}: no such file')
    return problems


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_docs_name_existing_modules_and_files(doc):
    problems = []
    for span in code_spans(doc):
        problems += module_problems(span) + file_problems(span)
    assert problems == [], f'{doc.name} names what does not exist: {sorted(set(problems))}'


def test_the_reference_checks_see_a_missing_module_and_file():
    """A wrong name is caught, so a silent check is not a blind one."""
    assert module_problems('core.no_such_module') != [], 'a missing module passed'
    assert module_problems('core.timebase.NoSuchName') != [], 'a missing name passed'
    assert module_problems('runtime/replay_qos.py') == [], 'an existing module failed'
    assert file_problems('scripts/no_such.sh --x') != [], 'a missing script passed'
    assert file_problems('config/experiments/EXPERIMENT.yaml') == [], 'a placeholder failed'


def test_readme_script_options_exist():
    """Each ``--option`` the README writes after ``scripts/X.sh`` is one the script parses."""
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    checked = 0
    for script, options in re.findall(r'scripts/(\w+\.sh)((?:\s+\[?--[\w-]+(?:\s+[A-Z]+)?\]?'
                                      r'(?:\.\.\.)?)*)', text):
        source = (ROOT / 'scripts' / script).read_text(encoding='utf-8')
        for option in re.findall(r'--[\w-]+', options):
            checked += 1
            label = rf'^\s*(?:[\w*=|-]*\|)?{re.escape(option)}(?:[|=][\w*=|-]*)?\)'
            assert re.search(label, source, re.M), \
                f'README: scripts/{script} {option}, which the script does not parse'
    assert checked >= 3, f'only {checked} script options found in the README'


def test_readme_executables_are_console_scripts():
    """The commands in the README's code blocks are executables this package installs."""
    setup = (ROOT / 'setup.py').read_text(encoding='utf-8')
    installed = set(re.findall(r"'([\w-]+) = dob_servo\.", setup))
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    blocks = re.findall(r'```bash\n(.*?)```', text, re.S)
    commands = {line.split()[0] for block in blocks for line in block.splitlines()
                if line.strip() and not line.startswith((' ', '#'))}
    outside = commands - installed - {'scripts/setup.sh', 'scripts/paper.sh',
                                      'scripts/test.sh', 'source', 'export', 'ros2'}
    assert outside == set(), f'README runs commands the package does not install: {outside}'
    assert {'plant', 'controller', 'recorder', 'report'} <= commands, \
        f'README code blocks hold only {sorted(commands)}'


def test_readme_is_a_map():
    size = len((ROOT / 'README.md').read_bytes())
    assert size < README_LIMIT, f'README.md is {size} bytes, over {README_LIMIT}'


def test_readme_holds_the_generated_paper_result_markers():
    """bench/tables.py regenerates the paper's table between these markers."""
    text = (ROOT / 'README.md').read_text(encoding='utf-8')
    begin = text.find('<!-- generated by bench/tables.py: paper_result -->')
    end = text.find('<!-- end generated: paper_result -->')
    assert 0 <= begin < end, f'paper_result markers missing or out of order ({begin}, {end})'
    assert 'attenuation' in text[begin:end], 'the paper result table is not between the markers'
