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

"""Frequency responses on grids, and the conversions between Hz and rad/s."""

from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigError
from .xferfcn import TransferFunction

__all__ = ['frequency_response', 'FrequencyResponse', 'hz_to_rad_s', 'log_frequency_grid',
           'rad_s_to_hz']


def hz_to_rad_s(frequency_hz: ArrayLike) -> NDArray[np.float64]:
    """Convert Hz to rad/s (2 pi f)."""
    return 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)


def rad_s_to_hz(omega: ArrayLike) -> NDArray[np.float64]:
    """Convert rad/s to Hz (omega / 2 pi)."""
    return np.asarray(omega, dtype=float) / (2.0 * np.pi)


def log_frequency_grid(f_min_hz: float, f_max_hz: float,
                       points_per_decade: int = 100) -> NDArray[np.float64]:
    """
    Return a logarithmic grid of angular frequencies between two frequencies in Hz.

    Returns
    -------
    ndarray, shape (k,)
        Angular frequencies (rad/s), endpoints included.

    """
    if not (0.0 < f_min_hz < f_max_hz and math.isfinite(f_max_hz)):
        raise ConfigError(
            f'frequency grid needs 0 < f_min < f_max < inf, got {f_min_hz!r}, {f_max_hz!r} Hz')
    decades = math.log10(f_max_hz / f_min_hz)
    n = max(2, int(math.ceil(decades * points_per_decade)) + 1)
    return hz_to_rad_s(np.logspace(math.log10(f_min_hz), math.log10(f_max_hz), n))


@dataclass(frozen=True)
class FrequencyResponse:
    """
    Frequency response on a grid.

    Attributes
    ----------
    omega : ndarray, shape (k,)
        Angular frequency (rad/s).
    response : ndarray of complex, shape (k,)
        G(j omega).

    """

    omega: NDArray[np.float64]
    response: NDArray[np.complex128]

    @property
    def frequency_hz(self) -> NDArray[np.float64]:
        """Frequency (Hz), shape (k,)."""
        return rad_s_to_hz(self.omega)

    @property
    def magnitude(self) -> NDArray[np.float64]:
        """|G(j omega)| (absolute), shape (k,)."""
        return np.abs(self.response)

    @property
    def phase(self) -> NDArray[np.float64]:
        """Return the unwrapped phase in rad, shape (k,)."""
        return np.unwrap(np.angle(self.response))


def frequency_response(model: Any, omega: ArrayLike) -> FrequencyResponse:
    """
    Evaluate a model on angular frequencies.

    Parameters
    ----------
    model : TransferFunction
        The model.
    omega : array_like, shape (k,)
        Angular frequencies (rad/s), finite and >= 0.

    Returns
    -------
    FrequencyResponse

    """
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    if omega.size == 0 or not np.all(np.isfinite(omega)) or np.any(omega < 0.0):
        raise ConfigError('frequency grid must be a non-empty array of finite values >= 0 rad/s')
    return FrequencyResponse(omega, TransferFunction.of(model).frequency_response(omega))
