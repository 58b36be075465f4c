r"""Constant-velocity target model (paper eq. 5) and its process noise.

State :math:`x = [n, e, v_n, v_e]`. Transition over :math:`\Delta_t`:

.. math:: A(\Delta_t) = \begin{bmatrix} I_2 & \Delta_t I_2 \\ 0 & I_2 \end{bmatrix}

Process noise models (``[process_noise].model``):

``paper``
    :math:`Q = q\,\Delta_t\,I_4`: the paper's :math:`Q = 10 I` per step at
    :math:`\Delta_t = 1` s, scaled linearly so sub-steps compose.
``wna``
    White-noise acceleration of spectral density :math:`q` [m^2/s^3]:
    :math:`Q = q \begin{bmatrix} \Delta_t^3/3 I_2 & \Delta_t^2/2 I_2 \\
    \Delta_t^2/2 I_2 & \Delta_t I_2 \end{bmatrix}`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from muav_core.config import ProcessNoise

F64 = NDArray[np.float64]


def transition(dt_s: float) -> F64:
    """State transition ``A(dt)`` of eq. (5)."""
    A = np.eye(4)
    A[0, 2] = A[1, 3] = dt_s
    return A


def process_noise(model: ProcessNoise, dt_s: float) -> F64:
    """Process noise covariance ``Q(dt)`` for the configured model."""
    q = model.q
    if model.model == "paper":
        return q * dt_s * np.eye(4)
    if model.model == "wna":
        Q = np.zeros((4, 4))
        Q[0, 0] = Q[1, 1] = q * dt_s**3 / 3.0
        Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt_s**2 / 2.0
        Q[2, 2] = Q[3, 3] = q * dt_s
        return Q
    raise ValueError(f"unknown process noise model {model.model!r}")
