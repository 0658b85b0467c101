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
The paper's design in one place: models, gains, Q filter, sample time and experiments.

Every default of the package that stands for the paper (the params files under
``config/``, :class:`~dob_servo.core.config.PlantConfig`,
:class:`~dob_servo.core.controller.ControllerConfig`, the analysis) comes from
here; ``test/test_paper_config.py`` checks the params files against it.
"""

from dataclasses import dataclass
import math
from typing import Any, Dict, Tuple

from .loops import closed_loop, ClosedLoop, pid_controller
from .qfilter import umeno_hori
from .xferfcn import TransferFunction

__all__ = ['PAPER_CONTROLLERS', 'PAPER_DERIVATIVE_TF', 'PAPER_DURATION', 'PAPER_EXPERIMENTS',
           'PAPER_KD', 'PAPER_KI', 'PAPER_KP', 'PAPER_NOMINAL_DEN', 'PAPER_NOMINAL_NUM',
           'PAPER_ORDER', 'PAPER_PLANT_DEN', 'PAPER_PLANT_NUM', 'PAPER_RELATIVE_DEGREE',
           'PAPER_SAMPLE_TIME', 'PAPER_TAU', 'paper_closed_loops', 'paper_models', 'paper_q',
           'PaperExperiment', 'PaperModels', 'SERVO_DERIVATIVE_FILTER_TIME']

# -- section 3: the models --------------------------------------------------------------------
#: Real plant P(s) = (15.985 s + 18.75) / (0.239 s^3 + 10.107 s^2 + 0.634 s + 0.00677), rad/V.
PAPER_PLANT_NUM = (15.985, 18.75)
PAPER_PLANT_DEN = (0.239, 10.107, 0.634, 0.00677)
#: Nominal model Pn(s) = 1.53 / (0.0254 s^2 + s), rad/V.
PAPER_NOMINAL_NUM = (1.53,)
PAPER_NOMINAL_DEN = (0.0254, 1.0, 0.0)
#: PID C(s) = 10 + 40/s + 0.2 s (V/rad, V/(rad s), V s/rad).
PAPER_KP = 10.0
PAPER_KI = 40.0
PAPER_KD = 0.2
#: Derivative filter time constant of the analysis (s); 0 is the paper's ideal derivative.
PAPER_DERIVATIVE_TF = 0.0
#: Derivative filter time constant of the servo (s): a sampled PID needs one; 0.1 ms
#: changes the paper's step peak by 0.1 %.
SERVO_DERIVATIVE_FILTER_TIME = 1e-4
#: Q filter of eq. (13): N = 2, r = 2, tau = 1 ms, Q(s) = 1 / (tau^2 s^2 + 2 tau s + 1).
PAPER_TAU = 1e-3
PAPER_ORDER = 2
PAPER_RELATIVE_DEGREE = 2
#: Control and simulation step dt (s), 1 kHz.
PAPER_SAMPLE_TIME = 1e-3
#: Length of each experiment (s).
PAPER_DURATION = 8.0
#: The two controllers the paper compares -> whether the DOB compensates: the PID alone
#: (the DOB observes only) and the PID with the DOB.
PAPER_CONTROLLERS = {'pid': False, 'pid_dob': True}


# -- section 4: the three experiments ---------------------------------------------------------
@dataclass(frozen=True)
class PaperExperiment:
    """
    Signal settings of one of the paper's experiments (profile settings as in the params files).

    Attributes
    ----------
    figures : str
        The paper's figures of the experiment.
    reference : dict
        Set-point profile r(t) (amplitude in rad, frequency in Hz, times in s).
    disturbance : dict
        Input disturbance profile d(t) (amplitude in V, frequency in Hz, times in s).
    duration : float
        Run length (s).

    """

    figures: str
    reference: Dict[str, Any]
    disturbance: Dict[str, Any]
    duration: float = PAPER_DURATION


#: Experiment name -> signals: a unit step with a 0.5 V step disturbance at 4 s; a 3 V
#: sine disturbance at 1 Hz; a 1 rad sine at 1 Hz tracked against 5 V at 2 pi Hz.
PAPER_EXPERIMENTS = {
    'step_disturbance': PaperExperiment(
        'Fig. 4', {'profile': 'step', 'amplitude': 1.0, 'start_time': 0.0},
        {'profile': 'step', 'amplitude': 0.5, 'start_time': 4.0}),
    'sine_disturbance': PaperExperiment(
        'Figs. 5-6', {'profile': 'none'},
        {'profile': 'sine', 'amplitude': 3.0, 'frequency_hz': 1.0}),
    'sine_tracking': PaperExperiment(
        'Fig. 7', {'profile': 'sine', 'amplitude': 1.0, 'frequency_hz': 1.0},
        {'profile': 'sine', 'amplitude': 5.0, 'frequency_hz': 2.0 * math.pi}),
}


# -- the models as transfer functions ---------------------------------------------------------
def paper_q(tau: float = PAPER_TAU) -> TransferFunction:
    """Return eq. (13), Q(s) = 1 / (tau^2 s^2 + 2 tau s + 1); tau = 1 ms by default (s)."""
    return umeno_hori(PAPER_ORDER, PAPER_RELATIVE_DEGREE, tau)


@dataclass(frozen=True)
class PaperModels:
    """
    The models of the paper's section 3.

    Attributes
    ----------
    plant : TransferFunction
        Real plant P(s) (rad/V).
    nominal : TransferFunction
        Nominal model Pn(s) (rad/V).
    q : TransferFunction
        Q filter, eq. (13).
    kp, ki, kd : float
        PID gains (V/rad, V/(rad s), V s/rad).
    derivative_tf : float
        Derivative filter time constant (s), 0 = ideal.
    tau : float
        Q filter time constant (s).

    """

    plant: TransferFunction
    nominal: TransferFunction
    q: TransferFunction
    kp: float
    ki: float
    kd: float
    derivative_tf: float
    tau: float

    @property
    def controller(self) -> TransferFunction:
        """Return the PID C(s) (improper for an ideal derivative)."""
        return pid_controller(self.kp, self.ki, self.kd, self.derivative_tf)


def paper_models(tau: float = PAPER_TAU,
                 derivative_tf: float = PAPER_DERIVATIVE_TF) -> PaperModels:
    """
    Return P, Pn, Q (eq. 13) and the PID gains of the paper.

    Parameters
    ----------
    tau : float, optional
        Q filter time constant (s), 1 ms in the paper.
    derivative_tf : float, optional
        Derivative filter time constant (s); 0 (ideal) in the paper.

    """
    return PaperModels(
        plant=TransferFunction(PAPER_PLANT_NUM, PAPER_PLANT_DEN, name='P'),
        nominal=TransferFunction(PAPER_NOMINAL_NUM, PAPER_NOMINAL_DEN, name='Pn'),
        q=paper_q(tau), kp=PAPER_KP, ki=PAPER_KI, kd=PAPER_KD,
        derivative_tf=float(derivative_tf), tau=float(tau))


def paper_closed_loops(tau: float = PAPER_TAU, derivative_tf: float = PAPER_DERIVATIVE_TF
                       ) -> Tuple[ClosedLoop, ClosedLoop]:
    """
    Return the paper's closed loops ``(without_dob, with_dob)``.

    Parameters
    ----------
    tau : float, optional
        Q filter time constant (s).
    derivative_tf : float, optional
        PID derivative filter time constant (s), 0 = ideal.

    """
    m = paper_models(tau, derivative_tf)
    return (closed_loop(m.plant, m.controller),
            closed_loop(m.plant, m.controller, m.nominal, m.q))
