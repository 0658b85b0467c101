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
The PID + DOB servo controller: one object that the simulator and the node share.

Changes of any setting mid-run are bumpless: the PID terms for the last inputs
and the disturbance estimate in use change by some amount, and the PID integral
moves by the opposite, so u = u_r - delta stays where it was (bumpless transfer
by integral re-initialisation).
"""

from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dob import DisturbanceObserver
from .errors import ConfigError
from .pid import AntiWindup, Pid
from .settings import ControllerConfig
from .supervisor import (delta_step_noise_gain, DOB_OFF, FAULT_NAMES, HOLD, NO_FAULT,
                         SAFE_COMMAND, Supervisor)
from .timebase import step_time

# ControllerConfig lives in the data-only settings module; named here too, with the
# controller it configures.
__all__ = ['ControllerConfig', 'ControllerOutput', 'QUADRATIC_GAP_MAX', 'ServoController']

#: Longest gap (samples from the last answered one to the new one) that catch-up
#: bridges with a parabola (ServoController.step_skipped); longer ones on the chord. Constant
#: acceleration holds over a fraction of Pn's mechanical time constant, 25.4 ms.
QUADRATIC_GAP_MAX = 20


@dataclass(frozen=True)
class ControllerOutput:
    """
    One controller step; all voltages in V, positions in rad.

    The field order follows ``dob_servo.wire.topics.CONTROLLER_STATE_FIELDS``
    (without the time). `supervisor_fault` is the supervisor's latched fault
    code (:mod:`dob_servo.core.supervisor`: 0 none, 1 DOB off, 2 command held).
    """

    r: float
    y: float
    error: float
    u_r: float
    p: float
    i: float
    d: float
    delta: float
    u: float
    dob_enabled: bool
    saturated: bool
    supervisor_fault: int = NO_FAULT

    def as_row(self, t: float) -> Tuple[float, ...]:
        """Return ``(t, r, y, error, u_r, p, i, d, delta, u, dob_enabled, saturated, fault)``."""
        return (float(t), self.r, self.y, self.error, self.u_r, self.p, self.i, self.d,
                self.delta, self.u, float(self.dob_enabled), float(self.saturated),
                float(self.supervisor_fault))


class ServoController:
    """
    PID outer loop plus DOB inner loop, one step at a time.

    Parameters
    ----------
    config : ControllerConfig
        Validated here. Whether its sampled loop is stable is asked by the
        caller, before (:func:`dob_servo.core.stability.check_design_stability`;
        the node asks at start-up and on every change).

    Attributes
    ----------
    supervisor : Supervisor
        Watches every step (:mod:`dob_servo.core.supervisor`); on a trip the
        DOB is switched off bumplessly (fault 1), then the command held at
        0 V (fault 2). :meth:`rearm` clears the latch.
    trip : str
        The reason of a trip in the last step, '' if none (the node logs it).

    Raises
    ------
    ConfigError
        An invalid `config`.

    """

    def __init__(self, config: Optional[ControllerConfig] = None) -> None:
        self.config = (config or ControllerConfig()).validate()
        c = self.config
        self.pid = Pid(c.gains(), c.sample_time, c.u_min, c.u_max, c.anti_windup,
                       c.tracking_time, c.derivative_on)
        self.dob = DisturbanceObserver(c.nominal(), c.q_filter(), c.sample_time, c.dob_method,
                                       c.dob_input, c.dob_prediction_steps)
        self.supervisor = Supervisor(c.supervisor_limits(),
                                     delta_step_noise_gain(self.dob.measurement_path))
        self.trip = ''
        self._last_inputs: Optional[Tuple[float, float]] = None
        # The y measured on the sample before the last one, if the last was measured too.
        self._previous_y: Optional[float] = None
        self._last_measured = False
        self._bridging = False
        self._last_u = 0.0
        self.steps = 0

    @property
    def dob_active(self) -> bool:
        """Return True if the DOB compensates: enabled, not switched off by the supervisor."""
        return self.config.dob_enabled and self.supervisor.fault == NO_FAULT

    def step(self, r: float, y: float, u_applied: Optional[float] = None) -> ControllerOutput:
        """
        Compute the command for set-point `r` and measured position `y` (rad).

        `u_applied` (V) is the input the plant applied over the last step (the
        servo amplifier's report); the ``applied`` DOB structure estimates from
        it. None: the last command was applied (no delay).

        Returns
        -------
        ControllerOutput

        """
        terms = self.pid.compute(r, y)
        enabled = self.dob_active
        u_unsat = self.dob.solve(terms.u_r, y, enabled, u_applied)
        u = self.pid.saturate(u_unsat)
        if self.supervisor.fault == HOLD:
            u = SAFE_COMMAND
        delta = self.dob.commit(y, u, u_applied)
        self.pid.advance(terms, u_unsat, u)
        self._previous_y = (self._last_inputs[1] if self._last_inputs and self._last_measured
                            else None)
        self._last_measured = not self._bridging
        self._last_inputs = (r, y)
        self._last_u = u
        self.trip = ''
        fault, reason = self.supervisor.observe(
            self.steps, step_time(self.steps, self.config.sample_time), delta, u, terms.error,
            enabled, measured=not self._bridging, position=y)
        if fault != NO_FAULT:
            self.trip = f'supervisor: {FAULT_NAMES[fault]}: {reason}'
            if not (math.isfinite(delta) and math.isfinite(u)):
                # Nothing non-finite may leave: restart the filters, hold from now on.
                self.supervisor.latch(fault, reason)
                self.pid.reset()
                self.dob.reset()
                u = self._last_u = SAFE_COMMAND
            elif fault == DOB_OFF:
                # The same bumpless switch as a change of dob.enabled.
                self._bumpless(lambda: self.supervisor.latch(fault, reason))
            else:
                self.supervisor.latch(fault, reason)
        self.steps += 1
        return ControllerOutput(r, y, terms.error, terms.u_r, terms.p, terms.i, terms.d,
                                delta, u, enabled, u != u_unsat, self.supervisor.fault)

    def settle_at(self, y: float) -> None:
        """
        Start as if the servo had rested at `y` (rad): the DOB's filters in steady state.

        For a controller that starts on a servo away from 0 (a restart in
        realtime); ``DisturbanceObserver.settle_at``. Call it before the first step.
        """
        self.dob.settle_at(y)

    def resume_at(self, r: float, y: float, u: float) -> None:
        """
        Continue from the present state: set-point `r`, the servo at `y` (rad), command `u` (V).

        For a controller whose measurements were rejected for a while (the
        axis moved meanwhile): the DOB's filters restart at rest at `y`, the
        PID's derivative at the present error, and the integral is set so that
        a step at these inputs sends `u`, the command last sent, again
        (bumpless). A latched supervisor fault stays latched.
        """
        self.dob.reset()
        self.dob.settle_at(y)
        self.pid.set_state((0.0, 0.0, 0.0, r - y, -y))
        self._last_inputs = (r, y)
        self._previous_y = None
        self._last_measured = False
        self._last_u = u
        u_r, delta = self._command_parts()
        self.pid.integral += u - (u_r - delta)

    def step_skipped(self, skipped: int, r: float, y_last: float, y: float,
                     u_applied: Optional[float] = None,
                     max_steps: Optional[int] = None) -> str:
        """
        Step once for each of the `skipped` samples that were never answered (realtime).

        The filters are discrete at ``sample_time``: a measurement `skipped`
        samples late must not enter them as the next sample (the DOB's inverse
        model would see a jump of `skipped` periods in one, and its correction
        spike). Each skipped sample gets y interpolated on its own sample
        between the last answered one, `y_last`, and the new one, `y` (rad),
        the set-point `r` and the applied input `u_applied`; their commands are
        discarded. A gap of up to ``QUADRATIC_GAP_MAX`` samples is bridged on
        the parabola through the two samples measured last, `y_last` and the
        one before it, and `y` (the servo's velocity is continuous); a longer
        gap, or one after a gap, on the chord. A chord's kinks are impulses to
        the DOB's inverse model, a second derivative: 3 samples skipped in 10 in
        a saturated restart spiked delta by up to 6 V a step and tripped the
        supervisor, the parabola 0.39 V. The made-up samples are not judged for
        growth (``Supervisor.observe(..., measured=False)``): beside two CPU hogs a
        343-sample stall tripped the supervisor at its first sample, where the
        chord's kink met windows that had grown below the floor with the sine
        disturbance. After a gap longer than ``QUADRATIC_GAP_MAX`` (a stall) the
        growth windows start afresh (``Supervisor.restart_windows``).

        A gap longer than `max_steps` (None: no limit) is stepped through its
        last `max_steps` samples only, on the same grid, after the DOB's
        filters have been settled at the first of them (``settle_at``): their
        state depends on the last few samples only (Q's time constant), so the
        DOB's estimate comes out as if every sample had been stepped. Spreading
        a few steps over a long gap instead made each see several periods of
        motion: 343 skipped samples under load gave |delta| = 1117 V.

        Returns
        -------
        str
            The first supervisor trip among these steps ('' if none).

        """
        path = self._gap_path(skipped, y_last, y)
        first = 1
        if max_steps is not None and skipped > max_steps:
            first = skipped - max_steps + 1
            self.settle_at(path(first - 1))
        trip = ''
        self._bridging = True
        try:
            for i in range(first, skipped + 1):
                self.step(r, path(i), u_applied)
                trip = trip or self.trip
        finally:
            self._bridging = False
        if skipped + 1 > QUADRATIC_GAP_MAX:
            # A stall: windows that grew before it are not continued after it.
            self.supervisor.restart_windows()
        return trip

    def _gap_path(self, skipped: int, y_last: float, y: float) -> Callable[[int], float]:
        """Return y(i) on sample i = 0 (`y_last`) .. skipped + 1 (`y`) of a gap (rad)."""
        span = skipped + 1
        before = self._previous_y
        if (before is None or span > QUADRATIC_GAP_MAX or not self._last_measured
                or self._last_inputs is None or self._last_inputs[1] != y_last):
            return lambda i: y_last + (y - y_last) * i / span
        # The parabola through the two samples measured last (consecutive) and the new one.
        return lambda i: (before * i * (i - span) / (span + 1)
                          - y_last * (i + 1) * (i - span) / span
                          + y * i * (i + 1) / (span * (span + 1)))

    def peek(self, r: float, y: float, u_applied: Optional[float] = None) -> float:
        """Return the unsaturated command for (r, y) without changing any state (V)."""
        terms = self.pid.compute(r, y)
        return self.dob.solve(terms.u_r, y, self.dob_active, u_applied)

    def state(self) -> NDArray[np.float64]:
        """Return the dynamic state as one vector: the PID's, then the DOB's."""
        return np.concatenate((self.pid.state(), self.dob.state()))

    def set_state(self, values: ArrayLike) -> None:
        """Set the vector of :meth:`state`."""
        values = np.asarray(values, dtype=float).ravel()
        n_pid = self.pid.state().size
        self.pid.set_state(values[:n_pid])
        self.dob.set_state(values[n_pid:])

    def check(self, config: ControllerConfig) -> ControllerConfig:
        """
        Return `config` validated, if :meth:`reconfigure` may switch to it.

        Raises
        ------
        ConfigError
            If `config` is invalid or changes the sample time.

        """
        config = config.validate()
        if config.sample_time != self.config.sample_time:
            raise ConfigError(
                f'sample_time cannot change at runtime '
                f'({self.config.sample_time} -> {config.sample_time})')
        return config

    def reconfigure(self, config: ControllerConfig, checked: bool = False) -> None:
        """
        Switch to `config` between two steps, bumplessly.

        Parameters
        ----------
        config : ControllerConfig
            The settings to switch to.
        checked : bool
            `config` came from :meth:`check` (the node checks in its on-set
            callback, so that a refusal reaches ``ros2 param set``); skip it here.

        Raises
        ------
        ConfigError
            As :meth:`check`; nothing changes then.

        """
        if not checked:
            config = self.check(config)
        self._bumpless(lambda: self._apply_config(config))

    def _apply_config(self, config: ControllerConfig) -> None:
        old = self.config
        if (config.nominal_num, config.nominal_den, config.dob_tau, config.dob_order,
                config.dob_relative_degree, config.dob_method, config.dob_input,
                config.dob_prediction_steps) != (
                old.nominal_num, old.nominal_den, old.dob_tau, old.dob_order,
                old.dob_relative_degree, old.dob_method, old.dob_input,
                old.dob_prediction_steps):
            self.dob.method = config.dob_method
            self.dob.set_filter(config.q_filter(), config.nominal(), config.dob_input,
                                config.dob_prediction_steps)
            self.supervisor.set_noise_gain(delta_step_noise_gain(self.dob.measurement_path))
        self.pid.set_gains(config.gains())
        self.pid.set_limits(config.u_min, config.u_max)
        self.pid.anti_windup = AntiWindup.parse(config.anti_windup)
        self.pid.tracking_time = config.tracking_time
        self.pid.derivative_on = config.derivative_on
        if config.supervisor_limits() != old.supervisor_limits():
            self.supervisor.set_limits(config.supervisor_limits())
        self.config = config

    def _command_parts(self) -> Tuple[float, float]:
        """
        Return (u_r, delta in use) of the last step under the current settings (V).

        u_r from the last error and filtered rate (compute() at the held inputs would
        give the derivative pole * rate, -0.67 rate for Tf = 0.1 ms, dt = 1 ms, and a
        bump on any change of Kd or Tf). A held command is all u_r: (0 V, 0 V).
        """
        if self.supervisor.fault == HOLD:
            return SAFE_COMMAND, 0.0
        assert self._last_inputs is not None, 'called only after a step'
        r, y = self._last_inputs
        gains = self.pid.gains
        u_r = gains.kp * (r - y) + self.pid.integral + gains.kd * self.pid.last_rate()
        return u_r, self.dob.estimate if self.dob_active else 0.0

    def _bumpless(self, change: Callable[[], None]) -> None:
        """Run `change`; keep u = u_r - delta where it was by moving the PID integral."""
        if not self._last_inputs:
            change()
            return
        pid_before, delta_before = self._command_parts()
        change()
        pid_after, delta_after = self._command_parts()
        self.pid.integral += (pid_before - pid_after) + (delta_after - delta_before)

    def rearm(self) -> bool:
        """
        Clear the supervisor's latched fault; the DOB comes back on if enabled, bumplessly.

        The command continues from the last one sent (a held 0 V too).

        Returns
        -------
        bool
            True if a fault was latched.

        """
        if self.supervisor.fault == NO_FAULT:
            return False
        self._bumpless(self.supervisor.clear)
        return True

    def reset(self) -> None:
        """Return to the initial state (zero integral, filters and history)."""
        self.pid.reset()
        self.dob.reset()
        self.supervisor.clear()
        self._last_inputs = None
        self._previous_y = None
        self._last_measured = False
        self._last_u = 0.0
        self.steps = 0
