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
DOB design over a grid of Q filters, every number from the sampled loop with its delay.

A candidate is a Q filter (tau, N, r of eq. 5) and a DOB structure
(``commanded`` or ``applied``) on top of a base controller (PID gains, Pn,
sample time, discretisation). For each candidate and each constant command
delay 0..D (:class:`~dob_servo.core.loop_response.LoopResponse` of the loop
model :mod:`dob_servo.core.loop_model`, whose Phi is the one the controller's
check builds):

- ``spectral_radius``: for the controller's model-error set Pn, Pn x M, Pn / M
  (``stability.model_error_set``), by delay; ``stable`` is true only if every
  one is below 1 - ``stability.STABILITY_TOLERANCE`` at every delay;
- ``plant_spectral_radius``: the same for the plant model P (the one
  ``dob-servo simulate`` runs), by delay;
- ``attenuation``: per frequency f, by delay, |T_yd| of the PID alone over
  |T_yd| of the candidate, both with P on the sampled loop at that delay
  (T_yd: input disturbance d to position y; None where either loop is unstable);
- ``noise_gain``: the H2 norm from a white measurement noise on y to u with P
  at delay 0 (V/rad: rms u per rms noise), ``noise_gain_by_delay`` for each delay;
- ``delta_q_hinf`` and ``small_gain``: ||Delta Q||_inf of eq. (12), Delta = P/Pn - 1,
  and whether it is <= 1 (sufficient, not necessary, for the continuous loop);
- gain and phase margins of the loop gain at the plant's input, with P, by delay
  (``loop_response.margins``).

The rule for ``recommended`` (:func:`recommend`):

1. eligible: ``stable`` (Pn, Pn x M, Pn / M at every delay 0..D), the plant model
   stable at every delay too with a phase margin of at least the minimum (30 deg
   by default: the model-error set bounds the gain, not the damping), and
   ``noise_gain`` <= the bound (by default the noise gain of the base design
   itself: no noisier than the design in use);
2. among them the largest worst-case attenuation over delays 0..D at the first
   frequency; a tie goes to the smaller noise gain;
3. it must pass the controller's own check (``stability.check_design_stability``
   at every delay 0..D with margin M) and simulate's (``check_sampled_stability``
   with P); a candidate either refuses is skipped, with the reason.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .errors import ConfigError, DobServoError
from .loop_response import LoopResponse, margin_grid, margins
from .robust import hinf_norm_delta_q
from .settings import ControllerConfig
from .stability import (check_design_stability, check_sampled_stability, model_error_set,
                        STABILITY_TOLERANCE)
from .xferfcn import TransferFunction

__all__ = ['Candidate', 'CandidateResult', 'DEFAULT_MIN_PHASE_MARGIN', 'design', 'DesignResult',
           'frequency_key', 'recommend', 'SET_NAMES']

#: Keys of ``CandidateResult.spectral_radius``: Pn, Pn x M, Pn / M.
SET_NAMES = ('Pn', 'Pn*M', 'Pn/M')
#: Smallest phase margin (deg) of a recommended design, with P at every delay.
DEFAULT_MIN_PHASE_MARGIN = 30.0


@dataclass(frozen=True)
class Candidate:
    """
    One design of the grid.

    Attributes
    ----------
    tau : float
        Q filter time constant (s).
    order, relative_degree : int
        N and r of the Umeno-Hori filter, eq. (5).
    dob_input : {'commanded', 'applied'}
        The DOB structure.

    """

    tau: float
    order: int
    relative_degree: int
    dob_input: str

    def config(self, base: ControllerConfig) -> ControllerConfig:
        """Return `base` with this Q filter and structure, the DOB on (validated)."""
        prediction = base.dob_prediction_steps if self.dob_input == 'applied' else 0.0
        return base.with_changes(dob_enabled=True, dob_tau=float(self.tau),
                                 dob_order=int(self.order),
                                 dob_relative_degree=int(self.relative_degree),
                                 dob_input=self.dob_input, dob_prediction_steps=prediction)


Radii = List[float]


