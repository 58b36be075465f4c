"""Rejected and missing input on a process's links, diagnosed while it happens.

Every link counts what it drops (:class:`~muav_core.mavlink.links.LinkStats`:
bad signature, unsigned on a signed link, bad CRC, ...). :class:`LinkWatch`
turns those counters into sentences a user can act on, at most one per kind of
rejection every ``repeat_s``, and says when nothing at all has arrived from the
peer after ``quiet_warn_s``. At the end of a run :meth:`LinkWatch.failure` says
why nothing usable came from a link, for the process's exit status.

It is sans-I/O like the ground station's :class:`~ground_station.health.RunHealth`
(which forwards its lines): it is handed the host time and the links' counters
(:meth:`LinkWatch.sample`) and returns the new warning lines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from muav_core.mavlink.framing import LinkStats

REJECTION_HINTS: dict[str, str] = {
    "bad_signature": "bad signature (check --signing-key: both ends need the same key)",
    "unsigned": "unsigned on a signed link (does the sender have --signing-key?)",
    "replay": "signed frames replayed, duplicated or reordered, or a stream over a minute old",
    "bad_crc": "bad CRC (corrupted on the way, or another MAVLink dialect)",
    "unknown_id": "unknown message id (another MAVLink dialect)",
    "truncated": "cut short (a datagram ended mid-frame)",
    "oversized": "longer than their message allows",
    "bad_other": "could not be decoded",
}
"""Each :class:`LinkStats` rejection counter and what it tells the user."""

_LISTENING = ("udpin:", "udp:", "tcpin:")

UNKNOWN_ID_WARN_FRACTION = 0.05
"""Frames of unknown message ids are said only while they are at least this share of what
arrived: another dialect makes most frames unknown, an autopilot newer than our dialect a few
(PX4 SITL: about 0.6% of its frames). They are counted all the same."""


def rejections(stats: LinkStats) -> dict[str, int]:
    """The link's rejected frames by kind (the keys of :data:`REJECTION_HINTS`)."""
    return {k: int(getattr(stats, k)) for k in REJECTION_HINTS}


def describe(counts: Mapping[str, int]) -> str:
    """``12 frames rejected: bad signature (check --signing-key: ...)``, largest kind first."""
    total = sum(counts.values())
    kinds = sorted((k for k, n in counts.items() if n > 0), key=lambda k: -counts[k])
    parts = [REJECTION_HINTS[k] if len(kinds) == 1 else f"{counts[k]} {REJECTION_HINTS[k]}"
             for k in kinds]  # fmt: skip
    return f"{total} frame{'s' if total != 1 else ''} rejected: " + "; ".join(parts)


