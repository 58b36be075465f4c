r"""Interacting multiple model (IMM) filter of one target hypothesis (``[filter] motion = "imm"``).

Two constant-velocity models share the state ``[n, e, v_n, v_e]``: the scenario's
(``[process_noise]``, the quiet target) and one of white-noise acceleration
``[filter] imm_q_high`` (a target in a turn or accelerating), with a Markov switch of
probability ``imm_switch_probability`` per epoch between them. Both are today's
:class:`~muav_core.tracker.Tracker`, each with its own gate and, with detection as it
is, its own PDA.

filterpy's :class:`~filterpy.kalman.IMMEstimator` does the IMM: the mixing before each
prediction, the model probabilities and the combined estimate
:math:`\hat x = \sum_j \mu_j \hat x_j`,
:math:`P = \sum_j \mu_j (P_j + (\hat x_j - \hat x)(\hat x_j - \hat x)^T)`. It calls
``update(z)`` and reads ``likelihood`` of each model, while muav's update is not a
``z``: an epoch's measurements are screened, gated per receiver and, with clutter,
associated by PDA, and each receiver is linearised at its own position. So each model
is handed to it through an adapter (:class:`_Model`) whose ``update`` runs the
Tracker's update on the epoch and whose ``likelihood`` is the model's score of the epoch
at its prediction (the joint Gaussian, or the PDA scan likelihood), taken before the
update and scaled by a common factor so that 250 receivers do not underflow (the
probabilities are normalised, a common factor cancels).

The hypothesis' likelihood (its score in :mod:`muav_core.trackmanager`) is the
mixture's, :math:`\log \sum_j \bar c_j L_j` with :math:`\bar c` the predicted model
probabilities.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from filterpy.kalman import IMMEstimator

from muav_core.config import ProcessNoise, Scenario
from muav_core.tracker import Tracker, UpdateReport
from muav_core.types import FloatArray, RadarMeasurement, TargetEstimate

MODEL_NAMES = ("cv", "manoeuvre")
"""The IMM's models in order: the scenario's CV filter, the high process-noise one."""


class _Model:
    """A Tracker as filterpy's IMMEstimator sees a filter (``x``, ``P``, ``predict``,
    ``update``, ``likelihood``); the time to predict to is set before each epoch."""

    def __init__(self, tracker: Tracker) -> None:
        self.tracker = tracker
        self.t_next_s = tracker.t_s
        self.likelihood = 1.0
        self.log_l = 0.0  # this epoch's score, less the models' largest (set before update)
        self.report: UpdateReport | None = None

    @property
    def x(self) -> FloatArray:
        return self.tracker.estimate.x

    @x.setter
    def x(self, value: FloatArray) -> None:
        self.tracker.set_state(value, self.tracker.estimate.P)

    @property
    def P(self) -> FloatArray:  # noqa: N802 (filterpy's name)
        return self.tracker.estimate.P

    @P.setter
    def P(self, value: FloatArray) -> None:  # noqa: N802
        self.tracker.set_state(self.tracker.estimate.x, value)

    def predict(self, u: Any = None) -> None:
        self.tracker.predict(self.t_next_s)

    def update(self, z: Sequence[RadarMeasurement]) -> None:
        self.report = self.tracker.update(z)
        self.likelihood = math.exp(self.log_l)


class ImmTracker:
    """The IMM of one hypothesis, with the interface of :class:`~muav_core.tracker.Tracker`.

    Parameters
    ----------
    x0, P0, t0_s
        Prior mean, covariance and time, as for the Tracker.
    process_noise : ProcessNoise
        The quiet model's (``[process_noise]``).
    q_high : float
        White-noise acceleration spectral density of the manoeuvre model [m^2/s^3].
    switch_probability : float
        Probability per epoch of leaving a model for the other.
    gate_probability, iterations, p_detect, clutter_density
        Of each model's Tracker.
    """

    def __init__(
        self,
        x0: FloatArray,
        P0: FloatArray,
        t0_s: float,
        process_noise: ProcessNoise,
        q_high: float,
        switch_probability: float,
        gate_probability: float = 0.9999,
        iterations: int = 1,
        p_detect: float = 1.0,
        clutter_density: float = 0.0,
    ) -> None:
        high = ProcessNoise(model="wna", q=q_high)
        self._models = [
            _Model(Tracker(x0, P0, t0_s, pn, gate_probability, iterations, p_detect,
                           clutter_density))
            for pn in (process_noise, high)
        ]  # fmt: skip
        p = switch_probability
        M = np.array([[1.0 - p, p], [p, 1.0 - p]])
        # Starting probabilities: the quiet model's stationary share would be 1/2 for a
        # symmetric switch; a track starts at rest in the quiet one, as the prior assumes.
        self._imm = IMMEstimator(self._models, np.array([0.9, 0.1]), M)
        self._t_s = float(t0_s)
        self.rejected = self._models[0].tracker.rejected
        self.applied = 0

    @property
    def pda(self) -> bool:
        return self._models[0].tracker.pda

    @property
    def t_s(self) -> float:
        """Time of the current estimate [s]."""
        return self._t_s

    @property
    def model_probabilities(self) -> tuple[float, ...]:
        """The models' probabilities (:data:`MODEL_NAMES` order) after the last epoch."""
        return tuple(float(v) for v in self._imm.mu)

    @property
    def estimate(self) -> TargetEstimate:
        """The combined posterior (moment-matched mixture of the models)."""
        return TargetEstimate(t_s=self._t_s, x=np.array(self._imm.x, dtype=np.float64),
                              P=np.array(self._imm.P, dtype=np.float64))  # fmt: skip

    def predict(self, t_s: float) -> None:
        """Mix, then predict every model to ``t_s`` (filterpy's IMM prediction)."""
        if t_s - self._t_s <= 1e-9:
            if t_s - self._t_s < -1e-9:
                raise ValueError(f"cannot predict backwards from {self._t_s} s to {t_s} s")
            return
        for m in self._models:
            m.t_next_s = t_s
        self._imm.predict()
        self._imm.P = 0.5 * (self._imm.P + self._imm.P.T)
        self._t_s = float(t_s)

    def predicted(self, t_s: float) -> TargetEstimate:
        """The combined estimate predicted to ``t_s``, without changing the filter."""
        if t_s - self._t_s <= 1e-9:
            return self.estimate
        other = copy.deepcopy(self)
        other.predict(t_s)
        return other.estimate

    def _scores(self, t_s: float, meas: Sequence[RadarMeasurement]) -> list[float]:
        return [m.tracker.score(t_s, meas) for m in self._models]

    def score(self, t_s: float, measurements: Sequence[RadarMeasurement]) -> float:
        """The mixture's log-likelihood :math:`\\log \\sum_j \\bar c_j L_j` at ``t_s``."""
        other = copy.deepcopy(self)
        other.predict(t_s)
        lls = np.array(other._scores(t_s, measurements))
        with np.errstate(divide="ignore"):
            v = float(np.logaddexp.reduce(lls + np.log(other._imm.cbar)))
        return v if math.isfinite(v) else -math.inf

    def update(self, measurements: Sequence[RadarMeasurement]) -> UpdateReport:
        """One epoch: predict to it, each model's update, the model probabilities."""
        if not measurements:
            return UpdateReport(t_s=self._t_s, applied=())
        t_s = max(min(m.t_s for m in measurements), self._t_s)
        self.predict(t_s)
        lls = self._scores(t_s, measurements)
        finite = [v for v in lls if math.isfinite(v)]
        if not finite:
            lls = [0.0] * len(lls)  # no model explains the epoch: keep the probabilities
        else:
            lls = [v if math.isfinite(v) else min(finite) - 745.0 for v in lls]
        offset = max(lls)
        for m, v in zip(self._models, lls, strict=True):
            m.log_l = v - offset
        self._imm.update(measurements)
        self._imm.P = 0.5 * (self._imm.P + self._imm.P.T)
        rep = self._models[0].report
        assert rep is not None
        self.applied += len(rep.applied)
        return rep


def make_filter(scenario: Scenario, x0: FloatArray, P0: FloatArray, t0_s: float
                ) -> Tracker | ImmTracker:
    """The filter of one hypothesis as ``[filter] motion`` says: the EKF or the IMM."""
    f, r = scenario.filter, scenario.radar
    if f.motion == "imm":
        return ImmTracker(x0, P0, t0_s, scenario.process_noise, f.imm_q_high,
                          f.imm_switch_probability, f.gate_probability, f.iterations,
                          r.p_detect, r.clutter_density)  # fmt: skip
    return Tracker(x0, P0, t0_s, scenario.process_noise, f.gate_probability, f.iterations,
                   r.p_detect, r.clutter_density)  # fmt: skip
