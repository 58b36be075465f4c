"""The simulated world both hosts share: truth target, prior draw, noisy measurements.

Randomness is counter-based: every draw comes from its own generator seeded by
``(seed, stream, step, receiver)``, so the in-process simulation and the emulated
MAVLink fleet produce bit-identical noise whatever the process layout, the order
in which aircraft report, or which aircraft are alive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from muav_core import measurement, motion
from muav_core.config import Scenario
from muav_core.types import FloatArray, RadarMeasurement

_STREAM_PRIOR = 0
_STREAM_TRUTH = 1
_STREAM_MEAS = 2


def _rng(seed: int, *counter: int) -> np.random.Generator:
    return np.random.default_rng([seed, *counter])


@dataclass(frozen=True)
class Truth:
    """Truth target trajectory: states at ``k * dt_s``, CV motion in between.

    Attributes
    ----------
    dt_s : float
        Step between stored states [s].
    states : ndarray, shape (steps + 1, 4)
        ``[n, e, vn, ve]`` at ``t = k dt_s``; process noise (if on) enters at step boundaries.
    """

    dt_s: float
    states: FloatArray

    def at(self, t_s: float) -> FloatArray:
        """Truth state at any ``t_s`` in ``[0, steps * dt_s]`` (clamped beyond the end)."""
        k = min(max(int(math.floor(t_s / self.dt_s + 1e-9)), 0), len(self.states) - 1)
        tau = t_s - k * self.dt_s
        x = self.states[k]
        if tau == 0.0:
            return np.array(x, dtype=np.float64)
        out: FloatArray = motion.transition(tau) @ x
        return out


def make_truth(scenario: Scenario, seed: int, extra_steps: int = 2) -> Truth:
    """Truth over the scenario's duration (plus ``extra_steps`` of margin), seeded."""
    n = scenario.steps + extra_steps
    A = motion.transition(scenario.dt_s)
    states = np.empty((n + 1, 4))
    states[0] = scenario.target.state
    pn = scenario.process_noise
    L = None
    if pn.in_truth and pn.q > 0:
        L = np.linalg.cholesky(motion.process_noise(pn, scenario.dt_s))
    for k in range(n):
        x = A @ states[k]
        if L is not None:
            x = x + L @ _rng(seed, _STREAM_TRUTH, k).standard_normal(4)
        states[k + 1] = x
    return Truth(dt_s=scenario.dt_s, states=states)


def initial_prior(scenario: Scenario, seed: int) -> tuple[FloatArray, FloatArray]:
    """The tracker's prior ``x0 = target + N(0, diag(std^2))`` and ``P0 = diag(std^2)``.

    In the field ``[target]`` is the cue handed to the tracker; in simulation it is
    also the truth, hence the seeded perturbation.
    """
    std = np.asarray(scenario.filter.initial_std)
    x0 = np.asarray(scenario.target.state) + std * _rng(seed, _STREAM_PRIOR).standard_normal(4)
    return x0, np.diag(std**2)


def step_index(t_s: float, dt_s: float) -> int:
    """Index of the measurement epoch ``t_s = k dt_s``."""
    return int(round(t_s / dt_s))


def synthesize(
    scenario: Scenario,
    seed: int,
    truth: Truth,
    t_s: float,
    receiver_id: int,
    rx_north_m: float,
    rx_east_m: float,
    rx_vn_mps: float,
    rx_ve_mps: float,
) -> RadarMeasurement:
    """A noisy bistatic measurement by receiver ``receiver_id`` at ``t_s`` (eqs. 1-2 + R)."""
    x = truth.at(t_s)
    r, rdot = measurement.predict(
        x, np.array([[rx_north_m, rx_east_m]]), np.array([[rx_vn_mps, rx_ve_mps]])
    )
    sr = math.sqrt(scenario.radar.range_var_m2)
    sd = math.sqrt(scenario.radar.range_rate_var_m2ps2)
    noise = _rng(seed, _STREAM_MEAS, step_index(t_s, scenario.dt_s), receiver_id).standard_normal(2)
    return RadarMeasurement(
        t_s=t_s,
        receiver_id=receiver_id,
        range_m=float(r[0]) + sr * float(noise[0]),
        range_rate_mps=float(rdot[0]) + sd * float(noise[1]),
        range_std_m=sr,
        range_rate_std_mps=sd,
        rx_north_m=rx_north_m,
        rx_east_m=rx_east_m,
        rx_vn_mps=rx_vn_mps,
        rx_ve_mps=rx_ve_mps,
    )
