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
Offline report of recorded servo runs (the ``report`` executable).

Modules
-------
runs
    Runs read from bags (``bag.series.load_states``): controller and plant
    state joined on the step index.
signals
    Recognition of the reference and disturbance (none, step, sine).
models
    The configured models P, C, Pn, Q (params files).
sections
    Metrics of each run and the whole report data (``build``, ``json_safe``).
predictions
    Continuous-time prediction of each run's output.
comparison
    Runs with the DOB against runs without (attenuation ratios).
robustness
    Robust stability (eq. 12) and the Bode figure's data.
paper
    The paper's claims against the prediction and the measured values.
figures
    The PNG figures (matplotlib, Agg backend).
markdown
    ``report.md`` and the terminal summary.
synthetic
    Bags written from offline simulator results (tests, benchmark).
cli
    ``report BAG... --out DIR`` and ``report --paper OUT --out OUT``.

"""

__all__: list[str] = []
