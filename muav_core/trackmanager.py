r"""One track manager: initiation, hypotheses, confirmation, integrity and deletion.

``muav simulate``, the ground station and replay hand it epochs
(:meth:`TrackManager.step`) and read its decisions; it never reads a clock and
draws no random number, so the same measurements always give the same track.
Split into small parts in the manner of Stone Soup's initiators, updaters and
deleters:

Initiation
    From a prior (``[filter] prior = "scenario"``, the paper's set-up), one
    hypothesis: the EKF (:class:`~muav_core.tracker.Tracker`) starts from it. When
    that prior, predicted to the first epoch, has a position standard deviation
    above ``[track] initiate_pos_std_m`` (a station restarted late in a flight), and
    always without a prior (``prior = "none"``) or after a track was lost, every
    state consistent with the epoch (:func:`muav_core.initiation.solutions`: with
    two receivers the truth and its mirror images) becomes a hypothesis with weight
    :math:`N(x_h;\ \bar x, \bar P + P_h)` under the stale prior, or equal weights
    without one. A stale prior is only predicted through epochs that cannot be
    initiated from (one receiver: the first aircraft up, alone), never filtered on by
    them, and the track stays ``tentative`` until one can.
Scoring
    Each hypothesis :math:`h` is filtered on by its own EKF; before its update the
    epoch's measurements are scored by their joint predictive likelihood

    .. math::

        \ell_h = \log N\!\left(z;\ h(x_{h,k|k-1}),\ S_h\right), \qquad
        S_h = H_h P_{h,k|k-1} H_h^T + R,

    and the log-weights add up: :math:`\log w_h \mathrel{+}= \ell_h`, normalised to
    probabilities :math:`\pi_h` (computed in information form, so a team of 250
    receivers costs a 4 x 4 solve: :math:`\log\det S = \log\det R + \log\det(I + P M)`,
    :math:`y^T S^{-1} y = y^T R^{-1} y - b^T P^+ b` with :math:`M = H^T R^{-1} H`,
    :math:`b = H^T R^{-1} y`). All hypotheses are scored on the same measurements
    (finite, one per receiver, not stale), whether or not their gate passes them.
Pruning and merging
    Hypotheses under ``prune_probability`` are deleted; two whose states (position
    and velocity) are within 3 standard deviations (Mahalanobis) are one (the
    probabilities add);
    at most ``max_hypotheses`` are kept.
Watch
    With two receivers an epoch has as many measurements as unknowns, and a mirror
    solution besides the target; where the two meet (the receivers' geometry passes
    through a degenerate one) a single EKF can slide from one onto the other, and stay
    consistent with every measurement after. Every ``watch_epochs`` epochs the epoch's
    solutions are searched again, and each that no hypothesis holds (within 3 standard
    deviations) is born as a hypothesis with probability ``2 prune_probability``, and is
    not pruned for its first ``2 confirm_epochs`` updates, so that the measurements
    that follow can raise it. A newborn that takes all but ``keep_probability`` from a
    confirmed hypothesis makes the track ambiguous again. Only for a confirmed track
    initiated from measurements: one that started from a given prior (the paper's
    set-up) is left to it, every number unchanged.
Integrity
    The leading hypothesis' innovations are tested over the last
    ``integrity_window`` epochs: every measurement the gate tested adds its
    :math:`y_i^T S_i^{-1} y_i` (capped at the gate, so one wild value counts as a
    gated one) to a sum of 2 degrees of freedom each; the test fails when the sum
    exceeds the chi-square quantile of ``1 - integrity_false_alarm``. An epoch in
    which some receivers are gated counts with those receivers at the gate value:
    partly gated epochs are seen. A failing test fails the hypothesis when the measurements
    the gate passed are consistent on their own (the gated ones made it fail: the
    prediction is off the target); when they fail too the noise model is wrong and the
    track, held, is ``inconsistent`` (a warning, :meth:`TrackManager._integrity_ok`).
    A few passed measurements of a noise larger than the assumed, truncated at the gate,
    look consistent, so a young window (not full, and fewer than :data:`_MIN_PASSED`
    passed measurements) is not judged so; from its first epoch on, a hypothesis fails
    when more measurements fall far beyond the gate (25 times it) than a held track with
    5 times the assumed noise gives: a jump is seen at once, a noise level is not.
    A failed hypothesis is deleted; when none is left
    the track is ``lost`` and the next epoch initiates it again, without a prior
    (``[track] integrity = false``: never).
Status
    ``tentative`` (no hypothesis yet, or one too young to confirm), ``ambiguous``
    (more than one hypothesis, none at ``confirm_probability``), ``confirmed``
    (one hypothesis at ``confirm_probability`` for at least ``confirm_epochs``
    updates; it stays confirmed, and the leading hypothesis whatever the others hold,
    while it keeps at least ``keep_probability``) and ``lost`` (the epoch at which the
    last hypothesis failed).
    Judged from the measurements alone: the truth never enters.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from muav_core import initiation
from muav_core.config import Scenario
from muav_core.imm import ImmTracker, make_filter
from muav_core.tracker import (
    REJECT_REASONS,
    Tracker,
    UpdateReport,
    chi2_gate_2dof,
    is_finite_measurement,
    log_likelihood,
)

__all__ = ["TRACK_STATUSES", "HypothesisView", "TrackManager", "TrackStep", "describe",
           "log_likelihood"]  # fmt: skip
from muav_core.types import FloatArray, RadarMeasurement, TargetEstimate
from muav_core.world import initial_prior

TRACK_STATUSES = ("tentative", "ambiguous", "confirmed", "lost")
_TIME_EPS_S = 1e-9
_MERGE_D2 = 9.0  # 3 standard deviations: two hypotheses this close are one


@dataclass(frozen=True)
class HypothesisView:
    """One hypothesis as the outside sees it: its id, probability, estimate and age.

    ``updates``: epochs it has been filtered on; ``born``: by the two-receiver watch.
    """

    hid: int
    probability: float
    estimate: TargetEstimate
    updates: int = 0
    born: bool = False


@dataclass(frozen=True)
class TrackStep:
    """What one :meth:`TrackManager.step` did.

    Attributes
    ----------
    report : UpdateReport
        The measurements applied to (and rejected by) the leading hypothesis; at an
        initiation, those it was initiated from.
    status : str
        One of :data:`TRACK_STATUSES` after the step.
    initiated : bool
        The hypotheses were (re)initiated from this epoch.
    hypotheses : tuple of HypothesisView
        The leading one first (:meth:`TrackManager.hypotheses`); empty while there is no
        track.
    """

    report: UpdateReport
    status: str
    initiated: bool
    hypotheses: tuple[HypothesisView, ...]
    model_probabilities: tuple[float, ...] = ()
    inconsistent: bool = False


def _same(x: FloatArray, P: FloatArray, other: TargetEstimate) -> bool:
    """Two states within 3 standard deviations of each other (Mahalanobis, full state)."""
    d = x - other.x
    try:
        return float(d @ np.linalg.solve(P + other.P, d)) < _MERGE_D2
    except np.linalg.LinAlgError:
        return False


class _Hypothesis:
    __slots__ = ("hid", "tracker", "log_w", "updates", "window", "born", "misses")

    def __init__(self, hid: int, tracker: Tracker | ImmTracker, log_w: float, window: int) -> None:
        self.hid = hid
        self.tracker = tracker
        self.log_w = log_w
        self.updates = 0
        # each epoch's capped NIS sum and dof, measurements beyond the wide gate, tested,
        # and the NIS sum and dof of the measurements the gate passed
        self.window: deque[tuple[float, int, int, int, float, int]] = deque(maxlen=window)
        # scans (PDA): (receivers with no detection in the gate, receivers that reported)
        self.misses: deque[tuple[int, int]] = deque(maxlen=window)
        self.born = False  # by the two-receiver watch


class TrackManager:
    """The track of one target from bistatic range / range rate (module docstring).

    Parameters
    ----------
    scenario : Scenario
        Supplies the process noise, the gate, the ``[filter]`` prior settings and
        the ``[track]`` settings.
    seed : int
        Seed of the scenario's prior (ignored with ``prior = "none"``).
    t0_s : float
        Time of the prior [s].
    prior : (x, P) or None, optional
        A prior to start from instead of the scenario's (``None``: the scenario's,
        or none with ``[filter] prior = "none"``).
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        t0_s: float = 0.0,
        prior: tuple[FloatArray, FloatArray] | None = None,
    ) -> None:
        self.scenario = scenario
        self.cfg = scenario.track
        f = scenario.filter
        self._gate = chi2_gate_2dof(f.gate_probability)
        # Lost or inconsistent is judged at the filter's gate, or at 0.9999 without one
        # (gate_probability = 1): a measurement beyond it is one the track does not explain.
        self._judge_gate = chi2_gate_2dof(min(f.gate_probability, 0.9999))
        self._wide_gate = HELD_NOISE_SCALE**2 * self._judge_gate
        # A held track whose noise is up to HELD_NOISE_SCALE times the assumed puts a
        # receiver's measurement beyond the wide gate only when it missed the target or
        # the innovation fell beyond the judging gate's quantile at that scale.
        p_judge = 1.0 - math.exp(-0.5 * self._judge_gate)
        self._p_far = 1.0 - scenario.radar.p_detect * p_judge
        self._hyps: list[_Hypothesis] = []
        self._next_id = 1
        self._prior: tuple[FloatArray, FloatArray] | None = None
        if prior is not None:
            self._prior = prior
        elif f.prior == "scenario":
            self._prior = initial_prior(scenario, seed)
        self._first = True  # the prior still waits for its first epoch
        if self._prior is not None:
            x0, P0 = self._prior
            self._add(make_filter(scenario, x0, P0, t0_s), 0.0)
        self._t_s = float(t0_s)
        self.status = "tentative"
        self.history: list[tuple[float, str]] = [(float(t0_s), "tentative")]
        self._confirmed_hid: int | None = None
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self.applied = 0
        self.initiations = 0
        self.losses = 0
        self.births = 0  # hypotheses born by the two-receiver watch
        self._since_watch = 0
        self.max_hypotheses_seen = len(self._hyps)
        self.inconsistent = False  # the leading hypothesis' windowed NIS fails, track held
        self.inconsistent_epochs = 0
        self.warnings: list[tuple[float, str]] = []
        p_gate = min(f.gate_probability, 1.0)
        self._p_miss = 1.0 - scenario.radar.p_detect * p_gate
        self._scans = not scenario.radar.detection_is_perfect

    # ------------------------------------------------------------------ state
    @property
    def t_s(self) -> float:
        """Time of the latest epoch (or of the prior before any) [s]."""
        return self._t_s

    @property
    def has_track(self) -> bool:
        """At least one hypothesis lives."""
        return bool(self._hyps)

    @property
    def estimate(self) -> TargetEstimate | None:
        """The leading hypothesis' posterior (None while there is no track)."""
        return self._hyps[0].tracker.estimate if self._hyps else None

    def hypotheses(self) -> tuple[HypothesisView, ...]:
        """Every hypothesis: the leading one first (the confirmed one while the track is
        confirmed, else the most probable), the others most probable first."""
        probs = self._probabilities()
        return tuple(HypothesisView(h.hid, float(p), h.tracker.estimate, h.updates, h.born)
                     for h, p in zip(self._hyps, probs, strict=True))  # fmt: skip

    def predicted(self, t_s: float) -> TargetEstimate | None:
        """The leading hypothesis predicted to ``t_s`` (None while there is no track)."""
        return self._hyps[0].tracker.predicted(t_s) if self._hyps else None

    def confirmed_at_s(self) -> float | None:
        """Time the track was first confirmed (None if never)."""
        return next((t for t, s in self.history if s == "confirmed"), None)

    def summary(self) -> dict[str, object]:
        """What ``summary.json`` says of the track (``track`` key)."""
        return {
            "status": self.status,
            "confirmed_at_s": self.confirmed_at_s(),
            "history": [{"t_s": t, "status": s} for t, s in self.history],
            "initiations": self.initiations,
            "losses": self.losses,
            "births": self.births,
            "hypotheses": len(self._hyps),
            "max_hypotheses": self.max_hypotheses_seen,
            "leading_probability": float(self._probabilities()[0]) if self._hyps else None,
            "inconsistent_epochs": self.inconsistent_epochs,
            "warnings": [{"t_s": t, "warning": w} for t, w in self.warnings],
        }

    # ------------------------------------------------------------------ internals
    def _add(self, tracker: Tracker | ImmTracker, log_w: float) -> None:
        self._hyps.append(_Hypothesis(self._next_id, tracker, log_w, self.cfg.integrity_window))
        self._next_id += 1

    def _probabilities(self) -> FloatArray:
        if not self._hyps:
            return np.zeros(0)
        lw = np.array([h.log_w for h in self._hyps])
        lw = lw - np.max(lw)
        p = np.exp(lw)
        out: FloatArray = p / np.sum(p)
        return out

    def _screen(
        self, measurements: Sequence[RadarMeasurement], rejected: list[tuple[int, str]]
    ) -> list[RadarMeasurement]:
        """Finite, one per receiver, not older than the track: what every hypothesis scores."""
        out: list[RadarMeasurement] = []
        seen: set[int] = set()
        for m in measurements:
            if not is_finite_measurement(m):
                rejected.append((m.receiver_id, "non_finite"))
            elif m.t_s < self._t_s - _TIME_EPS_S:
                rejected.append((m.receiver_id, "stale"))
            elif m.receiver_id in seen and not self._scans:
                rejected.append((m.receiver_id, "duplicate"))
            else:
                seen.add(m.receiver_id)
                out.append(m)
        return out

    def _set_status(self, t_s: float, status: str) -> None:
        if status != self.status:
            self.status = status
            self.history.append((float(t_s), status))

    def _one_each(self, meas: list[RadarMeasurement]) -> list[RadarMeasurement]:
        """What an initiation (and the watch) solves from: every measurement; with scans,
        the detections of the receivers that reported exactly one (a receiver with several
        cannot say which is the target; a lone false alarm gives a state the integrity
        test removes)."""
        if not self._scans:
            return meas
        counts = Counter(m.receiver_id for m in meas)
        return [m for m in meas if counts[m.receiver_id] == 1]

    def _initiate(
        self, t_s: float, meas: list[RadarMeasurement], prior: TargetEstimate | None
    ) -> bool:
        """Hypotheses from every solution of this epoch; False when there is none."""
        f = self.scenario.filter
        if len({m.receiver_id for m in meas}) < 2:
            return False  # no state from one receiver (initiation.solutions finds none)
        centre, half = initiation.search_box(meas, f.search_area_m)
        sols = initiation.solutions(meas, centre, half, f.speed_std_mps)
        if not sols:
            return False
        self._hyps = []
        for s in sols:
            log_w = 0.0
            if prior is not None:
                d = s.x - prior.x
                C = prior.P + s.P
                sign, logdet = np.linalg.slogdet(C)
                try:
                    q = float(d @ np.linalg.solve(C, d))
                except np.linalg.LinAlgError:
                    q = math.inf
                log_w = -0.5 * (q + logdet) if sign > 0 and math.isfinite(q) else -math.inf
            tr = make_filter(self.scenario, s.x, s.P, t_s)
            self._add(tr, log_w)
        if all(h.log_w == -math.inf for h in self._hyps):
            for h in self._hyps:
                h.log_w = 0.0  # the prior excludes every solution: it is wrong, not the data
        self._normalise_and_prune()
        self.initiations += 1
        return True

    def _normalise_and_prune(self) -> None:
        if not self._hyps:
            return
        _renormalise(self._hyps)
        self._hyps.sort(key=lambda h: (-h.log_w, h.hid))
        # Merge: a less probable hypothesis within 3 sigma of a more probable one is it.
        kept: list[_Hypothesis] = []
        for h in self._hyps:
            e = h.tracker.estimate
            for k in kept:
                if _same(e.x, e.P, k.tracker.estimate):
                    k.log_w = float(np.logaddexp(k.log_w, h.log_w))
                    break
            else:
                kept.append(h)
        pp = self.cfg.prune_probability
        floor = math.log(pp) if pp > 0 else -math.inf
        # A newborn is kept through its first updates (_young): its score is held down then.
        self._hyps = [h for i, h in enumerate(kept) if i == 0 or h.log_w >= floor
                      or self._young(h)][: self.cfg.max_hypotheses]  # fmt: skip
        if len(self._hyps) < len(kept):
            _renormalise(self._hyps)
        self.max_hypotheses_seen = max(self.max_hypotheses_seen, len(self._hyps))

    def _young(self, h: _Hypothesis) -> bool:
        """Born by the watch and updated fewer than twice ``confirm_epochs`` times."""
        return h.born and h.updates < 2 * self.cfg.confirm_epochs

    def _watch(self, t_s: float, meas: list[RadarMeasurement]) -> None:
        """Every ``watch_epochs``: a solution of this epoch that no hypothesis holds is born."""
        every = self.cfg.watch_epochs
        self._since_watch += 1
        if every <= 0 or self._since_watch < every:
            return
        self._since_watch = 0
        f = self.scenario.filter
        centre, half = initiation.search_box(meas, f.search_area_m)
        born = False
        # A coarser search than an initiation's: only a solution far from every hypothesis
        # is new, and the grid's minima are refined to the exact solutions either way.
        for sol in initiation.solutions(meas, centre, half, f.speed_std_mps, grid_n=121,
                                        n_starts=12):  # fmt: skip
            held = any(_same(sol.x, sol.P, h.tracker.estimate) for h in self._hyps)
            if held or len(self._hyps) >= self.cfg.max_hypotheses:
                continue
            tr = make_filter(self.scenario, sol.x, sol.P, t_s)
            # Probabilities are normalised here, so the newborn's share is 2 prune_probability.
            self._add(tr, math.log(2.0 * max(self.cfg.prune_probability, 1e-12)))
            self._hyps[-1].born = True
            self.births += 1
            born = True
        if born:
            self._normalise_and_prune()

    def _nis_ok(self, h: _Hypothesis) -> bool:
        """The windowed NIS within its ``1 - integrity_false_alarm`` quantile (an empty
        window, or one without a tested measurement, passes)."""
        total = sum(w[0] for w in h.window)
        dof = sum(w[1] for w in h.window)
        if dof == 0:
            return True
        return total <= initiation.chi2_quantile(dof, 1.0 - self.cfg.integrity_false_alarm)

    def _can_tell(self, h: _Hypothesis) -> bool:
        """The window can tell a lost track from a wrong noise level by the measurements
        the gate passed: it is full, or it holds :data:`_MIN_EPOCHS` epochs and
        :data:`_MIN_PASSED` passed measurements."""
        if len(h.window) >= self.cfg.integrity_window:
            return True
        passed = sum(w[5] for w in h.window) // 2
        return len(h.window) >= _MIN_EPOCHS and passed >= _MIN_PASSED

    def _integrity_ok(self, h: _Hypothesis) -> bool:
        """False when the hypothesis has lost the target (module docstring, "Integrity").

        Three tests, each of which a held track fails with probability about
        ``integrity_false_alarm`` whatever its noise level up to
        :data:`HELD_NOISE_SCALE` times the assumed:

        1. *Far*: measurements beyond the wide gate (:data:`HELD_NOISE_SCALE` squared
           times the gate), more of them than a held track gives (binomial tail of the
           window's count, each at ``1 - p_detect P_judge``, ``P_judge`` the judging
           gate's probability: the rate of a held track whose noise is
           :data:`HELD_NOISE_SCALE` times the assumed). Judged from the first epoch on:
           a jump of the target is seen at once.
        2. *Gated*: the windowed NIS (gated measurements at the gate value) above its
           quantile says the innovations are too large; whether the track is lost or
           its noise model wrong is told by the measurements that the gate passed
           (without a gate, the 0.9999 one). If their NIS alone is within its
           :data:`_UNGATED_LEVEL` quantile, the gated ones made the test fail: the
           prediction is off the target and the track is lost. If it fails too, every
           measurement is too far from a prediction that follows them: the track is
           held and the noise model is wrong (:attr:`inconsistent`, a warning, no loss)
           -- unless half of the window's measurements are far. Passed measurements of
           a noise larger than the assumed, truncated at the gate, look consistent when
           they are few, so this verdict waits until :meth:`_can_tell` (a young track
           with large innovations is judged by the far test alone until then).
        3. *Missed*, with scans: more receivers without a detection in the gate than
           ``1 - p_detect p_gate`` explains (binomial tail under
           ``integrity_false_alarm``).

        A scan that lost parts on the link enters none of the three: its target may be in
        a lost packet.
        """
        far = sum(w[2] for w in h.window)
        tested = sum(w[3] for w in h.window)
        if far and binomial_tail(far, tested, self._p_far) < self.cfg.integrity_false_alarm:
            return False
        if self._can_tell(h) and not self._nis_ok(h):
            if not tested or 2 * far >= tested:
                return False
            ungated = sum(w[4] for w in h.window)
            dof = sum(w[5] for w in h.window)
            if dof == 0 or ungated <= initiation.chi2_quantile(dof, _UNGATED_LEVEL):
                return False
        if self._scans and h.misses:
            k = sum(m for m, _ in h.misses)
            n = sum(r for _, r in h.misses)
            if k and binomial_tail(k, n, self._p_miss) < self.cfg.integrity_false_alarm:
                return False
        return True

    def _update_status(self, t_s: float) -> None:
        if not self._hyps:
            self._confirmed_hid = None
            if self.status != "lost":
                self._set_status(t_s, "tentative")
            return
        probs = self._probabilities()
        held = next((i for i, h in enumerate(self._hyps) if h.hid == self._confirmed_hid), None)
        if held is not None and probs[held] >= self.cfg.keep_probability:
            # Confirmed, it stays the leading hypothesis (estimate, plan, report) until a
            # challenger takes all but keep_probability from it.
            self._hyps.insert(0, self._hyps.pop(held))
            self._set_status(t_s, "confirmed")
            return
        lead = self._hyps[0]
        if probs[0] >= self.cfg.confirm_probability and lead.updates >= self.cfg.confirm_epochs:
            self._confirmed_hid = lead.hid
            self._set_status(t_s, "confirmed")
        else:
            self._confirmed_hid = None
            self._set_status(t_s, "ambiguous" if len(self._hyps) > 1 else "tentative")

    # ------------------------------------------------------------------ the step
    def step(
        self, measurements: Sequence[RadarMeasurement], incomplete: frozenset[int] = frozenset()
    ) -> TrackStep:
        """Take one epoch's measurements (all of one time of validity); returns the decision.

        ``incomplete``: receivers whose scans lost parts on the link (a ground station's
        epoch): a target not among the detections that arrived may be in a lost packet, so
        their scans do not enter the integrity test (:meth:`_integrity_ok`).

        Raises
        ------
        ValueError
            If the measurements are not all of one epoch.
        """
        screen_rej: list[tuple[int, str]] = []
        meas = self._screen(measurements, screen_rej)
        if meas and any(abs(m.t_s - meas[0].t_s) > _TIME_EPS_S for m in meas):
            raise ValueError("step() takes the measurements of one epoch")
        for _rid, why in screen_rej:
            self.rejected[why] += 1
        if not meas:
            return self._result(UpdateReport(self._t_s, (), tuple(screen_rej)), False)
        t_s = meas[0].t_s
        prior_pred: TargetEstimate | None = None
        initiate = not self._hyps
        if self._first and self._hyps:
            self._first = False
            pred = self._hyps[0].tracker.predicted(t_s)
            pos_std = math.sqrt(max(float(np.max(np.linalg.eigvalsh(pred.P[:2, :2]))), 0.0))
            if pos_std > self.cfg.initiate_pos_std_m:
                initiate, prior_pred = True, pred
        init_meas = self._one_each(meas)
        if initiate:
            if self._initiate(t_s, init_meas, prior_pred):
                self._first = False
                self._t_s = t_s
                ids = tuple(sorted(m.receiver_id for m in init_meas))
                self.applied += len(ids)
                self._update_status(t_s)
                return self._result(UpdateReport(t_s, ids, tuple(screen_rej)), True)
            if prior_pred is None:
                # Nothing to initiate from yet (one receiver, or no consistent state).
                return self._result(UpdateReport(self._t_s, (), tuple(screen_rej)), False)
            # A stale prior that this epoch cannot initiate from (the first aircraft up,
            # alone): predicted, not filtered on, and the next epoch tries again. One
            # receiver's delay and Doppler do not place a target that the prior places only
            # to within initiate_pos_std_m, and an EKF update there grows confident along
            # the delay ellipse without being right: it would pass the stale-prior check
            # next epoch and be confirmed on one receiver. Its receivers are still planned.
            for h in self._hyps:
                h.tracker.predict(t_s)
            self._first, self._t_s = True, t_s
            held = tuple(sorted({m.receiver_id for m in meas}))
            return self._result(UpdateReport(t_s, (), tuple(screen_rej), held=held), False)
        lead_report: UpdateReport | None = None
        several = len(self._hyps) > 1  # one hypothesis has probability 1 whatever it scores
        if several:
            ll = [h.tracker.score(t_s, meas) for h in self._hyps]
            for h, v in zip(self._hyps, ll, strict=True):
                h.log_w += v
        for i, h in enumerate(self._hyps):
            rep = h.tracker.update(meas)
            h.updates += 1
            # A scan that lost parts says nothing of the target's innovation: its best
            # detection held may be clutter while the target was in the lost packet.
            gate_d2 = ([g for g in rep.gate_d2 if g[0] not in incomplete] if incomplete
                       else rep.gate_d2)  # fmt: skip
            if gate_d2:
                capped = sum(min(d2, self._gate) if d2 == d2 else self._gate
                             for _rid, d2 in gate_d2)  # fmt: skip
                far = sum(1 for _rid, d2 in gate_d2 if not d2 <= self._wide_gate)
                passed = [d2 for _rid, d2 in gate_d2 if d2 <= self._judge_gate]
                h.window.append((capped, 2 * len(gate_d2), far, len(gate_d2),
                                 sum(passed), 2 * len(passed)))  # fmt: skip
            if self._scans:
                missed = sum(1 for r in rep.missed if r not in incomplete)
                h.misses.append((missed, len(rep.applied) + missed))
            if i == 0:
                lead_report = rep
        assert lead_report is not None
        for _rid, why in lead_report.rejected:
            self.rejected[why] += 1
        self.applied += len(lead_report.applied)
        self._t_s = t_s
        failed = [h for h in self._hyps if self.cfg.integrity and not self._integrity_ok(h)]
        if failed:
            self._hyps = [h for h in self._hyps if h not in failed]
        if any(h.log_w == -math.inf for h in self._hyps):
            self._hyps = [h for h in self._hyps if h.log_w > -math.inf] or self._hyps[:1]
        self._normalise_and_prune()
        two = len(init_meas) == 2 and len({m.receiver_id for m in meas}) == 2
        if self._hyps and two and self.initiations and self._confirmed_hid is not None:
            self._watch(t_s, init_meas)
        if not self._hyps:
            self.losses += 1
            self._confirmed_hid = None
            self._set_status(t_s, "lost")
            self.inconsistent = False
        else:
            self._update_status(t_s)
            # Warned of once the whole window says so: a young track's first innovations
            # carry its initial linearisation, not the noise level.
            lead = self._hyps[0]
            bad = (self.cfg.integrity and len(lead.window) >= self.cfg.integrity_window
                   and not self._nis_ok(lead))  # fmt: skip
            if bad and not self.inconsistent:
                self.warnings.append((float(t_s), "inconsistent"))
            self.inconsistent = bad
            self.inconsistent_epochs += int(bad)
        report = UpdateReport(t_s, lead_report.applied,
                              tuple(screen_rej) + lead_report.rejected, lead_report.gate_d2)
        return self._result(report, False)

    def _result(self, report: UpdateReport, initiated: bool) -> TrackStep:
        lead = self._hyps[0].tracker if self._hyps else None
        models = lead.model_probabilities if isinstance(lead, ImmTracker) else ()
        return TrackStep(report=report, status=self.status, initiated=initiated,
                         hypotheses=self.hypotheses(), model_probabilities=models,
                         inconsistent=self.inconsistent)  # fmt: skip


