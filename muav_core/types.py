"""Domain types shared by every package. SI units, unit-suffixed names.

Frames: local NED at the base station (x = north, y = east, metres); headings
in radians clockwise from north. Nothing here knows MAVLink encodings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VehicleState:
    """State of one aircraft under the first-order heading autopilot (paper eq. 3).

    Attributes
    ----------
    north_m, east_m : float
        Position in the local NED frame [m].
    heading_rad : float
        Heading psi, clockwise from north [rad], wrapped to [-pi, pi).
    airspeed_mps : float
        Constant airspeed V [m/s].
    """

    north_m: float
    east_m: float
    heading_rad: float
    airspeed_mps: float


@dataclass(frozen=True)
class RadarMeasurement:
    """One receiver's bistatic measurement of one target, in range units.

    It is self-contained: the receiver's position and ground velocity at the
    time of validity travel with it, so applying it never depends on telemetry
    that arrived at another moment.

    Attributes
    ----------
    t_s : float
        Time of validity on the vehicles' clock [s].
    receiver_id : int
        Receiver (MAVLink sysid of the aircraft that made it).
    range_m : float
        Bistatic range ``R_b + R_i = c * tau`` [m].
    range_rate_mps : float
        Bistatic range rate ``dR_b/dt + dR_i/dt = -(c / f_c) f_D`` [m/s].
    range_std_m, range_rate_std_mps : float
        Measurement noise standard deviations.
    rx_north_m, rx_east_m : float
        Receiver position at ``t_s`` [m].
    rx_vn_mps, rx_ve_mps : float
        Receiver ground velocity at ``t_s`` [m/s].
    target_id : int
        Which target this measures (one target in the paper).
    """

    t_s: float
    receiver_id: int
    range_m: float
    range_rate_mps: float
    range_std_m: float
    range_rate_std_mps: float
    rx_north_m: float
    rx_east_m: float
    rx_vn_mps: float
    rx_ve_mps: float
    target_id: int = 0


@dataclass(frozen=True)
class TargetEstimate:
    """The tracker's posterior ``x_{k|k}, P_{k|k}`` at ``t_s``; state [n, e, vn, ve]."""

    t_s: float
    x: FloatArray
    P: FloatArray