@dataclass
class CandidateResult:
    """
    The figures of one candidate; lists are indexed by delay 0..D (steps).

    Attributes
    ----------
    candidate : Candidate
    spectral_radius : dict of str to list of float
        For ``SET_NAMES`` (Pn, Pn x M, Pn / M).
    plant_spectral_radius : list of float
        With the plant model P.
    stable : bool
        Every nominal radius < 1 - STABILITY_TOLERANCE at every delay.
    plant_stable : bool
        The same for ``plant_spectral_radius``.
    attenuation : dict of str to list of (float or None)
        By frequency (Hz, as text); None where the loop (or the PID alone) is unstable.
    noise_gain : float or None
        H2 norm from measurement noise to u at delay 0 with P (V/rad).
    noise_gain_by_delay : list of (float or None)
    delta_q_hinf, delta_q_peak_hz : float
        ||Delta Q||_inf of eq. (12) and its frequency (Hz).
    small_gain : bool
        ||Delta Q||_inf <= 1.
    margins : dict of str to list of float
        ``loop_response.margins`` with P, by delay (NaN where unstable).
    refused : str
        Why the controller's or simulate's check refused it, '' if not asked or passed.

    """

    candidate: Candidate
    spectral_radius: Dict[str, Radii]
    plant_spectral_radius: Radii
    stable: bool
    plant_stable: bool
    attenuation: Dict[str, List[Optional[float]]]
    noise_gain: Optional[float]
    noise_gain_by_delay: List[Optional[float]]
    delta_q_hinf: float
    delta_q_peak_hz: float
    small_gain: bool
    margins: Dict[str, List[float]]
    refused: str = ''

    def worst_attenuation(self, frequency: str) -> Optional[float]:
        """Return the smallest attenuation over the delays at `frequency` (None: unstable)."""
        values = self.attenuation[frequency]
        return None if any(v is None for v in values) else min(values)  # type: ignore

    def as_dict(self) -> Dict[str, Any]:
        """Return the JSON object (``tau``, ``order``, ``relative_degree``, ``input``, ...)."""
        c = self.candidate
        out: Dict[str, Any] = {
            'tau': c.tau, 'order': c.order, 'relative_degree': c.relative_degree,
            'input': c.dob_input, 'spectral_radius': self.spectral_radius,
            'plant_spectral_radius': self.plant_spectral_radius, 'stable': self.stable,
            'plant_stable': self.plant_stable, 'attenuation': self.attenuation,
            'noise_gain': self.noise_gain, 'noise_gain_by_delay': self.noise_gain_by_delay,
            'delta_q_hinf': _finite_or_none(self.delta_q_hinf),
            'delta_q_peak_hz': _finite_or_none(self.delta_q_peak_hz),
            'small_gain': self.small_gain,
        }
        out.update({name: [_finite_or_none(v) for v in values]
                    for name, values in self.margins.items()})
        if self.refused:
            out['refused'] = self.refused
        return out


def _finite_or_none(value: float) -> Optional[float]:
    """Return `value`, None for NaN or inf (strict JSON has neither)."""
    return float(value) if math.isfinite(value) else None


@dataclass
class DesignResult:
    """
    The grid's figures and the recommendation.

    Attributes
    ----------
    candidates : list of CandidateResult
    recommended : CandidateResult or None
    reason : str
        Why it was chosen, or why none was.
    delay_max : int
    margin : float
        M of Pn x M, Pn / M.
    frequencies_hz : list of float
    noise_bound : float
        The noise-gain bound the rule used (V/rad; inf: none).
    min_phase_margin : float
        The phase margin the rule asked for (deg).
    pid_attenuation_reference : dict of str to list of (float or None)
        |T_yd| of the PID alone with P (rad/V), by frequency and delay.

    """

    candidates: List[CandidateResult]
    recommended: Optional[CandidateResult]
    reason: str
    delay_max: int
    margin: float
    frequencies_hz: List[float]
    noise_bound: float
    min_phase_margin: float
    pid_attenuation_reference: Dict[str, List[Optional[float]]] = field(default_factory=dict)


def frequency_key(frequency_hz: float) -> str:
    """Return the JSON key of a frequency (Hz): ``'1.0'``, ``'2.5'``."""
    return repr(float(frequency_hz))


def _pid_responses(base: ControllerConfig, plant: TransferFunction, delays: range,
                   frequencies: Sequence[float]) -> List[Optional[np.ndarray]]:
    """Return |T_yd| of the PID alone with P per delay (None: unstable)."""
    pid = base.with_changes(dob_enabled=False)
    out: List[Optional[np.ndarray]] = []
    for delay in delays:
        loop = LoopResponse.of(pid, plant, delay)
        out.append(np.abs(loop.response(frequencies, 'y', 'd')) if loop.is_stable() else None)
    return out