_MIN_EPOCHS = 5
"""Fewer epochs of a young track carry its initial linearisation, not the noise level."""

_MIN_PASSED = 16
"""Passed measurements the gated test needs before it calls a track lost. Noise
``s`` times the assumed, truncated at the 0.9999 gate, gives passed NIS whose sum stays
within the :data:`_UNGATED_LEVEL` quantile of a consistent track's (the verdict "lost")
with probability 3% at 7 measurements (5 epochs of two receivers), 2e-4 at 16, under
1e-5 at 20 for ``s = 3`` (and 0.8% at 16 for ``s = 2``)."""
_UNGATED_LEVEL = 0.99
"""The passed measurements' NIS above this quantile: they are too far too, the noise is
wrong (a lost track's passed measurements exceed it in 1% of the epochs, and the next
epoch judges again)."""

HELD_NOISE_SCALE = 5.0
"""A measurement whose innovation is within this many times the gate's radius (the gate
of a noise standard deviation this many times the assumed) is one a held track with a
wrong noise model could give; a lost track's fall beyond it."""


def binomial_tail(k: int, n: int, p: float) -> float:
    """``P(X >= k)`` for ``X ~ Binomial(n, p)`` (to ~1e-11 relative).

    The terms are summed in floats from the one at ``k`` (its log from ``lgamma``), each
    from the last by their ratio, away from the mode until they no longer count:
    ``math.comb(n, i)`` exceeds a float from ``n`` ~ 1030 (a window of 20 epochs of 52
    receivers) and an exact sum costs ``n`` big integers an epoch. Below the mean the
    tail is ``1 -`` the lower sum, which is then at most about a half.
    """
    if k <= 0:
        return 1.0
    if k > n or p <= 0.0:
        return 0.0
    if p >= 1.0:
        return 1.0
    lp, lq = math.log(p), math.log1p(-p)
    start = k - 1 if k - 1 < n * p else k
    log_t = (math.lgamma(n + 1) - math.lgamma(start + 1) - math.lgamma(n - start + 1)
             + start * lp + (n - start) * lq)  # fmt: skip
    total, i = 0.0, start
    while 0 <= i <= n:
        t = math.exp(log_t)
        total += t
        if t <= total * 1e-17:
            break
        if start < k:  # downwards: pmf(i - 1) / pmf(i) = i q / ((n - i + 1) p)
            log_t += math.log(i / (n - i + 1)) + lq - lp if i > 0 else 0.0
            i -= 1
        else:  # upwards: pmf(i + 1) / pmf(i) = (n - i) p / ((i + 1) q)
            log_t += math.log((n - i) / (i + 1)) + lp - lq if i < n else 0.0
            i += 1
    return min(1.0, max(0.0, 1.0 - total)) if start < k else min(1.0, total)


def _renormalise(hyps: Sequence[_Hypothesis]) -> None:
    """Shift the log-weights so that their probabilities sum to 1 (log-sum-exp)."""
    lw = np.array([h.log_w for h in hyps])
    top = float(np.max(lw))
    norm = top + math.log(float(np.sum(np.exp(lw - top))))
    for h in hyps:
        h.log_w -= norm


def describe(track: TrackManager) -> str:
    """The track's status for a status line: ``track confirmed``, ``track ambiguous (2: 0.83)``."""
    hyps = track.hypotheses()
    if track.status == "ambiguous":
        return f"track ambiguous ({len(hyps)}: {hyps[0].probability:.2f})"
    if track.status == "tentative" and not hyps:
        return "no track yet"
    if track.inconsistent:
        return f"track {track.status}, inconsistent (innovations too large: noise wrong?)"
    return f"track {track.status}"
