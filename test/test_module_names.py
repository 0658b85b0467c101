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
Every module of the package declares its public names in ``__all__``.

The invariant, checked on each imported module (as scipy's public-API test
does): ``__all__`` exists, every name in it is defined, and every function or
class defined in the module (not imported into it) is in ``__all__`` or
starts with ``_``. ``__main__`` modules are scripts and are not imported.
"""

import importlib
import inspect
import pkgutil

import dob_servo
import pytest


def package_modules():
    """Return the dotted names of the package and of all its modules, ``__main__`` excepted."""
    names = [dob_servo.__name__]
    for info in pkgutil.walk_packages(dob_servo.__path__, prefix=dob_servo.__name__ + '.'):
        if info.name.rsplit('.', 1)[-1] != '__main__':
            names.append(info.name)
    return sorted(names)


def test_modules_are_found():
    """The walk sees every layer (so an empty parametrisation cannot pass silently)."""
    names = package_modules()
    for layer in ('core', 'runtime', 'nodes', 'wire', 'bag', 'report'):
        assert any(n.startswith(f'dob_servo.{layer}.') for n in names), \
            f'no module of dob_servo.{layer} found in {names}'
    assert 'dob_servo.cli' in names, f'dob_servo.cli not found in {names}'


@pytest.mark.parametrize('name', package_modules())
def test_all_lists_the_public_names(name):
    module = importlib.import_module(name)
    assert hasattr(module, '__all__'), f'{name} has no __all__'
    exported = list(module.__all__)
    undefined = [n for n in exported if not hasattr(module, n)]
    assert undefined == [], f'{name}.__all__ names undefined objects: {undefined}'
    duplicated = sorted({n for n in exported if exported.count(n) > 1})
    assert duplicated == [], f'{name}.__all__ lists names twice: {duplicated}'
    defined_here = [n for n, obj in vars(module).items()
                    if (inspect.isfunction(obj) or inspect.isclass(obj))
                    and getattr(obj, '__module__', None) == name]
    missing = sorted(n for n in defined_here if not n.startswith('_') and n not in exported)
    assert missing == [], f'{name} defines public names not in __all__: {missing}'