class LinkWatch:
    """Rejections and silence on one peer's links (module docstring).

    Parameters
    ----------
    peer : str
        Who is expected to speak on the links, for the sentences
        (``"the ground station"``, ``"the aircraft"``).
    quiet_warn_s : float or None
        Warn once when nothing at all has been received this long after the
        first sample [host s]; None: the peer need not speak.
    repeat_s : float
        Shortest interval between two warnings about one kind of rejection while
        it keeps growing [host s].
    period_s : float
        Host seconds between samples (:meth:`due`).
    signing : bool
        The links verify signatures (a peer with another key never gets an answer).
    where : str, optional
        Where the peer is expected, for the sentences (default: the links' names,
        the keys given to :meth:`sample`).
    """

    def __init__(
        self,
        peer: str,
        quiet_warn_s: float | None = 5.0,
        repeat_s: float = 10.0,
        period_s: float = 0.5,
        signing: bool = False,
        where: str | None = None,
    ) -> None:
        self.peer = peer
        self.where = where
        self.quiet_warn_s = quiet_warn_s
        self.repeat_s = repeat_s
        self.period_s = period_s
        self.signing = signing
        self.warnings: list[str] = []  # every line so far, in order
        self._t0_s: float | None = None
        self._last_s = 0.0
        self._next_sample_s = -math.inf
        self._quiet_warned = False
        self._said: dict[str, int] = {}  # kind -> count at its last warning
        self._next_say_s: dict[str, float] = {}
        self._stats: dict[str, LinkStats] = {}

    def due(self, host_s: float) -> bool:
        """Is a sample due at ``host_s``?"""
        return host_s >= self._next_sample_s

    def sample(self, host_s: float, stats: Mapping[str, LinkStats]) -> list[str]:
        """Look at the links' counters (keyed by name or URL) at ``host_s``; new warnings."""
        self._next_sample_s = host_s + self.period_s
        if self._t0_s is None:
            self._t0_s = host_s
        self._last_s = host_s
        self._stats = dict(stats)
        out: list[str] = []
        tot = self.totals()
        received = sum(s.rx_bytes for s in stats.values())
        if (
            self.quiet_warn_s is not None
            and not self._quiet_warned
            and received == 0
            and host_s - self._t0_s >= self.quiet_warn_s
        ):
            self._quiet_warned = True
            out.append(self._silence(host_s - self._t0_s, list(stats)))
        accepted = sum(s.rx_packets for s in stats.values())
        for kind, n in tot.items():
            if kind == "unknown_id" and n < UNKNOWN_ID_WARN_FRACTION * (n + accepted):
                continue  # a few messages newer than our dialect (PX4 sends some): counted only
            if n > self._said.get(kind, 0) and host_s >= self._next_say_s.get(kind, -math.inf):
                self._said[kind] = n
                self._next_say_s[kind] = host_s + self.repeat_s
                tail = "" if accepted else "; nothing accepted yet"
                out.append(f"{n} frame{'s' if n != 1 else ''} from {self.peer} rejected: "
                           f"{REJECTION_HINTS[kind]}{tail}")
        self.warnings += out
        return out

    def totals(self) -> dict[str, int]:
        """Rejected frames by kind over every link, at the last sample."""
        tot = dict.fromkeys(REJECTION_HINTS, 0)
        for s in self._stats.values():
            for k, n in rejections(s).items():
                tot[k] += n
        return tot

    def _silence(self, quiet_s: float, urls: list[str]) -> str:
        if self.where is not None:
            urls = [self.where]
        where = ", ".join(urls)
        line = f"nothing received from {self.peer} in {quiet_s:.0f} s on {where}"
        dropped = sum(s.tx_dropped for s in self._stats.values())
        delivered = sum(s.tx_datagrams for s in self._stats.values())
        if dropped and not delivered and any(u.startswith(_LISTENING) for u in urls):
            return (f"{line}; all {dropped} sends dropped: nobody to send to (a udp:/udpin: "
                    "URL listens, as in mavutil; to reach a peer that listens use "
                    "udpout:HOST:PORT)")  # fmt: skip
        if self.signing:
            return (f"{line} (is it running and sending here? A peer with another "
                    "--signing-key drops what we send and never answers)")  # fmt: skip
        return f"{line} (is it running and sending here?)"

    def failure(self, names: Mapping[str, str] | None = None) -> str | None:
        """Why some link accepted nothing from the peer (None when every link did).

        ``names`` labels links in the sentence (URL -> e.g. ``"aircraft 2"``).
        """
        dead = [u for u, s in self._stats.items() if s.rx_packets == 0]
        if not dead:
            return None
        label = names or {}
        which = "" if len(dead) == len(self._stats) else " on " + ", ".join(
            label.get(u, u) for u in dead)  # fmt: skip
        counts = dict.fromkeys(REJECTION_HINTS, 0)
        for u in dead:
            for k, n in rejections(self._stats[u]).items():
                counts[k] += n
        if sum(counts.values()):
            return f"{describe(counts)}; nothing accepted from {self.peer}{which}"
        quiet_s = self._last_s - (self._t0_s if self._t0_s is not None else self._last_s)
        return self._silence(quiet_s, dead) if not which else (
            f"nothing received from {self.peer}{which} in {quiet_s:.0f} s")  # fmt: skip

    def summary(self) -> dict[str, object]:
        """For a summary: accepted packets, rejected frames by kind, the warnings."""
        tot = self.totals()
        return {
            "received_packets": sum(s.rx_packets for s in self._stats.values()),
            "rejected_total": sum(tot.values()),
            "rejected": {k: n for k, n in tot.items() if n},
            "send_dropped": sum(s.tx_dropped for s in self._stats.values()),
            "warnings": self.warnings[:50],
        }
