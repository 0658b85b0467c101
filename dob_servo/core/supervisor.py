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
The controller's supervisor: catch a loop going wrong long before infinity.

:class:`~dob_servo.core.controller.ServoController` shows it every step. Two
stages, each a latched fault (cleared only by :meth:`Supervisor.clear`, which
the controller calls on a re-arm: ``dob.enabled`` set again)::

    DOB_OFF (1)  the DOB loop diverges: the controller switches the DOB off,
                 bumplessly (the PID integral takes over the estimate in use)
    HOLD (2)     the loop still diverges with the DOB off: the command is held
                 at 0 V (for the servo, an integrating plant, 0 V lets the axis
                 coast to rest; the last command would keep driving it away)

Stage 1 trips (DOB on only) on either test:

- **growth of the DOB correction**: the peak of |delta_k - delta_k-1| over
  each window of ``window`` steps has grown by more than ``growth_ratio``
  from one window to the next, ``growth_windows`` times in a row, and is
  above ``delta_step_floor`` (V per step). The first difference removes the
  slow part of delta (the real disturbance); what is left grows only when
  the inner loop is unstable. A DOB that diverges through a command delay
  does so at its bandwidth: the paper's design with 3 steps of delay grows
  by 1.0676 per step (spectral radius) at 70 Hz, about 3.7x per 20-step
  window, and is caught at 0.07 s with |y| < 1e-2 rad; 2 steps (1.0154 per
  step, 1.36x per window) is caught too.
- **|delta| > delta_limit** (V): a last-resort bound on the correction.

