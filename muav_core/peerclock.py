"""Judge the times a peer reports (its boot clock) so one forged packet cannot move them.

On an unsigned MAVLink link anyone can send a frame as any system. A receiver
that takes every reported time at face value can be stopped (a far-future
``time_boot_ms`` ends a run or skips every epoch), poisoned (a sample far away
in time or space interpolated into a measurement) or fooled into seeing a reboot
(a time near zero). :class:`PeerClock` keeps one peer's clock from its own
history and the receiver's host clock, so that a single packet never moves it.

Rules (each with its reason)
----------------------------
Let ``(p_r, h_r)`` be the last accepted sample (peer time, host time) and
``(p, h)`` the new one. ``allow = max(h - h_r, 0) * max_speedup + slack_s``.

* **Invalid**: a non-finite or negative time is rejected (``time_invalid``): no
  boot clock reads that.
* **Accept**: ``0 < p - p_r <= allow`` (and the caller's ``fits`` says the rest
  of the sample, e.g. the position, is plausible from the last accepted one). A
  boot clock cannot advance faster than the host clock times the largest
  speed-up the peer may run at (SITL's ``--speedup``); ``slack_s`` covers
  transport delay and jitter.
* **Repeat**: ``-slack_s <= p - p_r <= 0``: a duplicate or a reordered datagram,
  dropped without moving anything (not an attack: counted apart from rejections).
* **Candidate**: anything else (too far ahead, too far back, or not fitting) is
  held as the candidate of a new clock and moves nothing. The next sample that
  the current clock accepts discards the candidate, which is then counted as
  rejected: ``time_ahead``, ``time_back`` or the caller's reason (``fits``).
* **Adopt**: a candidate that the next sample confirms (that sample is accepted
  from the candidate by the rules above while the current clock refuses it)
  becomes the clock: ``reboot`` if it went back (a restarted peer's boot clock
  starts again near zero and then advances plausibly), ``resync`` if it went
  ahead. Two consecutive mutually consistent samples that the old clock cannot
  explain are what a reboot looks like; one packet is not.
* **Start**: the first sample is a candidate too, adopted (``start``) by the
  next one that fits it: a forged first packet cannot pin the clock either.

Two options serve a receiver that knows more than the host rate (the ground
station, ``ground_station/trust.py``); without them the rules above hold as stated:

* **Ceiling** (``observe(..., ceiling_s=c)``): the peer's clock cannot be beyond
  ``c`` (a lockstep world advances only when the receiver releases an epoch, so
  its time is at most the last released epoch + dt). A sample above it is
  rejected at once (``time_ahead``, never a candidate), and a sample at or below
  it with no clock yet starts the clock at once (``start``): the ceiling is a
  reference the sender cannot move, so no second sample is needed (a held
  candidate not after it is replayed first, a later one rejected).
* **Unstarted repeats** (``repeat_unstarted=True``): before the clock started, a
  sample within ``slack_s`` at or behind the held candidate is a ``repeat`` (the
  same instant in another message, e.g. SYSTEM_TIME after GLOBAL_POSITION_INT)
  instead of replacing it.

The host clock is the receiver's monotonic time in seconds. Without one
(``host_s = None``, an offline replay) the rate bound is not applied: any
advance is accepted and only the structure (repeat, candidate, adopt) remains.
The class is pure (no clock read, no I/O): times are passed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

T = TypeVar("T")

DEFAULT_MAX_SPEEDUP = 20.0
"""Largest ratio of peer boot-clock seconds to host seconds accepted by default (twice the
SITL ``--speedup 10`` the docs run at)."""
DEFAULT_SLACK_S = 1.0
"""Transport delay and jitter allowed on top of the rate bound [s]."""

ACCEPT = "accept"
REPEAT = "repeat"
HELD = "held"
START = "start"
REBOOT = "reboot"
RESYNC = "resync"
INVALID = "time_invalid"
AHEAD = "time_ahead"
BACK = "time_back"


@dataclass(frozen=True)
class ClockLimits:
    """How far a peer's clock may move between two samples.

    Attributes
    ----------
    max_speedup : float
        Peer seconds per host second at most (a SITL ``--speedup`` above it is refused).
    slack_s : float
        Added to the rate bound, and the window in which an older sample is a repeat.
    """

    max_speedup: float = DEFAULT_MAX_SPEEDUP
    slack_s: float = DEFAULT_SLACK_S

    def __post_init__(self) -> None:
        if not (self.max_speedup > 0 and math.isfinite(self.max_speedup)):
            raise ValueError(f"max_speedup must be a positive number, not {self.max_speedup!r}")
        if not (self.slack_s >= 0 and math.isfinite(self.slack_s)):
            raise ValueError(f"slack_s must be a non-negative number, not {self.slack_s!r}")


@dataclass(frozen=True)
class Verdict(Generic[T]):
    """What :meth:`PeerClock.observe` made of one sample.

    Attributes
    ----------
    kind : str
        ``accept``, ``start``, ``reboot`` or ``resync`` (use the sample; after
        the last three, first the ``replay`` items, on a fresh start), ``repeat``
        (drop it, harmless), ``held`` (a candidate: drop it for now) or
        ``time_invalid`` / ``time_ahead`` (rejected: invalid, or above the ceiling).
    replay : tuple
        The held candidate this sample confirmed (``start``/``reboot``/``resync``).
    rejected : tuple of str
        Reasons of the samples finally rejected by this call: ``time_invalid``,
        or a discarded candidate's reason.
    """

    kind: str
    replay: tuple[T, ...] = ()
    rejected: tuple[str, ...] = ()

    @property
    def use(self) -> bool:
        """Whether the sample is to be used (after ``replay``)."""
        return self.kind in (ACCEPT, START, REBOOT, RESYNC)


@dataclass(frozen=True)
class _Ref(Generic[T]):
    peer_s: float
    host_s: float | None
    item: T
    reason: str = ""  # a candidate's: why the current clock refused it


class PeerClock(Generic[T]):
    """One peer's boot clock as judged from its samples (module docstring).

    Parameters
    ----------
    limits : ClockLimits, optional
        The rate bound and slack.
    fits : callable, optional
        ``fits(prev_item, item, dt_peer_s) -> reason or None``: extra plausibility
        of ``item`` after ``prev_item`` (e.g. how far the peer can have flown in
        ``dt_peer_s``); a reason makes the sample a candidate like a bad time.

    repeat_unstarted : bool, optional
        Before the clock started, a sample within ``slack_s`` at or behind the
        held candidate is a repeat (module docstring; default False).
    """

    def __init__(self, limits: ClockLimits | None = None,
                 fits: Callable[[T, T, float], str | None] | None = None,
                 repeat_unstarted: bool = False) -> None:  # fmt: skip
        self.limits = limits or ClockLimits()
        self.fits = fits
        self.repeat_unstarted = repeat_unstarted
        self._ref: _Ref[T] | None = None
        self._cand: _Ref[T] | None = None

    @property
    def peer_s(self) -> float | None:
        """The last accepted peer time, or None before the clock started."""
        return None if self._ref is None else self._ref.peer_s

    def bound_s(self, host_s: float | None) -> float | None:
        """The latest peer time the clock would accept at host time ``host_s`` [s].

        None before the clock started; inf when no rate bound applies (no host clock).
        """
        ref = self._ref
        if ref is None:
            return None
        if host_s is None or ref.host_s is None:
            return math.inf
        return ref.peer_s + max(host_s - ref.host_s, 0.0) * self.limits.max_speedup + (
            self.limits.slack_s)

    def start_held(self, lo_s: float, hi_s: float) -> T | None:
        """Start the clock from the held candidate if it lies in ``[lo_s, hi_s]``.

        For a receiver that learnt a reference the sender cannot move (module
        docstring, "Ceiling") after the candidate arrived. Returns its item, or
        None (clock started already, nothing held, or outside).
        """
        cand = self._cand
        if self._ref is not None or cand is None or not lo_s <= cand.peer_s <= hi_s:
            return None
        self._ref, self._cand = cand, None
        return cand.item

    def reset(self) -> None:
        """Forget everything (the next sample starts a new clock)."""
        self._ref = self._cand = None

    def _refuse(self, ref: _Ref[T], peer_s: float, host_s: float | None, item: T) -> str | None:
        """Why ``ref``'s clock refuses the sample (None: it accepts it)."""
        d = peer_s - ref.peer_s
        if d <= 0:
            return BACK
        if host_s is not None and ref.host_s is not None:
            allow = max(host_s - ref.host_s, 0.0) * self.limits.max_speedup + self.limits.slack_s
            if d > allow:
                return AHEAD
        if self.fits is not None:
            return self.fits(ref.item, item, d)
        return None

    def observe(self, peer_s: float, host_s: float | None, item: T,
                ceiling_s: float | None = None) -> Verdict[T]:  # fmt: skip
        """Judge one sample at peer time ``peer_s`` received at host time ``host_s``.

        ``ceiling_s``: the latest time the peer's clock can read [s] (module
        docstring); None: no such bound.
        """
        if not math.isfinite(peer_s) or peer_s < 0:
            return Verdict(INVALID, rejected=(INVALID,))
        if ceiling_s is not None and peer_s > ceiling_s:
            return Verdict(AHEAD, rejected=(AHEAD,))
        new = _Ref(peer_s, host_s, item)
        ref, cand = self._ref, self._cand
        if ref is None and ceiling_s is not None:
            self._ref, self._cand = new, None
            if cand is None:
                return Verdict(START)
            if cand.peer_s <= peer_s:  # under the ceiling too: it was genuine
                return Verdict(START, replay=(cand.item,))
            return Verdict(START, rejected=(cand.reason,))
        if (ref is None and cand is not None and self.repeat_unstarted
                and cand.peer_s - self.limits.slack_s <= peer_s <= cand.peer_s):  # fmt: skip
            return Verdict(REPEAT)
        if ref is not None:
            why = self._refuse(ref, peer_s, host_s, item)
            if why is None:
                self._ref, self._cand = new, None
                return Verdict(ACCEPT, rejected=() if cand is None else (cand.reason,))
            if why == BACK and peer_s >= ref.peer_s - self.limits.slack_s:
                return Verdict(REPEAT)
        else:
            why = "time_unconfirmed"
        if cand is not None and self._refuse(cand, peer_s, host_s, item) is None:
            kind = START if ref is None else (REBOOT if cand.peer_s < ref.peer_s else RESYNC)
            self._ref, self._cand = new, None
            return Verdict(kind, replay=(cand.item,))
        self._cand = _Ref(peer_s, host_s, item, why)
        return Verdict(HELD, rejected=() if cand is None else (cand.reason,))
