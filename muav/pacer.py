"""One clock for a mixed SITL team: ArduPlane's speed-up follows PX4's.

Why
---
Each simulator keeps its own speed-up. ArduPlane SITL holds the one it is asked for;
PX4 in lockstep reaches only 0.90-0.96 of it on a 2-core machine, and less under load
(``docs/px4.md``). The ground station pairs the team's radar by boot time, so two
clocks that drift apart pair measurements taken seconds apart in the aircraft's
worlds and reach one aircraft with set-points that are late in its time: at 2x a
mixed pair drifted 12 s apart in 300 s. PX4's speed-up cannot be changed while it
runs; ArduPlane's can (its ``SIM_SPEEDUP`` parameter takes effect at once). So the
launcher (``muav sitl``) steers each ArduPlane's clock onto the PX4 clock.

What it reads and sends
-----------------------
* PX4's clock: ``HIL_ACTUATOR_CONTROLS.time_usec`` on the SIH viewer link (PX4 sends it
  to UDP ``19410 + i`` at 200 Hz from boot; nothing is sent back). In lockstep it is the
  simulated time that ``time_boot_ms`` counts, within one 4 ms step (measured).
* ArduPlane's clock: ``SYSTEM_TIME.time_boot_ms`` on its SERIAL2 (``5763 + 10 i``, the
  port neither the ground station nor the payload uses), asked for with
  ``SET_MESSAGE_INTERVAL`` until it comes.
* To each ArduPlane: ``PARAM_SET SIM_SPEEDUP``.

The control law (:class:`Pacer`, sans-I/O: host times are passed in)
--------------------------------------------------------------------
With :math:`t_r(h)` the reference clock (the slowest PX4, extrapolated to host time
:math:`h` at its measured rate :math:`r`, PX4 seconds per host second over the last
``window_s``) and :math:`t_a(h)` the ArduPlane's, the ArduPlane is given

.. math:: s = \\operatorname{clip}\\big(r + g\\,(t_r - t_a),\\; s_{lo},\\; s_{hi}\\big)

so the gap :math:`e = t_r - t_a` obeys :math:`\\dot e = -g e` (ArduPlane SITL runs at
the speed-up it is given while the host keeps up): it closes with time constant
:math:`1/g` host seconds, from the start offset too (ArduPlane's clock starts when the
ground station connects, PX4's when it boots), and then the two run at one rate.
:math:`s_{hi} = r + 0.5 S` and :math:`s_{lo} = 0.25 S` for the asked speed-up
:math:`S`. A new value is sent when it differs from the last by 1 % of :math:`S`, and
re-sent every ``resend_s``.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, TextIO

from muav_core import orders as o
from muav_core.mavlink import events as rx
from muav_core.mavlink import outbound
from muav_core.mavlink.framing import LinkError
from muav_core.mavlink.links import open_link
from muav_core.mavlink.transport import Link, wait_readable

PX4_VIEWER_BASE_PORT = 19410
"""PX4 SIH's viewer link sends to UDP ``19410 + i`` (its instance number)."""
SERIAL2_BASE_PORT = 5763
"""ArduPlane SITL's SERIAL2 listens on TCP ``5763 + 10 i``."""
PACER_SYSID = 253
"""The pacer's own MAVLink system id (not the ground station's 255, not an aircraft's)."""
SPEEDUP_PARAM = "SIM_SPEEDUP"


@dataclass
class _Clock:
    """One simulator clock: recent (host [s], simulated [s]) samples."""

    samples: deque[tuple[float, float]] = field(default_factory=deque)

    def add(self, host_s: float, sim_s: float, window_s: float) -> None:
        if self.samples and sim_s < self.samples[-1][1] - 1.0:
            self.samples.clear()  # the simulator restarted: its old rate means nothing
        self.samples.append((host_s, sim_s))
        while len(self.samples) > 2 and host_s - self.samples[1][0] >= window_s:
            self.samples.popleft()

    def rate(self, min_span_s: float) -> float | None:
        """Simulated seconds per host second over the window (None: too short)."""
        if len(self.samples) < 2:
            return None
        (h0, t0), (h1, t1) = self.samples[0], self.samples[-1]
        return (t1 - t0) / (h1 - h0) if h1 - h0 >= min_span_s else None

    def at(self, host_s: float, rate: float) -> float:
        h, t = self.samples[-1]
        return t + rate * (host_s - h)