def _evaluate(candidate: Candidate, base: ControllerConfig, plant_model: TransferFunction,
              delays: range, margin: float, frequencies: Sequence[float],
              pid: List[Optional[np.ndarray]]) -> CandidateResult:
    config = candidate.config(base)
    nominal_set = model_error_set(config.nominal(), margin)
    radii: Dict[str, Radii] = {name: [] for name in SET_NAMES}
    plant_radii: Radii = []
    keys = [frequency_key(f) for f in frequencies]
    attenuation: Dict[str, List[Optional[float]]] = {key: [] for key in keys}
    noise: List[Optional[float]] = []
    margin_lists: Dict[str, List[float]] = {}
    for delay in delays:
        nominal_radii = [LoopResponse.of(config, model, delay).spectral_radius()
                         for model in nominal_set]
        for name, index in zip(SET_NAMES, (0, 1, 2)):
            radii[name].append(nominal_radii[min(index, len(nominal_radii) - 1)])
        loop = LoopResponse.of(config, plant_model, delay)
        plant_radii.append(loop.spectral_radius())
        stable = loop.is_stable()
        reference = pid[delay]
        response = np.abs(loop.response(frequencies, 'y', 'd')) if stable else None
        for i, key in enumerate(keys):
            attenuation[key].append(float(reference[i] / response[i])
                                    if reference is not None and response is not None
                                    else None)
        gain = loop.h2_norm('u', 'zeta')
        noise.append(gain if math.isfinite(gain) else None)
        for name, value in margins(loop, margin_grid(base.sample_time, delay)).items():
            margin_lists.setdefault(name, []).append(value)
    limit = 1.0 - STABILITY_TOLERANCE
    peak = hinf_norm_delta_q(plant_model, config.nominal(), config.q_filter())
    return CandidateResult(
        candidate, radii, plant_radii,
        stable=all(r < limit for values in radii.values() for r in values),
        plant_stable=all(r < limit for r in plant_radii), attenuation=attenuation,
        noise_gain=noise[0], noise_gain_by_delay=noise, delta_q_hinf=float(peak.norm),
        delta_q_peak_hz=float(peak.omega / (2.0 * math.pi)),
        small_gain=bool(peak.norm <= 1.0), margins=margin_lists)


def _base_noise_gain(base: ControllerConfig, plant_model: TransferFunction) -> float:
    """Return the base design's noise gain with P at delay 0 (inf: DOB off or unstable)."""
    if not base.dob_enabled:
        return math.inf
    return LoopResponse.of(base, plant_model, 0).h2_norm('u', 'zeta')


