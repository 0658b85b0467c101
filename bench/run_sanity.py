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
The sanity fields of one recorded realtime run, from its bag, plant stats and log.

A figure from a run is only as good as the run: :func:`run_sanity` keeps what
shows whether the run did what it was meant to do, so ``bench/tables.py`` can
refuse it (its plausibility rules). Fields:

- ``disturbance_amplitude_V``: the 1-Hz amplitude of the disturbance the plant
  applied (``/servo/plant_state`` ``d``), fitted over the same window as y, and
  ``disturbance_expected_V`` (the experiment's amplitude);
- ``plant_states``, ``controller_states``, ``steps`` (applied by the plant) and
  ``steps_expected`` (duration / sample time);
- ``amplitude_rad`` (y at 1 Hz), ``fit_residual_rad`` (RMS of y minus the fit),
  ``max_abs_y_rad`` (whole run);
- ``plant_faults`` (the plant's counters: watchdog, stale, rejected inputs;
  steps without a command; missed and lost periods) and ``controller_faults``
  (its closing summary's counters, saturated steps and supervisor trips from its
  states).
"""

import ast
import math
import re

__all__ = ['controller_summary_faults', 'run_sanity']

_SUMMARY = re.compile(r'^\[controller\] \d+ steps; faults (\{.*?\})')


def controller_summary_faults(log_text):
    """Return the controller's fault counters from its closing line in `log_text`, or None."""
    for line in log_text.splitlines():
        match = _SUMMARY.match(line.strip())
        if match:
            return ast.literal_eval(match.group(1))
    return None


def run_sanity(bag_dir, stats, log_text, frequency_hz, t_min, disturbance_expected_v,
               steps_expected):
    """
    Return the sanity fields of one run (see the module docstring).

    Parameters
    ----------
    bag_dir : str
        The run's bag.
    stats : dict
        The plant's statistics (its ``stats_file``).
    log_text : str
        The nodes' output (``OUT.log``).
    frequency_hz : float
        The disturbance frequency (Hz).
    t_min : float
        Start of the fit window (s).
    disturbance_expected_v : float
        The amplitude the disturbance node was given (V).
    steps_expected : int
        Steps of the experiment (duration / sample time).

    Returns
    -------
    dict
        JSON-able; see the module docstring.

    Raises
    ------
    dob_servo.core.errors.DobServoError
        If the bag is unreadable or its plant states end before the fit window.

    """
    import numpy as np
    from dob_servo.bag.series import load_run
    from dob_servo.core.metrics import fit_sine
    from dob_servo.core.errors import ConfigError
    run = load_run(bag_dir)
    plant, controller = run.plant, run.controller
    end = float(plant['t'][-1]) if len(plant['t']) else math.nan
    if not end >= t_min + 1.0 / frequency_hz:
        raise ConfigError(f"the bag's {len(plant['t'])} plant states (of {stats.get('steps')} "
                          f'steps) end at {end:.3f} s, before a whole period after {t_min} s')
    y_fit = fit_sine(plant['t'], plant['y_true'], frequency_hz, t_min=t_min)
    d_fit = fit_sine(plant['t'], plant['d'], frequency_hz, t_min=t_min)
    faults = dict(stats.get('faults', {}))
    for key in ('steps_without_command', 'missed_periods', 'lost_periods',
                'skipped_deadlines'):
        faults[key] = stats.get(key)
    controller_faults = controller_summary_faults(log_text) or {}
    if len(controller.get('t', ())):
        controller_faults['saturated_steps'] = int(np.sum(controller['saturated'] > 0))
        controller_faults['supervisor_fault_max'] = int(np.max(controller['supervisor_fault']))
    return {
        'amplitude_rad': y_fit.amplitude,
        'fit_residual_rad': y_fit.residual_rms,
        'fit_window_s': [y_fit.start, y_fit.end],
        'max_abs_y_rad': float(np.max(np.abs(plant['y_true']))),
        'disturbance_amplitude_V': d_fit.amplitude,
        'disturbance_expected_V': disturbance_expected_v,
        'plant_states': int(len(plant['t'])),
        'controller_states': int(len(controller.get('t', ()))),
        'steps': stats.get('steps'),
        'steps_expected': steps_expected,
        'plant_faults': faults,
        'controller_faults': controller_faults,
    }
