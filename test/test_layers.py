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
The package's layers, checked on the import statements of every module (with ``ast``).

- ``dob_servo.core`` imports no rclpy;
- ``dob_servo.wire`` imports neither the bag layer, the report, the nodes,
  the runtime nor rclpy;
- ``dob_servo.bag`` imports no node or runtime code and no rclpy;
- node modules import ``dob_servo.bag`` only in the recorder and the player;
- ``dob_servo.report`` uses only public names of ``dob_servo.bag``.

Imports inside functions count too.
"""

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parent.parent / 'dob_servo'

#: Node and runtime code: what the bag and wire layers must not import.
RUNTIME_MODULES = ('dob_servo.nodes', 'dob_servo.runtime')

#: Files left out, with the reason (none today).
EXEMPT_FILES: set = set()

#: Imports allowed against a rule, (file, imported module prefix) (none today).
ALLOWED_IMPORTS: set = set()


def module_name(path):
    """Return the dotted name of a file of the package."""
    parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def imported_modules(path):
    """
    Return the modules a file imports, as ``(module, names)`` pairs.

    ``names`` are the names taken from the module by ``from ... import``
    (empty for ``import module``). Relative imports are resolved.
    """
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    package = module_name(path).split('.')
    if path.name != '__init__.py':
        package.pop()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = '.'.join(base + ([node.module] if node.module else []))
            names = tuple(alias.name for alias in node.names)
            found.append((module, names))
            # ``from dob_servo.bag import series`` imports the module dob_servo.bag.series
            found += [(f'{module}.{name}', ()) for name in names]
    return found


def is_within(module, prefix):
    """Return whether `module` is `prefix` or inside it."""
    return module == prefix or module.startswith(prefix + '.')


def package_files(subpackage=''):
    """Return the .py files of the package (or of one subpackage), minus the exempt ones."""
    root = PACKAGE_DIR / subpackage
    return [p for p in sorted(root.rglob('*.py'))
            if p.relative_to(PACKAGE_DIR).as_posix() not in EXEMPT_FILES]


def is_node_module(module):
    """Return whether a module is node code (``dob_servo.nodes.*``)."""
    return is_within(module, 'dob_servo.nodes')


def violations(files, forbidden):
    """List ``file: module`` for each import of a module within one of `forbidden`."""
    out = []
    for path in files:
        rel = path.relative_to(PACKAGE_DIR).as_posix()
        for module, _ in imported_modules(path):
            for prefix in forbidden:
                if is_within(module, prefix) and (rel, prefix) not in ALLOWED_IMPORTS:
                    out.append(f'{rel}: {module}')
    return sorted(set(out))


def test_rules_see_the_imports():
    """The parser finds the imports the rules are about (so a silent rule is not a blind one)."""
    found = {m for m, _ in imported_modules(PACKAGE_DIR / 'bag' / 'series.py')}
    assert {'dob_servo.wire.cdr', 'dob_servo.bag.reader'} <= found, f'series.py imports {found}'
    nodes = [module_name(p) for p in bag_free_node_files()]
    assert len(nodes) >= 4, f'node modules found: {nodes}'
    # cli.py imports the subcommands inside a function, with relative imports
    lazy = {m for m, _ in imported_modules(PACKAGE_DIR / 'cli.py')}
    assert 'dob_servo.report.cli' in lazy, f'lazy relative imports not seen: {lazy}'


def test_core_imports_no_rclpy():
    bad = violations(package_files('core'), ('rclpy',))
    assert bad == [], f'core imports rclpy: {bad}'


def test_wire_is_neutral():
    forbidden = ('dob_servo.bag', 'dob_servo.report', 'rclpy') + RUNTIME_MODULES
    files = package_files('wire')
    assert files, 'no dob_servo/wire modules found'
    bad = violations(files, forbidden)
    bad += [f'{p.name}: {m}' for p in files for m, _ in imported_modules(p) if is_node_module(m)]
    assert bad == [], f'wire imports higher layers: {bad}'


def test_bag_imports_no_node_code():
    files = package_files('bag')
    bad = violations(files, RUNTIME_MODULES + ('rclpy',))
    bad += [f'{p.name}: {m}' for p in files for m, _ in imported_modules(p) if is_node_module(m)]
    assert bad == [], f'bag imports node or runtime code: {bad}'


def bag_free_node_files():
    """Return the node modules other than the recorder and the player (the bag nodes)."""
    return [p for p in package_files() if is_node_module(module_name(p))
            and not any(word in p.stem for word in ('recorder', 'player'))]


@pytest.mark.parametrize('path', bag_free_node_files(),
                         ids=lambda p: p.relative_to(PACKAGE_DIR).as_posix())
def test_nodes_other_than_recorder_and_player_import_no_bag_code(path):
    bad = violations([path], ('dob_servo.bag',))
    assert bad == [], f'node module imports the bag layer: {bad}'


def test_report_uses_public_bag_names():
    bad = []
    for path in package_files('report'):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        bag_aliases = set()
        for module, names in imported_modules(path):
            if not is_within(module, 'dob_servo.bag'):
                continue
            private = [n for n in module.split('.') + list(names) if n.startswith('_')]
            bad += [f'{path.name}: {module} {n}' for n in private]
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and \
                    is_within(node.module, 'dob_servo.bag'):
                bag_aliases |= {a.asname or a.name for a in node.names}
            elif isinstance(node, ast.Import):
                bag_aliases |= {a.asname for a in node.names
                                if a.asname and is_within(a.name, 'dob_servo.bag')}
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and \
                    node.value.id in bag_aliases and node.attr.startswith('_'):
                bad.append(f'{path.name}: {node.value.id}.{node.attr}')
    assert bad == [], f'report reaches into private bag names: {bad}'
