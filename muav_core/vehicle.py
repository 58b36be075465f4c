r"""The aircraft's heading response: paper eq. (3), and ArduPlane's bank-limited turn.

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

Bank-limited turn (``turn_model = "bank-limited"``)
----------------------------------------------------
ArduPlane holds a GUIDED heading by banking: the bank demand grows with the
heading error up to ``atan(a / g)``, ``a = min(p3, g tan(ROLL_LIMIT_DEG))`` (p3
of MAV_CMD_GUIDED_CHANGE_HEADING), and the roll controller takes a moment to
reach it. Written as turn rate ``r``:

.. math::

    r_c = \mathrm{clamp}(k\, \mathrm{wrap}(\psi^c - \psi), \pm r_{max}), \qquad
    \dot r = (r_c - r) / \tau, \qquad \dot\psi = r, \qquad
    r_{max} = \eta\, a / V

so a large heading change is a turn at the constant rate ``r_max`` once the bank
is established (16.9 deg/s at 25.5 m/s and p3 = 10; a 175 degree reversal is
within 5 degrees in about 15 s), not an exponential approach. ``eta`` is the
fraction of the coordinated-turn rate ``a / V`` the aircraft achieves: ArduPlane
SITL turns at about 0.75 of ``g tan(bank) / V`` (``docs/emulation.md``). The
defaults of :class:`TurnModel` are fitted to a recorded SITL flight;
:func:`advance_model` integrates it with classical RK4 on sub-steps of at most
:data:`BANK_MAX_STEP_S` and carries ``r`` in :class:`TurnState`. The model is
autonomous (no clock), so equal calls give equal results on every host.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as _np

from muav_core.geometry import wrap_pi_scalar
from muav_core.types import VehicleState

if TYPE_CHECKING:  # config imports this module's constants
    from muav_core.config import VehicleInit

DEFAULT_MAX_STEP_S = 0.1
GRAVITY_MPS2 = 9.80665
TURN_MODELS = ("first-order", "bank-limited")
BANK_MAX_STEP_S = 0.05
"""Largest RK4 sub-step of the bank-limited model [s] (ArduPlane's control loop: 50 Hz)."""

# Fitted to ArduPlane SITL heading steps at 1500 m AMSL (python -m muav.calibrate fit).
BANK_HEADING_GAIN_PER_S = 0.27
"""k: commanded turn rate per radian of heading error [1/s]."""
BANK_ROLL_TAU_S = 0.45
"""tau: time constant of the roll-in (turn rate toward its command) [s]."""
BANK_TURN_EFFICIENCY = 0.75
"""eta: achieved fraction of the coordinated-turn rate a / V."""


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


# ----------------------------------------------------------------------------- bank-limited turn


def max_turn_rate_rad_s(
    speed_mps: float,
    lateral_accel_mps2: float,
    roll_limit_deg: float,
    efficiency: float = BANK_TURN_EFFICIENCY,
) -> float:
    """Steady turn rate of a bank-limited turn [rad/s], ``eta min(a, g tan(roll_limit)) / V``.

    Parameters
    ----------
    speed_mps : float
        True airspeed V [m/s] (the ground speed in still air), > 0.
    lateral_accel_mps2 : float
        Lateral acceleration limit a [m/s^2], param3 of MAV_CMD_GUIDED_CHANGE_HEADING.
    roll_limit_deg : float
        The autopilot's bank limit (ArduPlane ROLL_LIMIT_DEG) [deg], in (0, 90).
    efficiency : float
        Fraction eta of the coordinated-turn rate the aircraft achieves; the default
        is the one measured on ArduPlane SITL (1.0: an ideal coordinated turn).
    """
    accel = min(lateral_accel_mps2, GRAVITY_MPS2 * math.tan(math.radians(roll_limit_deg)))
    return efficiency * accel / speed_mps


@dataclass(frozen=True)
class TurnState(VehicleState):
    """A :class:`VehicleState` that also carries the turn rate of the bank-limited model.

    Attributes
    ----------
    turn_rate_rad_s : float
        Heading rate r [rad/s] (positive turning right); a plain VehicleState has 0.
    """

    turn_rate_rad_s: float = 0.0


def turn_rate_of(state: VehicleState) -> float:
    """The turn rate a state carries [rad/s] (0 for a plain :class:`VehicleState`)."""
    return state.turn_rate_rad_s if isinstance(state, TurnState) else 0.0


@dataclass(frozen=True)
class TurnModel:
    """How an aircraft turns toward its heading command.

    Attributes
    ----------
    kind : str
        ``"first-order"`` (eq. 3, ``alpha_psi``) or ``"bank-limited"`` (module docstring).
    alpha_psi : float
        Eq. 3's constant [1/s] (first-order only).
    lateral_accel_mps2 : float
        a: the lateral acceleration limit of the heading hold (param3) [m/s^2].
    roll_limit_deg : float
        The bank limit [deg]; the turn's acceleration is at most g tan of it.
    heading_gain_per_s : float
        k [1/s].
    roll_tau_s : float
        tau [s], >= 0 (0: the turn rate follows its command at once).
    turn_efficiency : float
        eta, in (0, 1].
    """

    kind: str = "first-order"
    alpha_psi: float = 1.0
    lateral_accel_mps2: float = 10.0
    roll_limit_deg: float = 65.0
    heading_gain_per_s: float = BANK_HEADING_GAIN_PER_S
    roll_tau_s: float = BANK_ROLL_TAU_S
    turn_efficiency: float = BANK_TURN_EFFICIENCY

    def max_rate_rad_s(self, speed_mps: float) -> float:
        """r_max at true airspeed ``speed_mps`` [rad/s]."""
        return max_turn_rate_rad_s(speed_mps, self.lateral_accel_mps2, self.roll_limit_deg,
                                   self.turn_efficiency)  # fmt: skip

    def bank_rad(self, state: VehicleState) -> float:
        """Bank angle of the turn ``state`` is in [rad] (``tan(bank) = V r / (eta g)``)."""
        if self.kind != "bank-limited":
            return 0.0
        lateral = state.airspeed_mps * turn_rate_of(state) / self.turn_efficiency
        return math.atan(lateral / GRAVITY_MPS2)


def turn_model_for(init: VehicleInit, lateral_accel_mps2: float) -> TurnModel:
    """The :class:`TurnModel` of a ``[[vehicle]]`` commanded with p3 = ``lateral_accel_mps2``."""
    return TurnModel(
        kind=init.turn_model,
        alpha_psi=init.alpha_psi,
        lateral_accel_mps2=lateral_accel_mps2,
        roll_limit_deg=init.roll_limit_deg,
        heading_gain_per_s=init.heading_gain_per_s,
        roll_tau_s=init.roll_tau_s,
        turn_efficiency=init.turn_efficiency,
    )


def advance_bank_limited(
    state: VehicleState,
    cmd_rad: float,
    model: TurnModel,
    duration_s: float,
    wind_n_mps: float = 0.0,
    wind_e_mps: float = 0.0,
    max_step_s: float = BANK_MAX_STEP_S,
) -> TurnState:
    """Advance one aircraft by ``duration_s`` with the command held (bank-limited turn).

    Parameters are those of :func:`advance` with ``model`` in place of ``alpha_psi``;
    the result carries the turn rate at the end.
    """
    r = turn_rate_of(state)
    if duration_s <= 0.0:
        return TurnState(state.north_m, state.east_m, state.heading_rad, state.airspeed_mps, r)
    V = state.airspeed_mps
    k = model.heading_gain_per_s
    tau = model.roll_tau_s
    r_max = model.max_rate_rad_s(V) if V > 0.0 else 0.0
    n_sub = max(1, math.ceil(duration_s / max_step_s - 1e-9))
    h = duration_s / n_sub

    def rate_cmd(psi: float) -> float:
        return min(max(k * wrap_pi_scalar(cmd_rad - psi), -r_max), r_max)

    n, e, psi = state.north_m, state.east_m, state.heading_rad
    cos, sin = math.cos, math.sin
    if tau <= 0.0:  # no roll-in: the rate is its command (psi' = clamp(k err))
        for _ in range(n_sub):
            k1 = rate_cmd(psi)
            k2 = rate_cmd(psi + 0.5 * h * k1)
            k3 = rate_cmd(psi + 0.5 * h * k2)
            k4 = rate_cmd(psi + h * k3)
            p2, p3, p4 = psi + 0.5 * h * k1, psi + 0.5 * h * k2, psi + h * k3
            n += h / 6.0 * V * (cos(psi) + 2 * cos(p2) + 2 * cos(p3) + cos(p4))
            e += h / 6.0 * V * (sin(psi) + 2 * sin(p2) + 2 * sin(p3) + sin(p4))
            psi += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        r = rate_cmd(psi)
    else:
        inv_tau = 1.0 / tau
        for _ in range(n_sub):
            # y = (psi, r): psi' = r, r' = (r_c(psi) - r) / tau; n' = V cos psi, e' = V sin psi.
            a1 = r
            b1 = (rate_cmd(psi) - r) * inv_tau
            p2, r2 = psi + 0.5 * h * a1, r + 0.5 * h * b1
            b2 = (rate_cmd(p2) - r2) * inv_tau
            p3, r3 = psi + 0.5 * h * r2, r + 0.5 * h * b2
            b3 = (rate_cmd(p3) - r3) * inv_tau
            p4, r4 = psi + h * r3, r + h * b3
            b4 = (rate_cmd(p4) - r4) * inv_tau
            n += h / 6.0 * V * (cos(psi) + 2 * cos(p2) + 2 * cos(p3) + cos(p4))
            e += h / 6.0 * V * (sin(psi) + 2 * sin(p2) + 2 * sin(p3) + sin(p4))
            psi += h / 6.0 * (a1 + 2 * r2 + 2 * r3 + r4)
            r += h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
    return TurnState(
        north_m=n + wind_n_mps * duration_s,
        east_m=e + wind_e_mps * duration_s,
        heading_rad=wrap_pi_scalar(psi),
        airspeed_mps=V,
        turn_rate_rad_s=r,
    )


def advance_model(
    state: VehicleState,
    cmd_rad: float,
    model: TurnModel,
    duration_s: float,
    wind_n_mps: float = 0.0,
    wind_e_mps: float = 0.0,
) -> VehicleState:
    """Advance with ``model``: :func:`advance` (eq. 3, bit for bit) or the bank-limited turn."""
    if model.kind == "bank-limited":
        return advance_bank_limited(state, cmd_rad, model, duration_s, wind_n_mps, wind_e_mps)
    return advance(state, cmd_rad, model.alpha_psi, duration_s, wind_n_mps, wind_e_mps)


def turn_rate_now(state: VehicleState, cmd_rad: float, model: TurnModel) -> float:
    """Heading rate at ``state`` under ``cmd_rad`` [rad/s] (what ATTITUDE reports)."""
    if model.kind == "bank-limited":
        return turn_rate_of(state)
    return model.alpha_psi * wrap_pi_scalar(cmd_rad - state.heading_rad)


ISA_RANGE_M = (-5_000.0, 84_852.0)
"""Altitudes the ISA defines [m]; beyond them :func:`isa_density_ratio` holds its end values."""
_ISA_G_M_OVER_R = 9.80665 * 0.0289644 / 8.3144598  # g0 M / R* [K/m]
_ISA_LAYERS = (  # above the troposphere: (base altitude [m], base temperature [K], lapse [K/m])
    (11_000.0, 216.65, 0.0),
    (20_000.0, 216.65, 0.001),
    (32_000.0, 228.65, 0.0028),
    (47_000.0, 270.65, 0.0),
    (51_000.0, 270.65, -0.0028),
    (71_000.0, 214.65, -0.002),
)


def isa_density_ratio(alt_amsl_m: float) -> float:
    """ISA density over sea-level density at ``alt_amsl_m`` (sigma), > 0 at any altitude.

    The International Standard Atmosphere's layers, the altitude taken as
    geopotential; below and above :data:`ISA_RANGE_M` the end values hold.

    Raises
    ------
    ValueError
        ``alt_amsl_m`` is not a finite number.
    """
    if not math.isfinite(alt_amsl_m):
        raise ValueError(f"altitude must be a finite number, got {alt_amsl_m!r}")
    h = min(max(alt_amsl_m, ISA_RANGE_M[0]), ISA_RANGE_M[1])
    if h <= _ISA_LAYERS[0][0]:  # the troposphere
        t_ratio = 1.0 - 0.0065 * h / 288.15
        return float(t_ratio**4.255876)
    base = _ISA_LAYERS[0][0]
    t_k = _ISA_LAYERS[0][1]
    p_ratio = (1.0 - 0.0065 * base / 288.15) ** 4.255876 * t_k / 288.15  # at the tropopause
    for i, (base, t_base, lapse) in enumerate(_ISA_LAYERS):
        top = _ISA_LAYERS[i + 1][0] if i + 1 < len(_ISA_LAYERS) else ISA_RANGE_M[1]
        dh = min(h, top) - base
        if lapse == 0.0:
            t_k = t_base
            p_ratio *= math.exp(-_ISA_G_M_OVER_R * dh / t_base)
        else:
            t_k = t_base + lapse * dh
            p_ratio *= (t_k / t_base) ** (-_ISA_G_M_OVER_R / lapse)
        if h <= top:
            break
    return float(p_ratio * 288.15 / t_k)


def sitl_ground_speed_mps(airspeed_cruise_mps: float, alt_amsl_m: float) -> float:
    """Still-air ground speed of ArduPlane SITL flying ``AIRSPEED_CRUISE`` at ``alt_amsl_m``.

    AIRSPEED_CRUISE is an equivalent airspeed (EAS): a real aircraft flies the true
    airspeed ``EAS / sqrt(sigma)`` (23.7 m/s for 22 m/s at 1500 m). SITL flies
    ``EAS / sigma`` (25.5 m/s): measured, docs/emulation.md.
    """
    return airspeed_cruise_mps / isa_density_ratio(alt_amsl_m)
