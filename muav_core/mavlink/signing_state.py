"""MAVLink 2 signing state that survives a restart, kept next to the key file.

What the references do
----------------------
The MAVLink signing specification asks a system to store its current
timestamp in persistent storage regularly (at least once a minute) and to
start from the larger of its clock and the stored timestamp; a stream it has
not seen is accepted if its timestamp is no more than one minute behind.
ArduPilot (``GCS_Signing.cpp``) stores the key and one timestamp (the largest
of its links', which the MAVLink library raises to every accepted incoming
timestamp) every 30 s and on every GPS time update, and on boot starts its
links from it. It does not store the per-stream timestamps, so after a reboot a
frame captured in the minute before it is a "new stream" inside the window and
accepted again.

What muav does
--------------
One state file per process role (:func:`state_path`): ``KEYFILE.ROLE.state``,
ROLE ``gcs`` for the ground station, ``aircraft<N>`` for emulated aircraft
``N`` (whichever process emulates it: a whole fleet or ``--only N``),
``radar`` for the radar payload. The ground station and the fleet of
``muav demo`` share one key file and write different state files. JSON::

    {"format": "muav-signing-state/1", "saved_unix_s": 1718000000.25,
     "interval_s": 1.0, "clean_exit": false,
     "links": {"255/190 udpin:0.0.0.0:14550":
               {"tx": 299296000025000, "newest": 299296000024000,
                "streams": {"0/1/1": 299296000024000}}}}

per link (named ``"SYSID/COMPID URL"``): the last timestamp this process
signed with (``tx``), the newest valid timestamp received, and per stream
``LINK_ID/SYSID/COMPID`` its last timestamp carried forward to ``saved_unix_s``
(last timestamp + the time since it was received: the stream's clock at the
save). Timestamps are in the signature's 10 us ticks since 2015-01-01.

It is written atomically (a temporary file in the same directory, then
``os.replace``), at most once per ``interval_s`` (1 s): when a signed frame
is accepted or a timestamp issued and a second has passed since the last
write, so the frame that triggers a write is in it; and when a link closes
(a normal exit, SIGINT, SIGTERM): the last one marks ``clean_exit`` and is
``fsync``-ed.

Start rule (crash between two writes)
-------------------------------------
After a SIGKILL the file lacks at most what was accepted in the ``interval_s``
after its last write, whose timestamps are at most ``interval_s`` past what the
file holds (plus network jitter). On load, with ``slack = interval_s +
margin_s`` (1 s + 1 s; 0 after a clean exit, whose write holds everything
accepted), everything up to the last write + slack counts as seen:

- a stream not in the file must be newer than ``saved_unix_s + slack``
  (``Verifier.floor_ticks``, on our clock);
- a stream in the file must be newer than the larger of that and its stored
  timestamp + slack (on its own clock, so a sender whose clock runs ahead of
  ours is covered too);
- this process signs from above ``max(tx, saved_unix_s) + slack``, so its
  first frames are never taken for a replay, even if our clock went back.

A frame sent while this process was down was never accepted by it, so the
spec's one-minute rule still applies to it (as to frames already queued on
the socket when the process starts).

Not covered: a stream first heard after the last write (so not in the file)
whose sender's clock runs more than ``margin_s`` ahead of ours; keep clocks in
step (NTP, GPS). Cost: after a crash and a restart quicker than ``slack``,
frames in flight are dropped (counted as ``replay``) until then, or ``D``
seconds longer from a sender whose clock is ``D`` behind ours. A missing file
(first start with this key) means the spec's rule alone; an unusable one is
taken as written, without a clean exit, at its mtime; each says so in one
warning line. A file that cannot be read at all is a
:class:`SigningStateError`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from muav_core.mavlink.signing import (
    TICKS_PER_S,
    Signer,
    SigningKeyError,
    Verifier,
    unix_to_ticks,
)

log = logging.getLogger("muav.signing")

STATE_FORMAT = "muav-signing-state/1"
SAVE_INTERVAL_S = 1.0
"""At most one write per this many seconds (ArduPilot: 30 s to spare its FRAM)."""
MARGIN_S = 1.0
"""Added to the write interval on start: network jitter and clock granularity."""
FUTURE_WARN_S = 60.0

Stream = tuple[int, int, int]


class SigningStateError(SigningKeyError):
    """A signing state file that exists but cannot be read."""


def state_path(key_path: str | Path, role: str) -> Path:
    """The state file of ``role`` (``gcs``, ``aircraft<N>``, ``radar``) for a key file."""
    return Path(f"{key_path}.{role}.state")


def link_name(source_system: int, source_component: int, url: str) -> str:
    """How a link is named in the state file: ``"SYSID/COMPID URL"``."""
    return f"{source_system}/{source_component} {url}"


def _stream_key(s: Stream) -> str:
    return f"{s[0]}/{s[1]}/{s[2]}"


def _parse_stream(text: str) -> Stream:
    a, b, c = (int(x) for x in text.split("/"))
    if not all(0 <= x <= 255 for x in (a, b, c)):
        raise ValueError(f"stream {text!r} out of range")
    return (a, b, c)


def _ticks(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 1 << 48:
        raise ValueError(f"{what} is not a 48-bit timestamp")
    return value


def _parse(data: bytes) -> tuple[float, float, bool, dict[str, dict[str, Any]]]:
    """(saved_unix_s, interval_s, clean_exit, links) of a state file; ValueError if not one."""
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON ({exc.__class__.__name__})") from None
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT:
        raise ValueError(f"not a {STATE_FORMAT} file")
    saved, interval, links = doc.get("saved_unix_s"), doc.get("interval_s"), doc.get("links")
    for name, v in (("saved_unix_s", saved), ("interval_s", interval)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} is not a non-negative number")
    if not isinstance(links, dict):
        raise ValueError("links is not a table")
    if not isinstance(doc.get("clean_exit", False), bool):
        raise ValueError("clean_exit is not true or false")
    out: dict[str, dict[str, Any]] = {}
    for name, ent in links.items():
        if not isinstance(ent, dict) or not isinstance(ent.get("streams", {}), dict):
            raise ValueError(f"link {name!r} is not a table")
        tx = ent.get("tx")
        out[name] = {
            "tx": None if tx is None else _ticks(tx, f"link {name!r} tx"),
            "newest": _ticks(ent.get("newest", 0), f"link {name!r} newest"),
            "streams": {_parse_stream(k): _ticks(v, f"link {name!r} stream {k}")
                        for k, v in ent.get("streams", {}).items()},
        }  # fmt: skip
    return float(saved), float(interval), bool(doc.get("clean_exit")), out  # type: ignore[arg-type]


class SigningState:
    """The persisted signing state of one process role (see the module docstring).

    Parameters
    ----------
    path : Path
        The state file (:func:`state_path`).
    interval_s : float
        Least time between two writes.
    margin_s : float
        Added to the interval on start.
    clock_s, monotonic_s : callable
        UNIX time and a monotonic clock [s] (injectable for tests).
    """

    def __init__(
        self,
        path: str | Path,
        interval_s: float = SAVE_INTERVAL_S,
        margin_s: float = MARGIN_S,
        clock_s: Callable[[], float] = time.time,
        monotonic_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.interval_s = interval_s
        self.margin_s = margin_s
        self.clock_s = clock_s
        self.monotonic_s = monotonic_s
        self.saves = 0
        self._saved_unix_s: float | None = None  # of the file loaded
        self._slack_s = interval_s + margin_s
        self._floor_ticks = 0
        self._start_s = clock_s()
        self._file: dict[str, dict[str, Any]] = {}  # per link, as loaded (carried over)
        self._links: dict[str, tuple[Verifier | None, Signer | None]] = {}
        self._open: set[str] = set()  # attached links not yet released
        self._next_save_s = -math.inf  # the first accepted frame is written at once
        self._write_failed = False

    @classmethod
    def open(cls, key_path: str | Path, role: str, **kwargs: Any) -> SigningState:
        """Load the state of ``role`` beside ``key_path`` (see :meth:`load`)."""
        st = cls(state_path(key_path, role), **kwargs)
        st.load()
        return st

    # ------------------------------------------------------------------ loading

    def load(self) -> None:
        """Read the file and compute the start point; one warning line if unusable.

        Raises
        ------
        SigningStateError
            The file exists but cannot be read (permissions, a directory, I/O).
        """
        now = self._start_s
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            log.warning("signing state %s not found (first start with this key?): starting "
                        "fresh", self.path)  # fmt: skip
            return
        except OSError as exc:
            raise SigningStateError(
                f"signing state file {self.path}: cannot read: {exc.strerror or exc}"
            ) from None
        try:
            saved, interval, clean, links = _parse(data)
        except ValueError as exc:
            try:
                mtime = self.path.stat().st_mtime
            except OSError:
                mtime = now
            log.warning("signing state %s unusable (%s): ignoring it, refusing frames signed "
                        "before its last change + %g s", self.path, exc, self._slack_s)  # fmt: skip
            self._floor_ticks = unix_to_ticks(mtime + self._slack_s)
            return
        # After a clean exit the file holds everything accepted: nothing to add.
        self._slack_s = 0.0 if clean else max(interval, self.interval_s) + self.margin_s
        if saved > now + FUTURE_WARN_S:
            log.warning("signing state %s was saved %.0f s in the future (clock set back?): "
                        "frames signed before then are refused", self.path,
                        saved - now)  # fmt: skip
        self._saved_unix_s = saved
        self._file = links
        self._floor_ticks = unix_to_ticks(saved + self._slack_s)

    @property
    def floor_ticks(self) -> int:
        """Streams not in the file must be newer than this (the start rule)."""
        return self._floor_ticks

    def attach(self, name: str, verifier: Verifier | None = None,
               signer: Signer | None = None, released: bool = True) -> None:
        """Apply the loaded state of link ``name`` and keep it up to date from now on.

        ``released``: the link calls :meth:`release` when it closes (the last one
        released makes the exit write).
        """
        ent = self._file.get(name, {})
        saved = self._saved_unix_s
        carry_ticks = int(self._slack_s * TICKS_PER_S)
        if verifier is not None:
            verifier.floor_ticks = max(verifier.floor_ticks, self._floor_ticks)
            verifier.newest_ticks = max(verifier.newest_ticks, ent.get("newest", 0))
            for stream, ts in ent.get("streams", {}).items():
                last = max(ts + carry_ticks, self._floor_ticks)
                verifier.streams[stream] = max(verifier.streams.get(stream, 0), last)
            verifier.on_accept = self.tick
        if signer is not None:
            if saved is not None:
                tx = ent.get("tx")
                base = max(unix_to_ticks(saved), tx if tx is not None else 0)
                signer.advance_to(base + int(self._slack_s * TICKS_PER_S))
            else:
                signer.advance_to(self._floor_ticks)
            signer.on_sign = self.tick
        self._links[name] = (verifier, signer)
        if released:
            self._open.add(name)

    # ------------------------------------------------------------------ saving

    def tick(self) -> None:
        """Write if ``interval_s`` has passed since the last write (called per frame)."""
        if self.monotonic_s() >= self._next_save_s:
            self.save()

    def snapshot(self) -> dict[str, Any]:
        """The document :meth:`save` writes now."""
        now = self.clock_s()
        links: dict[str, Any] = {}
        for name, ent in self._file.items():  # links not attached this run: carried over
            links[name] = self._dump(ent["tx"], ent["newest"], ent["streams"], now)
        for name, (verifier, signer) in self._links.items():
            old = self._file.get(name, {})
            tx = signer.issued_ticks if signer is not None else None
            if tx is None:
                tx = old.get("tx")
            streams: dict[Stream, int] = dict(old.get("streams", {}))
            newest = old.get("newest", 0)
            if self._saved_unix_s is not None:  # carried forward to now, as stored
                d = int(max(0.0, now - self._saved_unix_s) * TICKS_PER_S)
                streams = {s: ts + d for s, ts in streams.items()}
            if verifier is not None:
                newest = max(newest, verifier.newest_ticks)
                for s, heard in verifier.heard_s.items():
                    ts = verifier.streams[s] + int(max(0.0, now - heard) * TICKS_PER_S)
                    streams[s] = max(streams.get(s, 0), ts)
            links[name] = {"tx": tx, "newest": newest,
                           "streams": {_stream_key(s): ts for s, ts in sorted(streams.items())}}
        return {"format": STATE_FORMAT, "saved_unix_s": now, "interval_s": self.interval_s,
                "clean_exit": not self._open, "links": links}  # fmt: skip

    def _dump(self, tx: int | None, newest: int, streams: dict[Stream, int],
              now: float) -> dict[str, Any]:
        d = 0
        if self._saved_unix_s is not None:
            d = int(max(0.0, now - self._saved_unix_s) * TICKS_PER_S)
        return {"tx": tx, "newest": newest,
                "streams": {_stream_key(s): ts + d for s, ts in sorted(streams.items())}}

    def save(self, sync: bool = False) -> bool:
        """Write the state atomically now; False (and one warning, once) if it cannot."""
        self._next_save_s = self.monotonic_s() + self.interval_s
        text = json.dumps(self.snapshot(), indent=1, sort_keys=True) + "\n"
        tmp = None
        try:
            fd, tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp",
                                       dir=self.path.parent)  # fmt: skip
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
                if sync:
                    f.flush()
                    os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            if tmp is not None:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
            if not self._write_failed:
                self._write_failed = True
                log.warning("signing state %s: cannot write (%s): replays across a restart "
                            "are refused only from the restart time on", self.path,
                            exc.strerror or exc)  # fmt: skip
            return False
        self.saves += 1
        return True

    def release(self, name: str) -> None:
        """Link ``name`` closed: write now, marked a clean exit once every link is closed."""
        self._open.discard(name)
        self.save(sync=not self._open)

    def close(self) -> None:
        """The exit write (synced to disk, a clean exit) for every link still open."""
        self._open.clear()
        self.save(sync=True)


def open_state(key_path: str | Path, role: str) -> SigningState:
    """:meth:`SigningState.open` with the defaults (what the commands call)."""
    return SigningState.open(key_path, role)


__all__ = [
    "MARGIN_S",
    "SAVE_INTERVAL_S",
    "STATE_FORMAT",
    "SigningState",
    "SigningStateError",
    "link_name",
    "open_state",
    "state_path",
]
