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
Signal profiles for set-points and disturbances.

Every profile is ``offset`` before ``start_time`` and ``offset + shape(t - start_time)``
after it; frequencies are in Hz. :func:`make_profile` builds one from the same
flat settings that the reference and disturbance nodes take as parameters.
"""

import json
import math
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import finite_number
from .errors import ConfigError

__all__ = ['Chirp', 'make_profile', 'Noise', 'Profile', 'PROFILE_KINDS', 'Ramp', 'Sine', 'Square',
           'Step', 'Sum']

PROFILE_KINDS = ('none', 'constant', 'step', 'sine', 'square', 'chirp', 'ramp', 'noise', 'sum')


class Profile:
    """
    Base of the profiles: a function of time t (s).

    Parameters
    ----------
    amplitude : float
        Size of the shape (signal units; per second for a ramp; the standard
        deviation for noise).
    start_time : float
        Time (s) the shape starts at.
    offset : float
        Constant added at all times.

    """

    kind = 'constant'

    def __init__(self, amplitude: float = 0.0, start_time: float = 0.0,
                 offset: float = 0.0) -> None:
        self.amplitude = finite_number('amplitude', amplitude)
        self.start_time = finite_number('start_time', start_time, minimum=0.0)
        self.offset = finite_number('offset', offset)

    def shape(self, tau: float) -> float:
        """Return the shape at time `tau` = t - start_time >= 0."""
        return 0.0

    def __call__(self, t: float) -> float:
        """Return the value at time `t` (s)."""
        if t < self.start_time:
            return self.offset
        return self.offset + self.shape(t - self.start_time)

    def derivative(self, t: float, h: float = 1e-6) -> float:
        """Return the time derivative at `t` (central difference, signal units per s)."""
        return (self(t + h) - self(t - h)) / (2.0 * h) if t - h >= self.start_time else 0.0

    def sample(self, times: ArrayLike) -> NDArray[np.float64]:
        """Return the values at `times`, shape (n,)."""
        return np.array([self(float(t)) for t in np.asarray(times, dtype=float).ravel()])


class Step(Profile):
    """``offset + amplitude`` from ``start_time`` on."""

    kind = 'step'

    def shape(self, tau: float) -> float:
        """Return the amplitude."""
        return self.amplitude


class Sine(Profile):
    """``offset + amplitude sin(2 pi f (t - start_time) + phase)``; `frequency_hz` in Hz."""

    kind = 'sine'

    def __init__(self, amplitude: float = 1.0, frequency_hz: float = 1.0,
                 start_time: float = 0.0, offset: float = 0.0, phase: float = 0.0) -> None:
        super().__init__(amplitude, start_time, offset)
        self.frequency_hz = finite_number('frequency_hz', frequency_hz, minimum=0.0)
        self.phase = finite_number('phase', phase)
        self._omega = 2.0 * math.pi * self.frequency_hz

    def shape(self, tau: float) -> float:
        """Return the sine."""
        return self.amplitude * math.sin(self._omega * tau + self.phase)


class Square(Sine):
    """``offset + amplitude`` times the sign of the sine (+1 at zero)."""

    kind = 'square'

    def shape(self, tau: float) -> float:
        """Return +-amplitude."""
        return self.amplitude if math.sin(self._omega * tau + self.phase) >= 0.0 \
            else -self.amplitude


class Chirp(Profile):
    """Linear sweep from `frequency_hz` to `end_frequency_hz` over `duration` s, then held."""

    kind = 'chirp'

    def __init__(self, amplitude: float = 1.0, frequency_hz: float = 0.1,
                 end_frequency_hz: float = 10.0, duration: float = 10.0,
                 start_time: float = 0.0, offset: float = 0.0) -> None:
        super().__init__(amplitude, start_time, offset)
        self.frequency_hz = finite_number('frequency_hz', frequency_hz, minimum=0.0)
        self.end_frequency_hz = finite_number('end_frequency_hz', end_frequency_hz, minimum=0.0)
        self.duration = finite_number('duration', duration)
        if self.duration <= 0.0:
            raise ConfigError(f'chirp duration must be positive, got {duration!r} s')

    def shape(self, tau: float) -> float:
        """Return the sweep."""
        f0, f1, span = self.frequency_hz, self.end_frequency_hz, self.duration
        if tau <= span:
            phase = f0 * tau + (f1 - f0) * tau * tau / (2.0 * span)
        else:
            phase = f0 * span + (f1 - f0) * span / 2.0 + f1 * (tau - span)
        return self.amplitude * math.sin(2.0 * math.pi * phase)


class Ramp(Profile):
    """``offset + amplitude (t - start_time)``: amplitude is the slope (units/s)."""

    kind = 'ramp'

    def shape(self, tau: float) -> float:
        """Return the ramp."""
        return self.amplitude * tau


class Noise(Profile):
    """
    Seeded Gaussian noise, held over each `hold_time` (s).

    The value of sample k depends only on (seed, k), so every caller sees the
    same sequence. `amplitude` is the standard deviation.
    """

    kind = 'noise'
    BLOCK = 4096

    def __init__(self, amplitude: float = 1.0, seed: int = 0, hold_time: float = 1e-3,
                 start_time: float = 0.0, offset: float = 0.0) -> None:
        super().__init__(amplitude, start_time, offset)
        try:
            valid = not isinstance(seed, (bool, str)) and int(seed) == seed and seed >= 0
        except (TypeError, ValueError, OverflowError):  # None, NaN, inf...
            valid = False
        if not valid:
            raise ConfigError(f'seed must be a non-negative integer, got {seed!r}')
        self.seed = int(seed)
        self.hold_time = finite_number('hold_time', hold_time)
        if self.hold_time <= 0.0:
            raise ConfigError(f'noise hold_time must be positive, got {hold_time!r} s')
        # (block index, its samples) of the last block drawn.
        self._cache: Tuple[Optional[int], Any] = (None, None)

    def shape(self, tau: float) -> float:
        """Return the noise sample covering `tau`."""
        k = int(math.floor(tau / self.hold_time + 1e-9))
        block, index = divmod(k, self.BLOCK)
        if self._cache[0] != block:
            values = np.random.default_rng([self.seed, block]).standard_normal(self.BLOCK)
            self._cache = (block, values)
        return self.amplitude * float(self._cache[1][index])

    def derivative(self, t: float, h: float = 1e-6) -> float:
        """Return 0: noise has no meaningful derivative."""
        return 0.0


class Sum(Profile):
    """The sum of several profiles (plus `offset`)."""

    kind = 'sum'

    def __init__(self, components: Sequence['Profile'], offset: float = 0.0) -> None:
        super().__init__(0.0, 0.0, offset)
        if not components:
            raise ConfigError('a sum profile needs at least one component')
        self.components = list(components)

    def __call__(self, t: float) -> float:
        """Return the sum at time `t`."""
        return self.offset + sum(component(t) for component in self.components)


def make_profile(spec: Mapping[str, Any]) -> 'Profile':
    """
    Build a profile from flat settings.

    Parameters
    ----------
    spec : dict
        ``profile`` (one of PROFILE_KINDS) and the settings it uses:
        ``amplitude``, ``frequency_hz``, ``start_time``, ``offset``, ``seed``,
        ``phase``, ``end_frequency_hz``, ``duration``, ``hold_time``; a
        ``sum`` takes ``components``, a list of such dicts or its JSON text.
        Unused keys are ignored.

    Returns
    -------
    Profile

    Raises
    ------
    ConfigError
        Unknown kind or an invalid value.

    """
    spec = dict(spec)
    kind = spec.get('profile', 'none')
    common = {key: spec[key] for key in ('amplitude', 'start_time', 'offset') if key in spec}
    if kind == 'none':
        return Profile()
    if kind == 'constant':
        return Profile(offset=spec.get('offset', spec.get('amplitude', 0.0)))
    if kind == 'step':
        return Step(**common)
    if kind in ('sine', 'square'):
        cls = Sine if kind == 'sine' else Square
        return cls(frequency_hz=spec.get('frequency_hz', 1.0), phase=spec.get('phase', 0.0),
                   **common)
    if kind == 'chirp':
        return Chirp(frequency_hz=spec.get('frequency_hz', 0.1),
                     end_frequency_hz=spec.get('end_frequency_hz', 10.0),
                     duration=spec.get('duration', 10.0), **common)
    if kind == 'ramp':
        return Ramp(**common)
    if kind == 'noise':
        return Noise(seed=spec.get('seed', 0), hold_time=spec.get('hold_time', 1e-3),
                     **common)
    if kind == 'sum':
        components = spec.get('components', [])
        if isinstance(components, str):
            try:
                components = json.loads(components) if components.strip() else []
            except json.JSONDecodeError as error:
                raise ConfigError(f'sum components are not valid JSON: {error}') from None
        if not isinstance(components, list) or not all(isinstance(c, dict) for c in components):
            raise ConfigError('sum components must be a list of profile settings')
        if any(c.get('profile') == 'sum' for c in components):
            raise ConfigError('a sum profile cannot contain another sum')
        return Sum([make_profile(c) for c in components], offset=spec.get('offset', 0.0))
    kinds = ', '.join(PROFILE_KINDS)
    raise ConfigError(f'unknown profile {kind!r}; use one of {kinds}')