**The noise floor.** Q Pn^-1 differentiates y twice: white measurement noise
of standard deviation s (rad) reaches delta_k - delta_k-1 as noise of
standard deviation g s, with the design's noise gain
g = ||(1 - z^-1) F||_2 of the DOB's discrete y path F = Q Pn^-1
(:func:`delta_step_noise_gain`; 2.119e4 V/rad for the paper's design, so
1e-4 rad gives 2.1 V per step, above the 1 V floor). A growth test on
noise peaks trips by chance (for independent Gaussian peaks of 10 samples, 4
windows in a row grow by 1.1x once in 1300 windows; a run has 800): before
this floor, 1e-4 rad switched the DOB off in every paper run, as early as
0.31 s. So the peak must also exceed the noise
floor ``NOISE_SIGMAS`` x g x s_hat (6 standard deviations), where s_hat
is the noise of y estimated online from its third difference
(:class:`NoiseLevel`; minimum statistics over 8 blocks of 32 samples, so a
loop that diverges does not raise its own floor for 256 samples). An
encoder's rounding counts as noise while the axis moves (uniform, q /
sqrt(12) = 0.44 mrad for 4096 counts; estimated 0.64 mrad), and its worst
case, ||(1 - z^-1) F||_1 q / 2 = 28 V for 4096 counts, stays below the
floor it gives (81 V). Without noise s_hat is the motion's own third
difference (< 1e-7 rad in the paper's runs) and the floor is
``delta_step_floor``: every trip of a noise-free run is the same step as
before the floor. A loop that diverges by rho per step passes the noise
floor F_n about ln(F_n / F) / ln(rho) steps after it passes
``delta_step_floor`` F (F_n = 13.8 V at 1e-4 rad: 3 steps of delay,
rho = 1.0676, 40 steps; 2 steps, rho = 1.0154, 172 steps; 81 V for 4096
counts: 67 and 287 steps), and the noise it is excited by moves that either
way (measured in ``test/test_supervisor_noise.py``).

The growth tests judge measured samples only: the samples a controller could
not answer, stepped through on a made-up path (``ServoController.step_skipped``),
and the first difference after them are left out, since the path's kinks
are not growth (beside two CPU hogs a restarted controller's gaps of 13 and 7
samples tripped the DOB off). A stall longer than ``QUADRATIC_GAP_MAX``
samples restarts the windows after its path, so windows that grew before a
stall are not continued after it.

Stage 2 trips (DOB off, after stage 1) on |u| > ``command_limit`` (V), or
on the same growth test applied to |y - r| (rad) above ``error_floor``.
Any non-finite delta or u trips at once (DOB off and its filters restarted,
then the hold), so no non-finite command ever leaves the controller.

False alarms (``bench/bench_noise.py``, 8 s runs of the paper's three
experiments with PID + DOB, seeds 0..9): none in 30 runs each with white
noise of 1e-5 and 1e-4 rad, with 4096 counts, and with both. The largest
|delta_k - delta_k-1| after the first 100 steps reached 0.85 of the floor
in use at 1e-4 rad, 0.55 with the encoder, 0.77 with both; at 1e-5 rad,
where the floor is 1.37 V, the sine tracking's own 0.81 V steps plus the
noise passed it once (1.005 of it), without the growth a trip needs.

Defaults, against the paper's three experiments with both controllers and
both DOB structures at 0 and 1 step of delay (``bench``: the offline core):
the largest |delta_k - delta_k-1| is 107 V, a single event (the derivative
kick of the unit step reference, |u| = 386 V at t = 0), which then decays;
among the steadily repeating signals the largest is 0.81 V (sine tracking,
commanded, 1 step). The default floor of 1 V per step and 4 windows of 10
steps growing by 1.1x each (1.46x over 40 ms) are met by neither. The largest
|delta| is 102 V (the same kick, commanded, 1 step of delay; 43 V without
delay; 6.4 V without the kick): the bound of 500 V is 5x that. The largest
|u| is 386 V: the command bound of 1000 V is 2.6x that.
"""

import collections
from dataclasses import dataclass
import math
from typing import Deque, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError
from .lti import DiscreteStateSpace

__all__ = ['delta_step_noise_gain', 'DOB_OFF', 'FAULT_NAMES', 'GrowthDetector', 'HOLD',
           'may_trip', 'NO_FAULT', 'NOISE_SIGMAS', 'NoiseLevel', 'SAFE_COMMAND', 'SCREEN_MARGIN',
           'Supervisor', 'SupervisorLimits']

#: Fault codes (``supervisor_fault`` of ``/servo/controller_state``).
NO_FAULT, DOB_OFF, HOLD = 0, 1, 2
FAULT_NAMES = {NO_FAULT: 'none', DOB_OFF: 'DOB switched off', HOLD: 'command held'}
#: The command held in stage 2 (V).
SAFE_COMMAND = 0.0
#: Standard deviations of the predicted noise of delta_k - delta_k-1 that its growth
#: must exceed (a Gaussian passes 6 sigma once in 5e8 samples).
NOISE_SIGMAS = 6.0
#: Longest impulse response summed by delta_step_noise_gain (steps).
_IMPULSE_STEPS_MAX = 1_000_000
#: may_trip counts a value within this fraction below a bound as reaching it.
SCREEN_MARGIN = 1e-6


def delta_step_noise_gain(y_path: DiscreteStateSpace) -> float:
    """
    Return the l2 norm of (1 - z^-1) F: the noise gain of delta_k - delta_k-1.

    White measurement noise of standard deviation s (rad) on y gives the
    first difference of the DOB's y path F a standard deviation of this gain
    times s (V): the root sum of squares of the first difference of F's
    impulse response, summed until F's slowest pole has decayed by 1e-12.

    Parameters
    ----------
    y_path : DiscreteStateSpace
        F = Q Pn^-1 as the DOB discretises it (V/rad;
        ``DisturbanceObserver.measurement_path``).

    Returns
    -------
    float
        V per rad (2.119e4 for the paper's design: Tustin, tau = 1 ms, dt = 1 ms).

    """
    model = y_path
    a, b, c = model.A, model.B.ravel(), model.C.ravel()
    radius = float(np.max(np.abs(np.linalg.eigvals(a)), initial=0.0))
    steps = _IMPULSE_STEPS_MAX
    if radius < 1.0:
        steps = min(steps, 10 + int(math.ceil(math.log(1e-12) / math.log(max(radius, 1e-12)))))
    response = np.empty(steps + 1)
    response[0] = float(model.D.ravel()[0])
    x = b
    for k in range(1, steps + 1):
        response[k] = float(c @ x)
        x = a @ x
    return float(np.linalg.norm(np.diff(response, prepend=0.0)))


@dataclass(frozen=True)
class SupervisorLimits:
    """
    The supervisor's bounds (defaults: see the module docstring).

    Attributes
    ----------
    enabled : bool
        Run the supervisor.
    delta_limit : float
        Bound on |delta| (V).
    delta_step_floor : float
        Growth of |delta_k - delta_k-1| counts above this (V per step).
    window : int
        Steps per window of the growth test.
    growth_ratio : float
        Growth of a window's peak over the last one that counts (> 1).
    growth_windows : int
        Windows in a row that must grow.
    command_limit : float
        Bound on |u| with the DOB off (V).
    error_floor : float
        Growth of |y - r| with the DOB off counts above this (rad).

    """

    enabled: bool = True
    delta_limit: float = 500.0
    delta_step_floor: float = 1.0
    window: int = 10
    growth_ratio: float = 1.1
    growth_windows: int = 4
    command_limit: float = 1000.0
    error_floor: float = 0.5

    def validate(self) -> 'SupervisorLimits':
        """Raise ConfigError naming a bad value; return self."""
        if self.enabled not in (True, False):
            raise ConfigError(f'supervisor.enabled must be true or false, got {self.enabled!r}')
        for name in ('delta_limit', 'delta_step_floor', 'command_limit', 'error_floor'):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f'supervisor.{name} must be > 0, got {value!r}')
        for name in ('window', 'growth_windows'):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ConfigError(f'supervisor.{name} must be an integer >= 1, got {value!r}')
        ratio = self.growth_ratio
        if isinstance(ratio, bool) or not (isinstance(ratio, (int, float)) and ratio > 1.0
                                           and math.isfinite(ratio)):
            raise ConfigError(f'supervisor.growth_ratio must be > 1 and finite, got {ratio!r}')
        return self


class GrowthDetector:
    """
    Sustained growth of a non-negative signal, window by window.

    Parameters
    ----------
    window : int
        Steps per window.
    ratio : float
        A window grows if its peak exceeds `ratio` times the last window's.
    windows : int
        Growing windows in a row that make a detection.
    floor : float
        The last window's peak must also exceed this (the signal's unit).

    """

    def __init__(self, window: int, ratio: float, windows: int, floor: float) -> None:
        self.window, self.ratio, self.windows, self.floor = int(window), ratio, int(windows), floor
        self.reset()

    def reset(self) -> None:
        """Forget every window."""
        self._count = 0
        self._peak = 0.0
        self._last_peak = math.inf
        self._growing = 0

    def update(self, value: float) -> Optional[float]:
        """Add one sample; return the window peak when growth is detected, else None."""
        self._peak = max(self._peak, value)
        self._count += 1
        if self._count < self.window:
            return None
        peak, last = self._peak, self._last_peak
        self._growing = self._growing + 1 if peak > self.ratio * last else 0
        self._last_peak, self._peak, self._count = peak, 0.0, 0
        if self._growing >= self.windows and peak > self.floor:
            return peak
        return None


class NoiseLevel:
    """
    The white measurement noise of y (rad), estimated online from its third difference.

    The third difference e_k = y_k - 3 y_k-1 + 3 y_k-2 - y_k-3 of white noise of
    standard deviation s has variance 20 s^2, while the servo's own motion
    contributes its jerk times dt^3 (1e-9 s^3 at 1 kHz: 2.5e-7 rad for a 1 Hz,
    1 rad sine). The mean of e^2 is taken over blocks of ``BLOCK`` samples and
    the estimate is the least of the last ``BLOCKS`` blocks (minimum
    statistics), over its mean for white noise (``MIN_BIAS``): a transient (a
    kick, a step of d) raises a block or two and is ignored, and a loop that
    diverges raises the estimate only once every block of the last
    ``BLOCK * BLOCKS`` samples has grown, long after the growth test has seen
    it (a mode growing by rho per step outgrows the
    estimate by rho^(BLOCK * BLOCKS)). An encoder's rounding counts as noise
    while the axis moves (uniform, q / sqrt(12)); at rest it adds nothing to y
    and nothing to delta.
    """

    BLOCK = 32
    BLOCKS = 8
    #: The mean of the least of BLOCKS block means of e^2 over their expectation, for white
    #: Gaussian noise (0.545, 1.2e4 blocks of a Monte-Carlo run); dividing by it makes the
    #: estimate of the variance unbiased.
    MIN_BIAS = 0.545

    def __init__(self) -> None:
        self._blocks: Deque[float] = collections.deque(maxlen=self.BLOCKS)
        self.reset()

    def reset(self) -> None:
        """Forget every sample and block."""
        self._recent: Deque[float] = collections.deque(maxlen=4)
        self._blocks.clear()
        self._sum = 0.0
        self._count = 0
        #: Blocks completed so far.
        self.blocks = 0
        #: The estimate (rad); 0 until the first block is complete.
        self.stddev = 0.0

    def restart_differences(self) -> None:
        """Start the differences afresh (after samples that were not measured)."""
        self._recent.clear()

    def update(self, y: float) -> None:
        """Add the measured position `y` (rad) of the next sample."""
        recent = self._recent
        recent.append(y)
        if len(recent) < 4:
            return
        e = recent[3] - 3.0 * recent[2] + 3.0 * recent[1] - recent[0]
        if not math.isfinite(e):
            self.restart_differences()
            return
        self._sum += e * e
        self._count += 1
        if self._count == self.BLOCK:
            self._blocks.append(self._sum / self.BLOCK)
            self._sum, self._count = 0.0, 0
            self.blocks += 1
            self.stddev = math.sqrt(min(self._blocks) / (20.0 * self.MIN_BIAS))


class Supervisor:
    """
    Watch one controller's loop and latch a fault (module docstring).

    Parameters
    ----------
    limits : SupervisorLimits
    noise_gain : float
        Noise gain of delta_k - delta_k-1 per rad of white noise on y (V/rad,
        :func:`delta_step_noise_gain`); 0 leaves the floor at ``delta_step_floor``.

    Attributes
    ----------
    fault : int
        NO_FAULT, DOB_OFF or HOLD (latched).
    reason : str
        The last trip: which bound, the value, the step.
    noise : NoiseLevel
        The measurement noise estimated from the positions seen.

    """

    def __init__(self, limits: Optional[SupervisorLimits] = None,
                 noise_gain: float = 0.0) -> None:
        self.fault = NO_FAULT
        self.reason = ''
        self.noise_gain = float(noise_gain)
        self.noise = NoiseLevel()
        self.set_limits(limits or SupervisorLimits())

    def set_limits(self, limits: SupervisorLimits) -> None:
        """Use new bounds; a latched fault stays latched."""
        self.limits = limits.validate()
        self._delta_growth = GrowthDetector(limits.window, limits.growth_ratio,
                                            limits.growth_windows, self.delta_step_floor())
        self._error_growth = GrowthDetector(limits.window, limits.growth_ratio,
                                            limits.growth_windows, limits.error_floor)
        self._last_delta: Optional[float] = None

    def set_noise_gain(self, noise_gain: float) -> None:
        """Use the noise gain (V/rad) of a new DOB design."""
        self.noise_gain = float(noise_gain)
        self._delta_growth.floor = self.delta_step_floor()

    def noise_floor(self) -> float:
        """Return ``NOISE_SIGMAS`` x noise gain x estimated noise (V per step)."""
        return NOISE_SIGMAS * self.noise_gain * self.noise.stddev

    def delta_step_floor(self) -> float:
        """Return the floor of the growth test of delta_k - delta_k-1 in use (V per step)."""
        return max(self.limits.delta_step_floor, self.noise_floor())

    def restart_windows(self) -> None:
        """Forget the growth windows (after a stall: growth is judged on samples after it)."""
        self._delta_growth.reset()
        self._error_growth.reset()
        self._last_delta = None

    def clear(self) -> None:
        """Clear the latch and start watching afresh (the noise estimate too)."""
        self.fault = NO_FAULT
        self.reason = ''
        self.noise.reset()
        self.set_limits(self.limits)

    def latch(self, fault: int, reason: str) -> None:
        """Latch `fault` (a code from :meth:`observe`) with its reason."""
        self.fault = fault
        self.reason = reason

    def observe(self, step: int, t: float, delta: float, u: float, error: float,
                dob_active: bool, measured: bool = True,
                position: float = math.nan) -> Tuple[int, str]:
        """
        Check step `step` (time `t`, s); return (fault to latch, reason) or (NO_FAULT, '').

        Parameters are the step's DOB estimate `delta` (V), command `u` (V),
        error r - y (rad) and measured `position` y (rad; the noise estimate,
        NaN: none); `dob_active`: the DOB compensated this step. A step
        not `measured` (on the made-up path across skipped samples) is checked
        for non-finite values and the bounds only: the growth tests judge the
        differences between measured steps, not the path's kinks. The caller
        latches the fault (:meth:`latch`) once it has acted on it.
        """
        limits = self.limits
        if not limits.enabled or self.fault == HOLD:
            return NO_FAULT, ''
        fault, reason = NO_FAULT, ''
        if measured and math.isfinite(position):
            blocks = self.noise.blocks
            self.noise.update(position)
            if self.noise.blocks != blocks:
                self._delta_growth.floor = self.delta_step_floor()
        else:
            self.noise.restart_differences()
        if not (math.isfinite(delta) and math.isfinite(u)):
            fault, reason = HOLD, f'non-finite delta={delta} V or u={u} V'
        elif dob_active and self.fault == NO_FAULT:
            last, self._last_delta = self._last_delta, (delta if measured else None)
            if abs(delta) > limits.delta_limit:
                fault, reason = DOB_OFF, (f'|delta| = {abs(delta):.4g} V > delta_limit '
                                          f'{limits.delta_limit:g} V')
            elif last is not None and measured:
                peak = self._delta_growth.update(abs(delta - last))
                if peak is not None:
                    fault, reason = DOB_OFF, self._growth_text(
                        '|delta_k - delta_k-1|', peak, 'V', self._delta_floor_text())
        elif self.fault == DOB_OFF:
            if abs(u) > limits.command_limit:
                fault, reason = HOLD, (f'|u| = {abs(u):.4g} V > command_limit '
                                       f'{limits.command_limit:g} V with the DOB off')
            elif not math.isfinite(error):
                fault, reason = HOLD, f'non-finite error {error} rad'
            elif measured:
                peak = self._error_growth.update(abs(error))
                if peak is not None:
                    fault, reason = HOLD, self._growth_text(
                        '|y - r|', peak, 'rad', f'error_floor {limits.error_floor:g}')
                    reason += ' with the DOB off'
        if fault == NO_FAULT:
            return NO_FAULT, ''
        return fault, f'{reason} at step {step} (t={t:.3f} s)'

    def _delta_floor_text(self) -> str:
        floor = self.limits.delta_step_floor
        noise_floor = self.noise_floor()
        if noise_floor <= floor:
            return f'delta_step_floor {floor:g}'
        return (f'the noise floor {noise_floor:.4g} = {NOISE_SIGMAS:g} x '
                f'{self.noise_gain:.4g} V/rad x {self.noise.stddev:.3g} rad')

    def _growth_text(self, what: str, peak: float, unit: str, floor: str) -> str:
        limits = self.limits
        return (f'{what} grew more than {limits.growth_ratio:g}x per {limits.window}-step '
                f'window {limits.growth_windows} times in a row, to {peak:.4g} {unit} '
                f'(> {floor} {unit})')


def may_trip(limits: SupervisorLimits, delta: NDArray[np.float64], u: NDArray[np.float64],
             dob_enabled: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """
    Return, per run, whether the supervisor might have tripped on it.

    For runs stepped without the supervisor (the loop model of
    :mod:`dob_servo.core.loop_model`): until a trip, the supervisor changes
    nothing, so a run on which none of its tests could have fired is the run
    with it. Stage 1 fires only on a non-finite value, ``|delta| >
    delta_limit``, or window growth of ``|delta_k - delta_k-1|`` above a floor
    that is never below ``delta_step_floor``; each is tested here with the
    lowest floor and bounds lowered by ``SCREEN_MARGIN``, so False is certain
    and True means "run it with the supervisor". Stage 2 follows stage 1 only;
    with the DOB off only non-finite values count.

    Parameters
    ----------
    limits : SupervisorLimits
        The runs' supervisor settings.
    delta, u : ndarray, shape (steps, runs)
        The DOB estimate and the command of every step (V).
    dob_enabled : ndarray of bool, shape (runs,)
        The DOB compensates in the run.

    Returns
    -------
    ndarray of bool, shape (runs,)

    """
    finite = np.all(np.isfinite(delta), axis=0) & np.all(np.isfinite(u), axis=0)
    if not limits.enabled:
        return ~finite
    keep = 1.0 - SCREEN_MARGIN
    above = np.max(np.abs(delta), axis=0, initial=0.0) > limits.delta_limit * keep
    window, count = int(limits.window), int(limits.growth_windows)
    windows = (delta.shape[0] - 1) // window
    grown = np.zeros(delta.shape[1], dtype=bool)
    if windows > count:
        steps = np.abs(np.diff(delta, axis=0))[:windows * window]
        peaks = steps.reshape(windows, window, -1).max(axis=1)
        growing = np.concatenate((np.zeros((1, peaks.shape[1]), dtype=int), np.cumsum(
            peaks[1:] > limits.growth_ratio * keep * peaks[:-1], axis=0)))
        # growing[j] - growing[j - count] == count: windows j - count + 1 .. j all grew.
        run = (growing[count:] - growing[:-count]) == count
        grown = np.any(run & (peaks[count:] > limits.delta_step_floor * keep), axis=0)
    return ~finite | (np.asarray(dob_enabled, dtype=bool) & (above | grown))