@dataclass(frozen=True)
class PacerConfig:
    """The control law's constants (module docstring)."""

    speedup: float
    """The speed-up every simulator was asked for."""
    gain_per_s: float = 0.5
    window_s: float = 5.0
    min_span_s: float = 2.0
    resend_s: float = 2.0
    step: float = 0.01
    """Relative change (of ``speedup``) worth a new PARAM_SET."""


@dataclass
class _Follower:
    clock: _Clock = field(default_factory=_Clock)
    sent: float | None = None
    sent_host_s: float = -math.inf
    lo: float = math.inf
    hi: float = -math.inf
    gap_s: float | None = None
    max_gap_after_s: float = 0.0


class Pacer:
    """Steer followers' speed-ups so that their clocks run on the reference clock.

    References are PX4 instances (keyed by sysid), followers ArduPlane instances
    (by sysid). Times are passed in; nothing here reads a clock or a socket.
    """

    def __init__(self, config: PacerConfig) -> None:
        self.config = config
        self._refs: dict[int, _Clock] = {}
        self._followers: dict[int, _Follower] = {}
        self.locked_host_s: float | None = None
        """Host time at which every follower's gap first fell under 0.5 s."""

    def reference(self, sysid: int, sim_s: float, host_s: float) -> None:
        """A reference (PX4) clock sample."""
        self._refs.setdefault(sysid, _Clock()).add(host_s, sim_s, self.config.window_s)

    def follower(self, sysid: int, sim_s: float, host_s: float) -> None:
        """A follower (ArduPlane) clock sample."""
        self._followers.setdefault(sysid, _Follower()).clock.add(host_s, sim_s,
                                                                 self.config.window_s)

    def _reference_at(self, host_s: float) -> tuple[float, float] | None:
        """(the slowest reference's time at ``host_s``, its rate), None before both are known."""
        best: tuple[float, float] | None = None
        for clock in self._refs.values():
            r = clock.rate(self.config.min_span_s)
            if r is None or r <= 0:
                return None
            t = clock.at(host_s, r)
            if best is None or t < best[0]:
                best = (t, r)
        return best

    def due(self, host_s: float) -> list[tuple[int, float]]:
        """The (follower sysid, speed-up) settings to send now."""
        cfg = self.config
        ref = self._reference_at(host_s)
        if ref is None:
            return []
        t_ref, r_ref = ref
        out = []
        for sysid, f in self._followers.items():
            if not f.clock.samples:
                continue
            r_f = f.clock.rate(cfg.min_span_s) or (f.sent or cfg.speedup)
            gap_s = t_ref - f.clock.at(host_s, r_f)
            f.gap_s = gap_s
            if self.locked_host_s is not None:
                f.max_gap_after_s = max(f.max_gap_after_s, abs(gap_s))
            s = min(max(r_ref + cfg.gain_per_s * gap_s, 0.25 * cfg.speedup),
                    r_ref + 0.5 * cfg.speedup)  # fmt: skip
            changed = f.sent is None or abs(s - f.sent) >= cfg.step * cfg.speedup
            if changed or host_s - f.sent_host_s >= cfg.resend_s:
                f.sent, f.sent_host_s = s, host_s
                f.lo, f.hi = min(f.lo, s), max(f.hi, s)
                out.append((sysid, s))
        gaps = [f.gap_s for f in self._followers.values()]
        if (self.locked_host_s is None and gaps and None not in gaps
                and all(abs(g) < 0.5 for g in gaps if g is not None)):  # fmt: skip
            self.locked_host_s = host_s
        return out

    def report(self) -> dict[str, Any]:
        """Per follower: the speed-ups it was given, its last gap and the largest once locked."""
        ref = {str(k): c.rate(self.config.min_span_s) for k, c in self._refs.items()}
        return {
            "reference_rates": ref,
            "locked": self.locked_host_s is not None,
            "followers": {
                str(k): {"speedup_min": None if f.sent is None else round(f.lo, 3),
                         "speedup_max": None if f.sent is None else round(f.hi, 3),
                         "last_gap_s": None if f.gap_s is None else round(f.gap_s, 3),
                         "max_gap_after_lock_s": round(f.max_gap_after_s, 3)}
                for k, f in self._followers.items()
            },
        }  # fmt: skip


