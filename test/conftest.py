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
Marker check: a test module that starts ROS processes or an rclpy context is marked ``ros``.

A module counts as ROS when its source (read with ``ast``) uses a process or
context starter of ``ros_helpers`` (:data:`ROS_HELPERS_STARTERS`) or calls
``rclpy.init``. Every test collected from it must carry the ``ros`` marker
(module-level ``pytestmark = pytest.mark.ros`` is the usual way), so that
``scripts/test.sh -m "not ros"`` never starts DDS. The check runs before
``-m`` deselects anything, so it also guards the fast subset.

The ROS test modules share two fixtures: :func:`probe`, the module's rclpy
probe node, and :func:`plant_topics`, the plant's topics that probe reads.
"""

import ast
import functools

import pytest

__all__ = ['plant_topics', 'probe', 'ROS_HELPERS_STARTERS', 'starts_ros']

#: Names of ``test/ros_helpers.py`` that start node processes or an rclpy context
#: (``run_executable`` and ``node_env`` also serve CLIs and scripts that may not start
#: ROS, such as ``report`` or a refused ``run_experiment.sh``: mark those tests by hand).
ROS_HELPERS_STARTERS = frozenset(('Loop', 'NodeProcess', 'Probe'))


@functools.lru_cache(maxsize=None)
def starts_ros(path):
    """Return whether the test file at `path` starts ROS processes or an rclpy context."""
    with open(path, encoding='utf-8') as stream:
        tree = ast.parse(stream.read(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == 'ros_helpers' and \
                ROS_HELPERS_STARTERS & {alias.name for alias in node.names}:
            return True
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            if node.value.id == 'ros_helpers' and node.attr in ROS_HELPERS_STARTERS:
                return True
            if node.value.id == 'rclpy' and node.attr == 'init':
                return True
    return False


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Refuse the run if a test of a ROS module is not marked ``ros``."""
    unmarked = sorted({item.nodeid for item in items
                       if item.get_closest_marker('ros') is None
                       and item.path.name != 'ros_helpers.py' and starts_ros(item.path)})
    if unmarked:
        raise pytest.UsageError(
            'tests that start ROS processes or an rclpy context must be marked ros '
            '(pytestmark = pytest.mark.ros): ' + ', '.join(unmarked))


@pytest.fixture(scope='module')
def probe(request):
    """Yield the module's :class:`ros_helpers.Probe` (its own rclpy context), closed after."""
    import ros_helpers  # only ROS modules start a probe
    if request.node.get_closest_marker('ros') is None:
        raise pytest.UsageError(f'{request.node.nodeid} uses the probe: mark it ros')
    test_probe = ros_helpers.Probe()
    yield test_probe
    test_probe.close()


@pytest.fixture
def plant_topics(probe):
    """Yield a :class:`ros_helpers.PlantTopics` reading the plant's topics with `probe`."""
    import ros_helpers
    topics = ros_helpers.PlantTopics(probe)
    yield topics
    topics.close()
