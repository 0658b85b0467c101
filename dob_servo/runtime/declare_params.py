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
Parameter helpers of the nodes: declaration from a table, validation, values.

Every node declares its parameters with ``declare_parameters(node, table)``,
from its table in ``dob_servo.core.param_tables``: each entry becomes
``node.declare_parameter(name, default, descriptor(...))`` with a description,
its units, a range where one exists, the choices and a read-only flag.

Types are checked here, in the table's words, not by rclpy (the descriptors
allow dynamic typing): a value of the wrong type, from ``-p`` at start-up,
stops the node (``ConfigError``, exit 2), and a runtime set of one is refused
(:func:`reject_wrong_types`), both with ``Parameter.type_error``'s text naming
the key, the type got and the type wanted. A params file's value of another
type than an earlier file's never reaches the node (rcl keeps the first
type), so ``runtime.node`` checks the files before ``rclpy.init``.
"""

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import ParameterType, SetParametersResult

from rclpy.parameter import Parameter as RclpyParameter
import yaml

from ..core.config import controller_aliases
from ..core.errors import ConfigError, DobServoError
from ..core.param_tables import CONTROLLER_ALIASES, mirror_aliases

__all__ = ['alias_parameter_sets', 'check_parameters', 'command_line_rules', 'declare_parameters',
           'descriptor', 'parameter_descriptor', 'parameter_value', 'reject_wrong_types',
           'start_up_aliases']


def descriptor(description, units=None, minimum=None, maximum=None, read_only=False,
               integer=False, additional=None):
    """
    Build a ParameterDescriptor; the units go at the end of the description.

    A float range needs both bounds in ROS 2; an open side is written as +-1e300.
    """
    text = description + (f' [{units}]' if units else '')
    # dynamic_typing: the node checks the types itself, in its own words (module docstring).
    kwargs = {'description': text, 'read_only': read_only, 'dynamic_typing': True}
    if additional:
        kwargs['additional_constraints'] = additional
    if minimum is not None or maximum is not None:
        low = -1e300 if minimum is None else minimum
        high = 1e300 if maximum is None else maximum
        if integer:
            kwargs['integer_range'] = [IntegerRange(from_value=int(low), to_value=int(high),
                                                    step=0)]
        else:
            kwargs['floating_point_range'] = [FloatingPointRange(from_value=float(low),
                                                                 to_value=float(high), step=0.0)]
    return ParameterDescriptor(**kwargs)


def parameter_descriptor(parameter):
    """Return the ParameterDescriptor of a table entry (a ``core.param_tables.Parameter``)."""
    additional = 'one of: ' + ', '.join(parameter.choices) if parameter.choices else None
    return descriptor(parameter.description, parameter.unit or None, parameter.minimum,
                      parameter.maximum, read_only=parameter.read_only,
                      integer=parameter.type_name == 'int', additional=additional)


def declare_parameters(node, table):
    """
    Declare every parameter of `table` on `node`.

    Returns
    -------
    dict
        ``{name: value}`` after the overrides (params files, ``-p``), lists as lists.

    Raises
    ------
    ConfigError
        A value of the wrong type (named with the type got and wanted).

    """
    for parameter in table:
        node.declare_parameter(parameter.name, parameter.default,
                               parameter_descriptor(parameter))
    values = {parameter.name: parameter_value(node.get_parameter(parameter.name))
              for parameter in table}
    errors = [error for error in (p.type_error(values[p.name]) for p in table) if error]
    if errors:
        raise ConfigError('; '.join(errors))
    return values


def reject_wrong_types(table):
    """
    Return an on-set callback that refuses a value of the wrong type for `table`.

    The reason is ``Parameter.type_error``'s, the words of the start-up check.
    """
    by_name = {parameter.name: parameter for parameter in table}

    def check(parameters):
        for parameter in parameters:
            entry = by_name.get(parameter.name)
            error = entry.type_error(parameter_value(parameter)) if entry is not None else None
            if error:
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)
    return check


def check_parameters(overrides, check, faults):
    """
    Validate a set of parameter changes with `check(overrides)`, as an on-set callback.

    Returns
    -------
    SetParametersResult
        Refused, with a reason naming the values and the rule, if `check`
        raises; `faults['rejected_parameters']` then counts one more.

    """
    if not overrides:
        return SetParametersResult(successful=True)
    try:
        check(overrides)
    except (DobServoError, TypeError, ValueError) as error:
        faults['rejected_parameters'] += 1
        changes = ', '.join(f'{k}={v}' for k, v in overrides.items())
        return SetParametersResult(successful=False, reason=f'rejected {changes}: {error}')
    return SetParametersResult(successful=True)


def parameter_value(parameter):
    """Return a Parameter's Python value (arrays as lists)."""
    value = parameter.value
    if parameter.type_ in (ParameterType.PARAMETER_DOUBLE_ARRAY,
                           ParameterType.PARAMETER_INTEGER_ARRAY,
                           ParameterType.PARAMETER_STRING_ARRAY):
        return list(value)
    return value


def command_line_rules(argv, node_name):
    """
    Return the params files and the ``-p`` rules of `argv` that apply to `node_name`.

    Returns
    -------
    files : list of str
        The ``--params-file`` paths, in order.
    rules : dict
        ``{name: value}`` of ``-p NAME:=VALUE`` (and ``-p NODE:NAME:=VALUE`` for this
        node), the values read as YAML, as rcl does.

    """
    files, rules = [], {}
    for flag, arg in zip(argv, argv[1:]):
        if flag == '--params-file':
            files.append(arg)
        elif flag in ('-p', '--param') and ':=' in arg:
            name, _, text = arg.partition(':=')
            node, _, name = name.rpartition(':')
            if node and node.strip('/').rsplit('/', 1)[-1] != node_name:
                continue
            try:
                rules[name] = yaml.safe_load(text)
            except yaml.YAMLError:
                rules[name] = text
    return files, rules


def start_up_aliases(node, argv, values):
    """
    Set each aliased parameter and its partner alike from the start-up arguments.

    `values` (``{name: value}`` after the declaration) is updated and returned.
    The later source (params file, then ``-p``) wins; one that sets a name and
    its alias to different values raises ConfigError naming both.
    """
    files, rules = command_line_rules(list(argv), node.get_name())
    wanted = controller_aliases(files, rules)
    changes = {name: value for name, value in wanted.items()
               if name in values and values[name] != value}
    if changes:
        node.set_parameters([RclpyParameter(name, value=value)
                             for name, value in changes.items()])
        values.update(changes)
    return values


def alias_parameter_sets(parameters):
    """
    Pre-set callback: add each aliased parameter's partner, alike, to a set.

    A set giving both names different values is left as it is, for the on-set
    callback to refuse with both values.
    """
    given = {p.name: p for p in parameters}
    try:
        mirrored = mirror_aliases({name: parameter_value(p) for name, p in given.items()})
    except ConfigError:
        return list(parameters)
    extra = [RclpyParameter(name, given[partner].type_, given[partner].value)
             for name, partner in _partners(given, mirrored)]
    return list(parameters) + extra


def _partners(given, mirrored):
    """Yield (name added, the given name it mirrors) of `mirrored`."""
    for name in mirrored:
        if name in given:
            continue
        partner = CONTROLLER_ALIASES.get(name) or next(
            alias for alias, ours in CONTROLLER_ALIASES.items() if ours == name)
        yield name, partner