class PacerThread(threading.Thread):
    """The socket side of :class:`Pacer`: the links it reads and the PARAM_SETs it sends.

    Parameters
    ----------
    px4 : dict of int to int
        PX4 instance number per sysid (the references).
    arduplane : dict of int to int
        ArduPlane instance number per sysid (the followers).
    speedup : float
        The speed-up every instance was started with.
    log : TextIO
        Where a link that cannot be opened is said.
    """

    def __init__(self, px4: dict[int, int], arduplane: dict[int, int], speedup: float,
                 log: TextIO) -> None:
        super().__init__(name="muav-pacer", daemon=True)
        self.pacer = Pacer(PacerConfig(speedup))
        self.px4 = px4
        self.arduplane = arduplane
        self.log = log
        self.halt = threading.Event()
        self.error: str | None = None

    def run(self) -> None:
        links: list[Link] = []
        by_link: dict[int, tuple[str, int]] = {}
        try:
            for sysid, i in self.px4.items():
                lk = open_link(f"udpin:127.0.0.1:{PX4_VIEWER_BASE_PORT + i}", PACER_SYSID)
                links.append(lk)
                by_link[id(lk)] = ("px4", sysid)
            ap_links: dict[int, Link] = {}
            for sysid, i in self.arduplane.items():
                lk = open_link(f"tcp:127.0.0.1:{SERIAL2_BASE_PORT + 10 * i}", PACER_SYSID)
                links.append(lk)
                ap_links[sysid] = lk
                by_link[id(lk)] = ("arduplane", sysid)
        except (OSError, LinkError) as exc:
            self.error = f"clock pacing off: {exc}"
            print(f"muav sitl: {self.error}", file=self.log, flush=True)
            for lk in links:
                lk.close()
            return
        heard: set[int] = set()
        ask_at: dict[int, float] = {}
        try:
            while not self.halt.is_set():
                for lk in wait_readable(links, 0.1):
                    kind, sysid = by_link[id(lk)]
                    now = time.monotonic()
                    for msg in lk.recv(200):
                        ev = rx.event_from_msg(msg)
                        if kind == "px4" and isinstance(ev, rx.SimClockEvent):
                            self.pacer.reference(sysid, ev.time_s, now)
                        elif (kind == "arduplane" and isinstance(ev, rx.SystemTimeEvent)
                              and ev.sysid == sysid):  # fmt: skip
                            self.pacer.follower(sysid, ev.time_boot_s, now)
                            heard.add(sysid)
                now = time.monotonic()
                for lk in links:
                    lk.service()
                for sysid, lk in ap_links.items():
                    if sysid not in heard and now >= ask_at.get(sysid, 0.0):
                        ask_at[sysid] = now + 1.0
                        self._send(lk, sysid, o.MessageRate(o.Telemetry.CLOCK, 0.25))
                for sysid, s in self.pacer.due(now):
                    self._send(ap_links[sysid], sysid, o.ParamSet(SPEEDUP_PARAM, s))
        finally:
            for lk in links:
                lk.close()

    @staticmethod
    def _send(lk: Link, sysid: int, order: o.Order) -> None:
        with contextlib.suppress(OSError, LinkError):  # not connected yet: sent again later
            lk.send(outbound.encode(sysid, order))

    def stop(self) -> dict[str, Any]:
        """End the thread; the pacer's report."""
        self.halt.set()
        self.join(timeout=2.0)
        return self.pacer.report()
