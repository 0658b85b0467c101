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

"""Params values of the wrong type are named with the type got and wanted (issue 19 req 4)."""

from dob_servo.core.param_tables import CONTROLLER_PARAMETERS, PLANT_PARAMETERS, wrong_types


def test_wrong_types_name_key_got_and_wanted():
    errors = wrong_types([CONTROLLER_PARAMETERS], {
        'kp': 'eight', 'ki': 40, 'dob.enabled': 1, 'nominal.den': [0.0254, 1],
        'kd': 0.2, 'dob.order': 2, 'mode': 'lockstep', 'nominal.num': [1.53], 'no_such': 'x'})
    assert errors == [
        "kp has the wrong type: got a string ('eight'), wants a double",
        'ki has the wrong type: got an integer (40), wants a double (write 40.0)',
        'dob.enabled has the wrong type: got an integer (1), wants a bool',
        'nominal.den has the wrong type: got a list of mixed types ([0.0254, 1]), wants a '
        'list of doubles'], f'type errors: {errors}'


def test_first_table_with_the_name_decides():
    assert wrong_types([PLANT_PARAMETERS, CONTROLLER_PARAMETERS], {'duration': 2.0}) == [], \
        'a double duration is refused'
    assert wrong_types([PLANT_PARAMETERS], {'command_delay': 2.0}) == [
        'command_delay has the wrong type: got a double (2.0), wants an integer'], \
        'a double for the integer command_delay is not named'
