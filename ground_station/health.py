"""A run's health while it happens: aircraft clocks apart, radar too late or missing.

In real time the ground station plans epoch ``t_k`` once every aircraft has
reported it, or once each missing aircraft's own clock has passed ``t_k + grace``
(see :class:`~ground_station.ticks.RealtimeTicks`). Aircraft whose simulations run
at different speeds (SITL instances that cannot keep the asked speed-up on a
busy machine) drift apart; once one is more than the grace behind, its radar
reaches the station after its epoch was planned and is rejected as stale, and
the track degrades for want of measurements.

:class:`RunHealth` is sans-I/O like the rest of the loop: it is given each
aircraft's reported boot time with the host time it arrived (``observe``) and
asked, from time to time, to take a sample (``sample``). Each aircraft's clock
is projected to the sample's host time at the team's achieved rate (vehicle
seconds per host second: the speed-up actually reached), and the drift is the
spread of those projections across the aircraft planned on (``flying``) and heard
in the last window. The
stale fraction is judged over the same window. An aircraft that flies (it is
planned on) but sends no radar for ``radar_silence_warn_s`` of its own clock
is reported too: its payload is not running, or sends elsewhere. Crossing a
threshold yields one warning line (and one when it clears), never one per sample.

Rejected input is watched here too (:attr:`RunHealth.links`, a
:class:`~muav_core.mavlink.linkwatch.LinkWatch` on the links' counters): frames
dropped for a bad signature, unsigned on a signed link, corrupt or undecodable,
and a link on which nothing at all arrived, each said as it happens, in the same
list of warnings.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from muav_core.mavlink.framing import LinkStats
from muav_core.mavlink.linkwatch import LinkWatch


@dataclass
class _Clock:
    first: tuple[float, float]  # (host_s, vehicle_s) of the first report
    last: tuple[float, float]
    history: collections.deque[tuple[float, float]] = field(
        default_factory=lambda: collections.deque(maxlen=64)
    )


class RunHealth:
    """Clock drift, stale radar and aircraft without radar (module docstring).

    Parameters
    ----------
    drift_warn_s : float
        Warn when the aircraft's clocks are more than this apart [vehicle s]
        (the realtime clock's grace: beyond it their radar goes stale).
    stale_warn_fraction : float
        Warn when more than this fraction of the window's radar was stale.
    window_s : float
        Host seconds over which rates and the stale fraction are judged.
    period_s : float
        Host seconds between samples.
    radar_silence_warn_s : float
        Warn when a flying aircraft has sent no radar for this long [vehicle s].
    """

    def __init__(
        self,
        drift_warn_s: float = 0.5,
        stale_warn_fraction: float = 0.05,
        window_s: float = 5.0,
        period_s: float = 0.5,
        radar_silence_warn_s: float = 10.0,
    ) -> None:
        self.radar_silence_warn_s = radar_silence_warn_s
        self._radar_s: dict[int, float] = {}  # sysid -> its clock at its last radar
        self._radar_silent: set[int] = set()
        self.drift_warn_s = drift_warn_s
        self.stale_warn_fraction = stale_warn_fraction
        self.window_s = window_s
        self.period_s = period_s
        self._clocks: dict[int, _Clock] = {}
        self._next_sample_s = -math.inf
        self._samples: collections.deque[tuple[float, int, int]] = collections.deque()
        self._flying: set[int] = set()  # aircraft planned on (their clocks are judged)
        self.drifts_s: list[float] = []
        self.max_drift_s = 0.0
        self._drifting = False
        self._staling = False
        self.warnings: list[str] = []  # every warning so far, in order
        self._read = 0  # warnings already handed out by new_warnings()
        self.links = LinkWatch("the aircraft")

    def observe(self, sysid: int, vehicle_s: float, host_s: float) -> None:
        """Aircraft ``sysid`` reported boot time ``vehicle_s``, received at ``host_s``."""
        if not (math.isfinite(vehicle_s) and math.isfinite(host_s)):
            return
        c = self._clocks.get(sysid)
        if c is None or vehicle_s < c.last[1] - 1.0:  # new, or rebooted: start again
            c = self._clocks[sysid] = _Clock(first=(host_s, vehicle_s), last=(host_s, vehicle_s))
        elif vehicle_s <= c.last[1]:
            return  # an older or repeated time says nothing new
        c.last = (host_s, vehicle_s)
        h = c.history
        if not h or host_s - h[-1][0] >= 0.1:
            h.append((host_s, vehicle_s))

    def radar(self, sysid: int, t_s: float) -> None:
        """A radar measurement of aircraft ``sysid`` valid at ``t_s`` arrived."""
        self._radar_s[sysid] = t_s
        if sysid in self._radar_silent:
            self._radar_silent.discard(sysid)
            self._warn(f"radar from aircraft {sysid} again")

    def flying(self, sysid: int, clock_s: float) -> None:
        """Aircraft ``sysid`` is planned on and its own clock reads ``clock_s``."""
        if not math.isfinite(clock_s):
            return
        self._flying.add(sysid)
        since = self._radar_s.setdefault(sysid, clock_s)
        quiet = clock_s - since
        if quiet > self.radar_silence_warn_s and sysid not in self._radar_silent:
            self._radar_silent.add(sysid)
            self._warn(f"aircraft {sysid} is flying but sent no radar for {quiet:.0f} s (is its "
                       "payload, muav radar, running and sending to this ground station?)")

    def rate(self, sysid: int) -> float:
        """Aircraft ``sysid``'s clock rate over its recent history [vehicle s / host s]."""
        c = self._clocks.get(sysid)
        if c is None or len(c.history) < 2:
            return math.nan
        (h0, v0), (h1, v1) = c.history[0], c.history[-1]
        return (v1 - v0) / (h1 - h0) if h1 > h0 else math.nan

    def drift_s(self, host_s: float) -> float:
        """Spread of the aircraft's clocks projected to ``host_s`` [vehicle s]."""
        # Only aircraft being planned on: before that no epoch waits for them, and a team's
        # clocks may still be converging (a mixed SITL team is paced onto one clock).
        live = [c for s, c in self._clocks.items()
                if s in self._flying and host_s - c.last[0] <= self.window_s]  # fmt: skip
        if len(live) < 2:
            return 0.0
        rates = [r for s in self._clocks if math.isfinite(r := self.rate(s)) and r > 0]
        rate = float(np.median(rates)) if rates else 1.0
        now = [c.last[1] + rate * (host_s - c.last[0]) for c in live]
        return max(now) - min(now)

    def due(self, host_s: float) -> bool:
        """Is a sample due at ``host_s``?"""
        return host_s >= self._next_sample_s

    def sample(self, host_s: float, stale: int, radar: int) -> None:
        """Take a sample: ``stale`` and ``radar`` are the run's totals so far."""
        self._next_sample_s = host_s + self.period_s
        d = self.drift_s(host_s)
        self.drifts_s.append(d)
        self.max_drift_s = max(self.max_drift_s, d)
        self._samples.append((host_s, stale, radar))
        while self._samples and host_s - self._samples[0][0] > self.window_s:
            self._samples.popleft()
        if d > self.drift_warn_s and not self._drifting:
            self._drifting = True
            self._warn(f"aircraft clocks {d:.2f} s apart (more than {self.drift_warn_s:g} s: "
                       "their radar arrives after its epoch; lower the speed-up)")  # fmt: skip
        elif d <= self.drift_warn_s / 2 and self._drifting:
            self._drifting = False
            self._warn(f"aircraft clocks back within {d:.2f} s of each other")
        _h0, s0, r0 = self._samples[0]
        n_stale, n_radar = stale - s0, radar - r0
        frac = n_stale / n_radar if n_radar >= 20 else 0.0
        if frac > self.stale_warn_fraction and not self._staling:
            self._staling = True
            self._warn(f"{n_stale} of {n_radar} radar measurements in the last "
                       f"{self.window_s:g} s arrived after their epoch was planned (stale)")
        elif frac <= self.stale_warn_fraction / 2 and self._staling:
            self._staling = False
            self._warn("stale radar cleared")

    def sample_links(self, host_s: float, stats: Mapping[str, LinkStats]) -> None:
        """Look at the links' counters (keyed by URL): rejected input, or nothing at all."""
        if self.links.due(host_s):
            for line in self.links.sample(host_s, stats):
                self._warn(line)

    def _warn(self, line: str) -> None:
        self.warnings.append(line)

    def new_warnings(self) -> list[str]:
        """Warnings not yet returned by this method (for the live display)."""
        out = self.warnings[self._read:]
        self._read = len(self.warnings)
        return out

    def summary(self) -> dict[str, object]:
        """For summary.json: drift figures, achieved rates, warnings."""
        d = np.asarray(self.drifts_s)
        return {
            "max_drift_s": round(self.max_drift_s, 3),
            "drift_p95_s": round(float(np.percentile(d, 95)), 3) if d.size else None,
            "speedup_achieved": {
                str(s): round(r, 2) for s, c in sorted(self._clocks.items())
                if math.isfinite(r := _overall_rate(c))
            },
            "warnings": self.warnings[:50],
        }


def _overall_rate(c: _Clock) -> float:
    (h0, v0), (h1, v1) = c.first, c.last
    return (v1 - v0) / (h1 - h0) if h1 - h0 > 1.0 else math.nan
