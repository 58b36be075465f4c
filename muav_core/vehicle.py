r"""The first-order heading autopilot of paper eq. (3), with wind.

.. math::

    \dot n = V \cos\psi + w_n, \qquad \dot e = V \sin\psi + w_e, \qquad
    \dot\psi = \alpha_\psi (\psi^c - \psi)

The heading error is taken the short way round (wrapped to [-pi, pi)), so a
command across north turns through north. With the command held, the heading
has the exact solution :math:`\psi(t) = \psi^c + \delta e^{-\alpha_\psi t}`,
:math:`\delta = \mathrm{wrap}(\psi_0 - \psi^c)`; the position is its integral,
computed with composite Simpson's rule on sub-steps of at most ``max_step_s``
(0.1 s sub-steps: error below ~3e-6 m per 1 s step in a hard turn, far below any
measurement noise).

Both hosts of an aircraft (the in-process simulation and the emulated MAVLink
vehicle) call :func:`advance`, so the two agree bit for bit for the same calls,
whatever that integration error.
"""

from __future__ import annotations

import math

import numpy as _np

from muav_core.geometry import wrap_pi_scalar
from muav_core.types import VehicleState

DEFAULT_MAX_STEP_S = 0.1


def heading_after(heading_rad: float, cmd_rad: float, alpha_psi: float, t_s: float) -> float:
    """Heading after ``t_s`` seconds of a held command (exact solution of eq. 3)."""
    delta = wrap_pi_scalar(heading_rad - cmd_rad)
    return wrap_pi_scalar(cmd_rad + delta * math.exp(-alpha_psi * t_s))


def time_to_within(heading_rad: float, cmd_rad: float, alpha_psi: float, tol_rad: float) -> float:
    """Time for the heading error to shrink to ``tol_rad`` under eq. 3 [s]."""
    err = abs(wrap_pi_scalar(heading_rad - cmd_rad))
    return 0.0 if err <= tol_rad else math.log(err / tol_rad) / alpha_psi


def ground_velocity(
    state: VehicleState, wind_n_mps: float, wind_e_mps: float
) -> tuple[float, float]:
    """Ground velocity ``V [cos psi, sin psi] + w`` [m/s]."""
    return (
        state.airspeed_mps * math.cos(state.heading_rad) + wind_n_mps,
        state.airspeed_mps * math.sin(state.heading_rad) + wind_e_mps,
    )


def advance(
    state: VehicleState,
    cmd_rad: float,
    alpha_psi: float,
    duration_s: float,
    wind_n_mps: float = 0.0,
    wind_e_mps: float = 0.0,
    max_step_s: float = DEFAULT_MAX_STEP_S,
) -> VehicleState:
    """Advance one aircraft by ``duration_s`` with the heading command held (eq. 3).

    Parameters
    ----------
    state : VehicleState
        State at the start.
    cmd_rad : float
        Commanded heading psi^c [rad].
    alpha_psi : float
        Autopilot constant [1/s].
    duration_s : float
        Time to advance [s], >= 0.
    wind_n_mps, wind_e_mps : float
        Wind (constant over the step) [m/s].
    max_step_s : float
        Largest Simpson sub-step [s].
    """
    if duration_s <= 0.0:
        return state
    n_sub = max(1, math.ceil(duration_s / max_step_s - 1e-9))
    h = duration_s / n_sub
    delta = wrap_pi_scalar(state.heading_rad - cmd_rad)
    V = state.airspeed_mps
    sum_c = 0.0
    sum_s = 0.0
    # Composite Simpson over n_sub panels: weights 1, 4, 2, 4, ..., 4, 1 on 2 n_sub + 1 nodes.
    for j in range(2 * n_sub + 1):
        psi = cmd_rad + delta * math.exp(-alpha_psi * (j * h / 2.0))
        w = 1.0 if j in (0, 2 * n_sub) else (4.0 if j % 2 else 2.0)
        sum_c += w * math.cos(psi)
        sum_s += w * math.sin(psi)
    scale = V * h / 6.0
    return VehicleState(
        north_m=state.north_m + scale * sum_c + wind_n_mps * duration_s,
        east_m=state.east_m + scale * sum_s + wind_e_mps * duration_s,
        heading_rad=wrap_pi_scalar(cmd_rad + delta * math.exp(-alpha_psi * duration_s)),
        airspeed_mps=V,
    )


def command_on_wire(cmd_rad: float) -> float:
    """The heading set-point an aircraft actually receives [rad], in [-pi, pi).

    Heading set-points travel as float32 degrees in [0, 360) (MAVLink COMMAND
    param2). The in-process simulation applies the same rounding, so an aircraft
    flies the identical command in process and over the link.
    """
    deg = math.degrees(cmd_rad) % 360.0
    deg32 = float(_np.float32(deg))
    if deg32 >= 360.0:  # float32 rounding can land on 360 exactly
        deg32 = 0.0
    return wrap_pi_scalar(math.radians(deg32))