def design(base: ControllerConfig, plant: TransferFunction, candidates: Sequence[Candidate],
           delay_max: int = 2, margin: float = 1.25,
           frequencies_hz: Sequence[float] = (1.0,),
           max_noise_gain: Optional[float] = None,
           min_phase_margin: float = DEFAULT_MIN_PHASE_MARGIN) -> DesignResult:
    """
    Evaluate every candidate on the sampled loop and recommend one (module docstring).

    Parameters
    ----------
    base : ControllerConfig
        PID, Pn, sample time and discretisation the candidates share.
    plant : TransferFunction
        The plant model P (rad/V) of the params files.
    candidates : sequence of Candidate
        The grid.
    delay_max : int
        D: delays 0..D (steps).
    margin : float
        M >= 1 of the model-error set Pn, Pn x M, Pn / M.
    frequencies_hz : sequence of float
        Disturbance frequencies (Hz) of the attenuation; the first ranks.
    max_noise_gain : float, optional
        Noise-gain bound (V/rad); None: the base design's own (inf if its DOB is off).
    min_phase_margin : float
        Smallest phase margin (deg) with the plant model at every delay.

    Returns
    -------
    DesignResult

    Raises
    ------
    ConfigError
        A bad delay, margin, frequency or candidate (naming it).

    """
    if isinstance(delay_max, bool) or int(delay_max) != delay_max or not 0 <= delay_max <= 100:
        raise ConfigError(f'--delay-max must be an integer in 0..100 steps, got {delay_max!r}')
    model_error_set(base.nominal(), margin)
    if not candidates:
        raise ConfigError('no candidates to design from')
    base = base.validate()
    nyquist = 0.5 / base.sample_time
    frequencies = [float(f) for f in frequencies_hz]
    if not frequencies or not all(0.0 < f < nyquist for f in frequencies):
        raise ConfigError(f'--freq must be frequencies in (0, {nyquist:g}) Hz (below Nyquist at '
                          f'sample_time {base.sample_time:g} s), got {frequencies}')
    delays = range(int(delay_max) + 1)
    pid = _pid_responses(base, plant, delays, frequencies)
    results = []
    for candidate in candidates:
        try:
            results.append(_evaluate(candidate, base, plant, delays, margin, frequencies, pid))
        except ConfigError as error:
            raise ConfigError(f'candidate tau={candidate.tau:g} s, N/r={candidate.order}/'
                              f'{candidate.relative_degree}: {error}') from None
    if max_noise_gain is None:
        bound = _base_noise_gain(base, plant)
        source = ("the params files' own design" if math.isfinite(bound)
                  else "none: the params files' design has no stable DOB")
    else:
        bound = float(max_noise_gain)
        source = 'given'
    recommended, reason = recommend(results, base, plant, int(delay_max), margin,
                                    frequency_key(frequencies[0]), bound, source,
                                    min_phase_margin)
    reference = {frequency_key(f): [None if r is None else float(r[i]) for r in pid]
                 for i, f in enumerate(frequencies)}
    return DesignResult(results, recommended, reason, int(delay_max), float(margin),
                        frequencies, bound, float(min_phase_margin), reference)


def recommend(results: Sequence[CandidateResult], base: ControllerConfig,
              plant: TransferFunction, delay_max: int, margin: float, frequency: str,
              noise_bound: float, bound_source: str = 'given',
              min_phase_margin: float = DEFAULT_MIN_PHASE_MARGIN
              ) -> Tuple[Optional[CandidateResult], str]:
    """
    Pick the candidate of the module docstring's rule; return it (or None) and why.

    Candidates the controller's or simulate's check refuses get ``refused`` set.
    """
    bound_text = (f'noise gain <= {noise_bound:.4g} V/rad ({bound_source})'
                  if math.isfinite(noise_bound) else 'no noise-gain bound')
    stable = [r for r in results if r.stable and r.plant_stable]
    damped = [r for r in stable if min(r.margins['phase_margin_deg']) >= min_phase_margin]
    eligible = [r for r in damped if r.noise_gain is not None
                and r.noise_gain <= noise_bound * (1.0 + 1e-9)]
    ranked = sorted(eligible, key=lambda r: (-(r.worst_attenuation(frequency) or 0.0),
                                             r.noise_gain))
    skipped = []
    for result in ranked:
        config = result.candidate.config(base)
        try:
            for delay in range(delay_max + 1):
                check_design_stability(config, delay, margin)
                check_sampled_stability(config, delay, plant)
        except DobServoError as error:
            result.refused = str(error)
            skipped.append(result)
            continue
        c = result.candidate
        reason = (f'tau={c.tau:g} s, N/r={c.order}/{c.relative_degree}, input {c.dob_input}: '
                  f'the largest worst-case attenuation at {frequency} Hz over delays '
                  f'0..{delay_max} ({result.worst_attenuation(frequency):.4g}x) among the '
                  f'{len(eligible)} of {len(results)} candidates whose sampled loop is stable '
                  f'for Pn, Pn x {margin:g}, Pn / {margin:g} and the plant model at every delay '
                  f'0..{delay_max}, a phase margin >= {min_phase_margin:g} deg there and '
                  f'{bound_text}')
        if skipped:
            reason += f'; {len(skipped)} better one(s) refused by the controller check'
        return result, reason
    why = (f'no candidate: {len(stable)} of {len(results)} are stable for Pn, Pn x {margin:g}, '
           f'Pn / {margin:g} and the plant model at every delay 0..{delay_max}, '
           f'{len(damped)} of them with a phase margin >= {min_phase_margin:g} deg, '
           f'{len(eligible)} of those with {bound_text}')
    if skipped:
        why += f', {len(skipped)} refused by the controller check'
    return None, why + (' (widen --tau, lower --delay-max or --margin, raise --max-noise-gain '
                        'or lower --min-phase-margin)')
