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
No import cycle inside ``dob_servo``, imports inside functions included.

Every module is parsed with ``ast``; every ``import`` and ``from ... import``
at any depth (relative ones resolved, as in ``test_layers.py``) is an edge
from the importing module to the imported one. Importing ``a.b.c`` runs the
``__init__`` of ``a.b`` too, unless the importer is inside ``a.b`` (then it is
already running). The graph must have no cycle; a failure names one.
"""

from test_layers import imported_modules, module_name, package_files

__all__ = ['find_cycle', 'import_graph']


def import_graph(files):
    """Return ``{module: set of package modules it imports}`` for the given files."""
    modules = {module_name(path): path for path in files}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for imported, _ in imported_modules(path):
            parts = imported.split('.')
            for end in range(1, len(parts) + 1):
                target = '.'.join(parts[:end])
                is_ancestor = name == target or name.startswith(target + '.')
                if target in modules and target != name and (
                        end == len(parts) or not is_ancestor):
                    edges.add(target)
        graph[name] = edges
    return graph


def find_cycle(graph):
    """Return one cycle of `graph` as a list of modules (first == last), or []."""
    state = {}
    stack = []

    def visit(node):
        state[node] = 'open'
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == 'open':
                return stack[stack.index(target):] + [target]
            if target not in state:
                found = visit(target)
                if found:
                    return found
        stack.pop()
        state[node] = 'done'
        return []

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return []


def test_cycle_finder_sees_function_local_cycles():
    """A circle closed only by an import inside a function is found and named."""
    graph = {'p.a': {'p.b'}, 'p.b': {'p.c'}, 'p.c': {'p.a'}, 'p.d': {'p.a'}}
    assert find_cycle(graph) == ['p.a', 'p.b', 'p.c', 'p.a'], f'found {find_cycle(graph)}'
    assert find_cycle({'p.a': {'p.b'}, 'p.b': set()}) == [], 'an acyclic graph has no cycle'


def test_graph_counts_imports_inside_functions():
    """cli.py imports its subcommands inside a function: those edges are in the graph."""
    graph = import_graph(package_files())
    assert 'dob_servo.report.cli' in graph['dob_servo.cli'], \
        f"dob_servo.cli's edges {sorted(graph['dob_servo.cli'])} miss the local import"
    assert len(graph) >= 60, f'only {len(graph)} modules parsed'


def test_no_import_cycle_in_the_package():
    """Data-only settings first, loop objects next, analysis and nodes last: no circle."""
    cycle = find_cycle(import_graph(package_files()))
    assert cycle == [], 'import cycle: ' + ' -> '.join(cycle)
