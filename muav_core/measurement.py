r"""Bistatic time-delay / Doppler measurement model (paper eqs. 1-2), in range units.

For a target state :math:`x = [n, e, v_n, v_e]`, a transmitter at the base
:math:`b` (the origin of the local frame) and receiver :math:`i` at
:math:`p_i` moving with ground velocity :math:`u_i`:

.. math::

    R_b = \lVert s - b \rVert, \qquad R_i = \lVert s - p_i \rVert, \qquad s = (n, e)

    r_i = R_b + R_i = c\,\tau_i \qquad \text{(eq. 1)}

    \dot r_i = \frac{(s-b)^T v}{R_b} + \frac{(s-p_i)^T (v-u_i)}{R_i}
             = -\frac{c}{f_c} f_{D,i} \qquad \text{(eq. 2, with the 1/c the paper omits)}

The measurement vector stacks all ranges, then all range rates, as the paper's
eq. (4) stacks delays then Doppler: :math:`z = [r_1..r_N, \dot r_1..\dot r_N]`.
Its Jacobian with respect to :math:`x` has the rows

.. math::

    \partial r_i/\partial s = e_b + e_i, \quad \partial r_i/\partial v = 0,

    \partial \dot r_i/\partial s = \frac{v - (e_b^T v) e_b}{R_b}
        + \frac{(v-u_i) - (e_i^T (v-u_i)) e_i}{R_i},
    \quad \partial \dot r_i/\partial v = e_b + e_i,

with unit vectors :math:`e_b = (s-b)/R_b`, :math:`e_i = (s-p_i)/R_i`.

Degenerate geometry: a distance below :data:`MIN_RANGE_M` (target on the base
or on a receiver) is clamped to it. The result is finite: the range is exact,
the unit vector of that leg tends to zero and its range-rate term is bounded by
``|v| / MIN_RANGE_M``. No NaN is produced from finite input of physical magnitude;
values near the float64 limit (|x| > ~1e150, as in fuzzing) may overflow to inf or NaN,
which the tracker's screening and gate reject.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

MIN_RANGE_M = 1e-3
"""Distances below this are clamped (see the module docstring)."""

F64 = NDArray[np.float64]


def _as(a: ArrayLike) -> F64:
    return np.asarray(a, dtype=np.float64)


def _components(
    x: ArrayLike, rx_pos: ArrayLike, rx_vel: ArrayLike
) -> tuple[F64, F64, F64, F64, F64, F64, F64, F64]:
    """Target and receiver components, broadcast to (..., N).

    Component arithmetic rather than reductions over a length-2 axis: this runs
    inside every cost evaluation, where per-call overhead dominates.
    """
    xa, p, u = _as(x), _as(rx_pos), _as(rx_vel)
    sn, se = xa[..., 0, None], xa[..., 1, None]
    vn, ve = xa[..., 2, None], xa[..., 3, None]
    dn, de = sn - p[..., 0], se - p[..., 1]
    wn, we = vn - u[..., 0], ve - u[..., 1]
    return sn, se, vn, ve, dn, de, wn, we


def predict(x: ArrayLike, rx_pos: ArrayLike, rx_vel: ArrayLike) -> tuple[F64, F64]:
    """Bistatic range and range rate for every receiver (eqs. 1-2).

    Parameters
    ----------
    x : array_like, shape (..., 4)
        Target state [north_m, east_m, vn_mps, ve_mps].
    rx_pos, rx_vel : array_like, shape (..., N, 2)
        Receiver positions [m] and ground velocities [m/s], local NED.

    Returns
    -------
    range_m, range_rate_mps : ndarray, shape (..., N)
    """
    sn, se, vn, ve, dn, de, wn, we = _components(x, rx_pos, rx_vel)
    Rb = np.hypot(sn, se)
    Ri = np.hypot(dn, de)
    rdot = (sn * vn + se * ve) / np.maximum(Rb, MIN_RANGE_M) + (dn * wn + de * we) / np.maximum(
        Ri, MIN_RANGE_M
    )
    r = Rb + Ri
    return np.broadcast_to(r, rdot.shape).copy(), rdot


def jacobian_rows(x: ArrayLike, rx_pos: ArrayLike, rx_vel: ArrayLike) -> tuple[F64, F64]:
    """Per-receiver Jacobian rows of range and range rate.

    Returns
    -------
    g, h : ndarray, shape (..., N, 4)
        ``g[..., i, :] = d r_i / d x`` and ``h[..., i, :] = d rdot_i / d x``
        (module docstring), batched over leading axes and receivers.
    """
    sn, se, vn, ve, dn, de, wn, we = _components(x, rx_pos, rx_vel)
    Rb = np.maximum(np.hypot(sn, se), MIN_RANGE_M)
    Ri = np.maximum(np.hypot(dn, de), MIN_RANGE_M)
    ebn, ebe = sn / Rb, se / Rb
    ein, eie = dn / Ri, de / Ri
    pb = ebn * vn + ebe * ve  # e_b . v
    pi = ein * wn + eie * we  # e_i . (v - u_i)
    shape = np.broadcast_shapes(ebn.shape, ein.shape, wn.shape)
    g = np.zeros(shape + (4,))
    h = np.empty(shape + (4,))
    g[..., 0] = ebn + ein
    g[..., 1] = ebe + eie
    h[..., 0] = (vn - pb * ebn) / Rb + (wn - pi * ein) / Ri
    h[..., 1] = (ve - pb * ebe) / Rb + (we - pi * eie) / Ri
    h[..., 2] = g[..., 0]
    h[..., 3] = g[..., 1]
    return g, h


def jacobian(x: ArrayLike, rx_pos: ArrayLike, rx_vel: ArrayLike) -> F64:
    """Stacked Jacobian ``H`` of ``z = [r_1..r_N, rdot_1..rdot_N]``, shape (..., 2N, 4)."""
    g, h = jacobian_rows(x, rx_pos, rx_vel)
    return np.concatenate([g, h], axis=-2)


def measure(x: ArrayLike, rx_pos: ArrayLike, rx_vel: ArrayLike) -> F64:
    """Stacked measurement ``z = [r_1..r_N, rdot_1..rdot_N]``, shape (..., 2N)."""
    r, rdot = predict(x, rx_pos, rx_vel)
    return np.concatenate([r, rdot], axis=-1)
