"""The simulated world both hosts share: truth target, prior draw, noisy measurements.

The truth flies at constant velocity between the ``[[target.manoeuvre]]`` segments of
the scenario and follows each (a coordinated turn and/or an along-track acceleration)
in closed form. With ``[radar] p_detect < 1`` or ``clutter_per_epoch > 0`` a receiver's
epoch is a scan (:func:`scan`): the target's detection with probability ``p_detect``
and a Poisson number of false alarms uniform over the receiver's delay/Doppler window.

Randomness is counter-based: every draw comes from its own generator seeded by
``(seed, stream, step, receiver)``, so the in-process simulation and the emulated
MAVLink fleet produce bit-identical noise whatever the process layout, the order
in which aircraft report, or which aircraft are alive.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from muav_core import measurement, motion
from muav_core.config import Manoeuvre, Scenario
from muav_core.types import FloatArray, RadarMeasurement

_STREAM_PRIOR = 0
_STREAM_TRUTH = 1
_STREAM_MEAS = 2
_STREAM_DETECT = 3  # detected or not, per (step, receiver)
_STREAM_CLUTTER = 4  # false alarms, per (step, receiver)


def _segment(x: FloatArray, tau_s: float, turn_rad_s: float, accel_mps2: float) -> FloatArray:
    r"""The state ``tau_s`` after ``x`` in a coordinated turn with along-track acceleration.

    Closed form: with the velocity written as the complex number :math:`v_n + i v_e =
    v e^{i\psi}` (heading clockwise from north), speed :math:`v_0 + a s` and heading
    :math:`\psi_0 + \omega s`,

    .. math::

        p(\tau) = p_0 + e^{i\psi_0} \int_0^\tau (v_0 + a s) e^{i \omega s} ds
        = p_0 + e^{i\psi_0} \left[(v_0 + a\tau) \frac{e^{i\omega\tau}}{i\omega}
          - \frac{v_0}{i\omega} + a \frac{e^{i\omega\tau} - 1}{\omega^2}\right],

    and :math:`\omega = 0` the straight line :math:`p_0 + e^{i\psi_0}(v_0\tau + a\tau^2/2)`.
    :math:`e^{i\theta} - 1` is evaluated as :math:`-2\sin^2(\theta/2) + i \sin\theta`
    so a slow turn keeps its precision.
    """
    if tau_s <= 0.0:
        return np.array(x, dtype=np.float64)
    v0 = math.hypot(x[2], x[3])
    if turn_rad_s == 0.0 and accel_mps2 == 0.0:
        out: FloatArray = motion.transition(tau_s) @ x
        return out
    u = complex(x[2], x[3]) / v0 if v0 > 0.0 else complex(1.0, 0.0)
    v1 = v0 + accel_mps2 * tau_s
    if turn_rad_s == 0.0:
        dp = u * (v0 * tau_s + 0.5 * accel_mps2 * tau_s * tau_s)
        w = u * v1
    else:
        th = turn_rad_s * tau_s
        em1 = complex(-2.0 * math.sin(0.5 * th) ** 2, math.sin(th))  # e^{i th} - 1
        iw = complex(0.0, turn_rad_s)
        # v1 e^{i th} / (i w) - v0 / (i w) = (v1 em1 + v1 - v0) / (i w)
        integral = (v1 * em1 + (v1 - v0)) / iw + accel_mps2 * em1 / turn_rad_s**2
        dp = u * integral
        w = u * (em1 + 1.0) * v1
    return np.array([x[0] + dp.real, x[1] + dp.imag, w.real, w.imag])


def propagate(
    x: FloatArray, t0_s: float, t1_s: float, manoeuvres: tuple[Manoeuvre, ...]
) -> FloatArray:
    """The truth's state at ``t1_s`` from ``x`` at ``t0_s``, following the manoeuvres.

    Straight at constant velocity outside the ``[[target.manoeuvre]]`` segments, each
    segment in closed form (:func:`_segment`); exact at any time, not stepped.
    """
    t = t0_s
    out = np.array(x, dtype=np.float64)
    for m in manoeuvres:
        if m.end_s <= t or t >= t1_s:
            continue
        if m.t_s > t:
            nxt = min(m.t_s, t1_s)
            out = _segment(out, nxt - t, 0.0, 0.0)
            t = nxt
        if t >= t1_s:
            break
        nxt = min(m.end_s, t1_s)
        out = _segment(out, nxt - t, math.radians(m.turn_rate_dps), m.accel_mps2)
        t = nxt
    if t < t1_s:
        out = _segment(out, t1_s - t, 0.0, 0.0)
    return out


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
    manoeuvres: tuple[Manoeuvre, ...] = ()

    def at(self, t_s: float) -> FloatArray:
        """Truth state at any ``t_s`` in ``[0, steps * dt_s]`` (clamped beyond the end)."""
        k = min(max(int(math.floor(t_s / self.dt_s + 1e-9)), 0), len(self.states) - 1)
        tau = t_s - k * self.dt_s
        x = self.states[k]
        if tau == 0.0:
            return np.array(x, dtype=np.float64)
        if self.manoeuvres:
            return propagate(x, k * self.dt_s, t_s, self.manoeuvres)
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
    man = scenario.target.manoeuvre
    for k in range(n):
        if man:
            x = propagate(states[k], k * scenario.dt_s, (k + 1) * scenario.dt_s, man)
        else:
            x = A @ states[k]
        if L is not None:
            x = x + L @ _rng(seed, _STREAM_TRUTH, k).standard_normal(4)
        states[k + 1] = x
    return Truth(dt_s=scenario.dt_s, states=states, manoeuvres=man)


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


def scan(
    scenario: Scenario,
    seed: int,
    truth: Truth,
    t_s: float,
    receiver_id: int,
    rx_north_m: float,
    rx_east_m: float,
    rx_vn_mps: float,
    rx_ve_mps: float,
) -> list[RadarMeasurement]:
    """Receiver ``receiver_id``'s scan at ``t_s``: zero, one or several detections.

    The target's detection (:func:`synthesize`, the same noise) is kept with probability
    ``[radar] p_detect``; ``Poisson(clutter_per_epoch)`` false alarms are drawn uniform
    over a window of ``window_range_m`` by ``window_range_rate_mps`` centred on the
    target's true bistatic range and range rate (the receiver's processing window
    steered on the target, so that the clutter is where the tracker looks). Each draw
    has its own counter-based stream, so the target's detection is the same number
    whatever the clutter. The order is shuffled (the detection is not always first).
    With ``p_detect = 1`` and no clutter this is ``[synthesize(...)]``.
    """
    true = synthesize(scenario, seed, truth, t_s, receiver_id, rx_north_m, rx_east_m,
                      rx_vn_mps, rx_ve_mps)  # fmt: skip
    radar = scenario.radar
    if radar.detection_is_perfect:
        return [true]
    k = step_index(t_s, scenario.dt_s)
    out: list[RadarMeasurement] = []
    if _rng(seed, _STREAM_DETECT, k, receiver_id).random() < radar.p_detect:
        out.append(true)
    if radar.clutter_per_epoch > 0.0:
        rng = _rng(seed, _STREAM_CLUTTER, k, receiver_id)
        n = int(rng.poisson(radar.clutter_per_epoch))
        x = truth.at(t_s)
        r, rdot = measurement.predict(
            x, np.array([[rx_north_m, rx_east_m]]), np.array([[rx_vn_mps, rx_ve_mps]])
        )
        u = rng.uniform(-0.5, 0.5, (n, 2))
        for du, dd in u:
            out.append(dataclasses.replace(
                true,
                range_m=float(r[0]) + radar.window_range_m * float(du),
                range_rate_mps=float(rdot[0]) + radar.window_range_rate_mps * float(dd),
            ))  # fmt: skip
        order = rng.permutation(len(out))
        out = [out[i] for i in order]
    return out
