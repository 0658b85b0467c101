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
Bags written from offline simulator results, without ROS.

Used by the report tests and the benchmark: a :class:`SimResult` becomes a bag
with ``/servo/controller_state`` and ``/servo/plant_state`` (the topics the
report reads), in the layout of ``docs/DESIGN.md``, log time = step time.
"""

import os

from dob_servo.bag.plant_stats import encode_plant_stats, PLANT_STATS_RECORD
from dob_servo.bag.recorded_params import encode_parameters, PARAMETERS_RECORD
from dob_servo.bag.writer import BagWriter
from dob_servo.core.config import CONTROLLER_VARIANTS, EXPERIMENTS, paper_experiment
from dob_servo.core.simulate import simulate
from dob_servo.wire import topics
from dob_servo.wire.cdr import encode_float64_multi_array
import numpy as np

__all__ = ['controller_rows', 'plant_rows', 'write_paper_bags', 'write_result_bag']


def controller_rows(result):
    """Return the controller-state rows of a SimResult, shape (n, 13)."""
    return np.column_stack((result.t, result.r, result.y, result.error, result.u_r, result.p,
                            result.i, result.d_term, result.delta, result.u,
                            result.dob_enabled, result.saturated, result.supervisor_fault))


def plant_rows(result, command_age_steps=0):
    """
    Return the plant-state rows of a SimResult, shape (n, 8) (velocity recorded as 0).

    Each command stamped `command_age_steps` steps before the step that applies
    it: ``command_t`` = t - age dt (0: its own step, as in lockstep).
    """
    zeros = np.zeros_like(result.t)
    dt = float(np.median(np.diff(result.t))) if result.t.size > 1 else 0.0
    return np.column_stack((result.t, result.y_true, result.y, zeros, result.u, result.d,
                            result.u + result.d, result.t - command_age_steps * dt))


def write_result_bag(result, path, compression='zstd', parameters=None, plant_stats=None,
                     fields=(topics.CONTROLLER_STATE_FIELDS, topics.PLANT_STATE_FIELDS),
                     command_age_steps=0, **writer_options):
    """
    Write a simulated run as a bag directory.

    Parameters
    ----------
    result : SimResult
        From :func:`dob_servo.core.simulate.simulate`.
    path : str
        Bag directory to create.
    compression : {'zstd', 'lz4', 'none'}
        MCAP chunk compression.
    parameters : dict, optional
        ``{node: {parameter: value}}`` (node names without the slash, as
        :func:`dob_servo.core.config.merge_params_files` gives them), stored as
        the recorder stores the nodes' parameters; none by default.
    plant_stats : dict, optional
        ``{kind: statistics}``, stored as the recorder stores the realtime
        plant's statistics (:mod:`dob_servo.bag.plant_stats`); none by default.
    fields : (sequence of str, sequence of str)
        The names in the controller and the plant states' labels, in the
        current layouts' order (another spelling writes a bag as older code did).
    command_age_steps : int
        The command age the plant states say (``command_t`` = t - age dt).
    **writer_options
        More :class:`~dob_servo.bag.writer.BagWriter` options, e.g.
        ``max_bag_size`` (bytes) or ``max_bag_duration`` (s) for a split bag.

    """
    c_label, p_label = (','.join(names) for names in fields)
    with BagWriter(path, compression=compression, **writer_options) as bag:
        cid = bag.add_topic(topics.CONTROLLER_STATE, topics.MULTI_ARRAY_TYPE)
        pid = bag.add_topic(topics.PLANT_STATE, topics.MULTI_ARRAY_TYPE)
        batch = []
        stamps = np.rint(result.t * 1e9).astype(np.int64)
        for stamp, c_row, p_row in zip(stamps.tolist(), controller_rows(result),
                                       plant_rows(result, command_age_steps)):
            batch.append((cid, stamp, encode_float64_multi_array(c_label, c_row), stamp))
            batch.append((pid, stamp + 1, encode_float64_multi_array(p_label, p_row), stamp))
        bag.write_many(batch)
        if parameters is not None:
            bag.add_metadata(PARAMETERS_RECORD, encode_parameters(
                {f'/{node}': params for node, params in parameters.items()}, {}))
        if plant_stats is not None:
            bag.add_metadata(PLANT_STATS_RECORD, encode_plant_stats(plant_stats))


def write_paper_bags(out, compression='zstd'):
    """
    Simulate the paper's six runs offline and write them as ``out/<experiment>/<variant>``.

    Returns
    -------
    dict
        ``{(experiment, variant): SimResult}``.

    """
    results = {}
    for experiment in EXPERIMENTS:
        for variant in CONTROLLER_VARIANTS:
            result = simulate(paper_experiment(experiment, variant))
            os.makedirs(os.path.join(out, experiment), exist_ok=True)
            write_result_bag(result, os.path.join(out, experiment, variant), compression)
            results[(experiment, variant)] = result
    return results
