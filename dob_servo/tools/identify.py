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
``dob-servo identify BAG``: fit the nominal model Pn(s) of one joint from a recorded run.

Reads the joint's position and input (:mod:`dob_servo.bag.joint_record`),
fits ``K / (s (T s + 1))`` (or one order higher) by output error
(:mod:`dob_servo.core.identify`), prints the model and the evidence of the
fit, and writes them as JSON (``--json``) and as a params file the
controller loads as it is (``--params-out``). A bad bag, a missing joint, no
input or too little excitation is one line on stderr and exit code 2.
"""

import argparse
import json
import sys
from typing import Optional, Sequence

from dob_servo.bag.errors import BagError
from dob_servo.bag.joint_record import read_joint_record
from dob_servo.core.errors import DobServoError
from dob_servo.core.identify import fit_nominal_model, IdentifiedModel
from dob_servo.tools.output import write_new

__all__ = ['main', 'params_text']

PROG = 'dob-servo identify'


def params_text(model: IdentifiedModel, source: str) -> str:
    """
    Return a params file setting the controller's ``nominal.num`` / ``nominal.den``.

    Parameters
    ----------
    model : IdentifiedModel
        The fit.
    source : str
        What it was identified from, for the file's comment.

    Returns
    -------
    str
        YAML for ``controller --ros-args --params-file``.

    """
    shape = 'K / (s (T s + 1))' if len(model.time_constants) == 1 else \
        'K / (s (T1 s + 1) (T2 s + 1))'
    return (f'# Pn(s) = {shape} identified by {PROG} from {source}\n'
            f'# (nrmse {model.nrmse:.3g}, {model.samples} samples, input band '
            f'{model.excited_band_hz[0]:.3g}-{model.excited_band_hz[1]:.3g} Hz)\n'
            '/**/controller:\n'
            '  ros__parameters:\n'
            f'    nominal.num: {json.dumps(model.num)}\n'
            f'    nominal.den: {json.dumps(model.den)}\n')


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``dob-servo identify``; return the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` if None.

    Returns
    -------
    int
        0 on success, 2 for bad arguments or a record that cannot be identified.

    """
    parser = argparse.ArgumentParser(
        prog=PROG, description='Fit Pn(s) = K / (s (T s + 1)) of one joint from a bag, by '
        'output error (right on quantised, closed-loop data).')
    parser.add_argument('bag', help='bag directory or .mcap file (split bags too)')
    parser.add_argument('--joint', help='joint name (required for multi-joint joint states)')
    parser.add_argument('--joint-states', metavar='TOPIC',
                        help='JointState topic (default /joint_states)')
    parser.add_argument('--command-topic', metavar='TOPIC',
                        help='command topic, used when the joint states carry no effort: '
                        'a JointState or a one-element Float64MultiArray '
                        '(default /servo/command)')
    parser.add_argument('--order', type=int, choices=(2, 3), default=2,
                        help='model order: 2 = K/(s(Ts+1)), 3 = one more lag')
    parser.add_argument('--start', type=float, default=0.0, help='window start (s)')
    parser.add_argument('--end', type=float, default=None, help='window end (s)')
    parser.add_argument('--json', metavar='FILE', help='write the model and the fit as JSON')
    parser.add_argument('--params-out', metavar='FILE',
                        help='write nominal.num/den as a params file for the controller')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace existing --json / --params-out files')
    args = parser.parse_args(argv)
    try:
        record = read_joint_record(args.bag, joint=args.joint, command_topic=args.command_topic,
                                   start=args.start, end=args.end,
                                   joint_states_topic=args.joint_states)
        model = fit_nominal_model(record.y, record.u, record.dt, order=args.order)
        result = model.as_dict()
        result.update({'joint': record.joint, 'input': record.input_source,
                       'sample_time': record.dt, 'bag': args.bag,
                       'window_s': [float(record.t[0]), float(record.t[-1])]})
        if args.json:
            write_new(args.json, json.dumps(result, indent=2) + '\n', args.overwrite)
        if args.params_out:
            write_new(args.params_out, params_text(model, args.bag), args.overwrite)
    except (BagError, DobServoError, OSError) as error:
        print(f'{PROG}: error: {error}', file=sys.stderr)
        return 2
    tcs = ', '.join(f'{tc:.6g}' for tc in model.time_constants)
    lags = ' '.join(f'({tc:.6g} s + 1)' for tc in model.time_constants)
    print(f'{PROG}: Pn(s) = {model.gain:.6g} / (s {lags})  K = {model.gain:.6g} rad/(V s),'
          f' T = {tcs} s')
    print(f'  nominal.num: {model.num}\n  nominal.den: {model.den}')
    delay = f'delay {model.delay_steps} samples'
    if model.delay_steps < 0:
        # An effort state stamped t_k reports the input applied over the period before t_k.
        delay += ' (the input is stamped at the end of the period it was applied)'
    print(f'  fit: nrmse {model.nrmse:.3g}, {model.samples} samples at {record.dt:.6g} s, '
          f'{delay}, input {record.input_source}, band '
          f'{model.excited_band_hz[0]:.3g}-{model.excited_band_hz[1]:.3g} Hz, relative '
          f'errors {model.relative_errors}')
    return 0
