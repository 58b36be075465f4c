r"""Posterior Cramer-Rao lower bound along a realised trajectory (Tichavsky et al. 1998).

For linear-Gaussian dynamics :math:`x_{k+1} = A x_k + \eta_k` and nonlinear
measurements with Gaussian noise, the information recursion is

.. math::

    J_{k+1} = (Q + A J_k^{-1} A^T)^{-1} + \mathbb{E}[H_{k+1}^T R^{-1} H_{k+1}],
    \qquad J_0 = P_0^{-1} + H_0^T R^{-1} H_0,

the expectation approximated by evaluating :math:`H` at the true state (the
bound conditioned on the receivers' realised paths). ``Q`` is the *truth's*
process noise: zero when the truth runs without it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from muav_core import measurement

F64 = NDArray[np.float64]


def pcrlb_sequence(
    P0: F64,
    A: F64,
    Q: F64,
    truth: F64,
    rx_pos_m: Sequence[F64],
    rx_vel_mps: Sequence[F64],
    range_var_m2: float,
    rate_var_m2ps2: float,
) -> F64:
    """Bound ``J_k^{-1}`` for every step, shape (K, 4, 4).

    Parameters
    ----------
    P0 : (4, 4)
        Prior covariance at step 0.
    A, Q : (4, 4)
        Per-step transition and truth process noise.
    truth : (K, 4)
        True states at the measurement epochs.
    rx_pos_m, rx_vel_mps : sequences of (N_k, 2)
        Receivers reporting at each epoch (N_k may vary; 0 means no update).
    """
    K = truth.shape[0]
    out = np.empty((K, 4, 4))
    J = np.linalg.inv(P0)
    for k in range(K):
        if k > 0:
            J = np.linalg.inv(Q + A @ np.linalg.inv(J) @ A.T)
        pos, vel = np.asarray(rx_pos_m[k]), np.asarray(rx_vel_mps[k])
        if pos.size:
            g, h = measurement.jacobian_rows(truth[k], pos, vel)
            J = J + g.T @ g / range_var_m2 + h.T @ h / rate_var_m2ps2
        J = 0.5 * (J + J.T)
        out[k] = np.linalg.inv(J)
    return out
