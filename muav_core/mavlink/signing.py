"""MAVLink 2 message signing: keys, timestamps, and the frame-level check.

A signed MAVLink 2 frame sets bit 0 of ``incompat_flags`` and carries 13 bytes
after its CRC: ``link_id`` (1 byte), a 48-bit little-endian ``timestamp`` in
units of 10 us since 2015-01-01 00:00:00 UTC, and the first 6 bytes of
``SHA-256(key + frame[:-6])`` (everything from the start marker to the
timestamp). This module checks that on the raw frame, before and independent
of decoding, so a message id our dialect does not know can never bypass it
(pymavlink returns ``UNKNOWN_<id>`` before its own signature check, so on
its own an unsigned frame with an unknown id would get through).

Replay protection follows the MAVLink signing specification: a *stream* is
``(link_id, sysid, compid)``; each stream's timestamp must strictly increase
(a replayed or reordered frame is rejected), and a stream seen for the first
time is accepted only if its timestamp is no more than one minute behind the
receiver's own notion of time (the larger of its clock and the newest valid
timestamp it has seen). Unlike pymavlink, a stream's timestamp is only
advanced by a frame whose signature is valid, so a forged frame cannot poison
it.

Across a restart the spec's window would let a frame captured in the minute
before the restart through again (a restarted receiver knows no stream yet).
:mod:`muav_core.mavlink.signing_state` keeps what is needed next to the key
file and, on start, sets each :class:`Verifier`'s ``floor_ticks`` (a stream
not yet heard must be newer than it) and restored ``streams``, and each
:class:`Signer`'s first timestamp (:meth:`Signer.advance_to`).

Unsigned frames are rejected except for the message ids a :class:`Verifier`
is told to accept unsigned (ArduPilot accepts RADIO_STATUS unsigned; HEARTBEAT
only where configured).

Keys: :func:`load_key` reads a file holding either exactly 32 raw bytes (the
key) or a passphrase, hashed with SHA-256 as MAVProxy's ``signing setup``
does.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

KEY_BYTES = 32
SIGNATURE_BYTES = 13
IFLAG_SIGNED = 0x01
EPOCH_2015_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
TICKS_PER_S = 100_000  # timestamp unit: 10 us
NEW_STREAM_WINDOW_TICKS = 60 * TICKS_PER_S  # the spec's one minute
MSG_ID_HEARTBEAT = 0
MSG_ID_RADIO_STATUS = 109


class SigningKeyError(ValueError):
    """A signing key file that cannot be used."""


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the passphrase (UTF-8), MAVProxy's ``signing setup PASSPHRASE``."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a signing key file: 32 raw bytes, or a passphrase (hashed with SHA-256).

    A file of exactly 32 bytes is the key itself. Anything else is a passphrase:
    UTF-8 text, trailing newline(s) removed, then SHA-256.

    Raises
    ------
    SigningKeyError
        Unreadable, empty, or not UTF-8.
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{path}: {exc.strerror or exc}") from exc
    if len(data) == KEY_BYTES:
        return data
    try:
        text = data.decode("utf-8").rstrip("\r\n")
    except UnicodeDecodeError as exc:
        raise SigningKeyError(f"{path}: neither 32 raw bytes nor a UTF-8 passphrase") from exc
    if not text:
        raise SigningKeyError(f"{path}: empty key file")
    return key_from_passphrase(text)


def unix_to_ticks(unix_s: float) -> int:
    """UNIX time [s] to a signing timestamp (10 us since 2015-01-01)."""
    return max(0, int((unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def signature_of(key: bytes, signed_part: bytes) -> bytes:
    """First 6 bytes of SHA-256(key + frame up to and including the timestamp)."""
    return hashlib.sha256(key + signed_part).digest()[:6]


class Verdict(Enum):
    """Outcome of :meth:`Verifier.check` for one frame."""

    OK = "ok"  # signed, valid, fresh
    UNSIGNED_ALLOWED = "unsigned_allowed"  # unsigned, but its id may be
    UNSIGNED = "unsigned"  # unsigned and not allowed: reject
    BAD_SIGNATURE = "bad_signature"  # signature does not match the key: reject
    REPLAY = "replay"  # valid signature, timestamp not newer than the stream's: reject
    STALE_STREAM = "stale_stream"  # new stream more than a minute behind: reject
    MALFORMED = "malformed"  # not a MAVLink 2 frame of consistent length: reject

    @property
    def accepted(self) -> bool:
        return self in (Verdict.OK, Verdict.UNSIGNED_ALLOWED)


@dataclass
class Verifier:
    """Checks signatures and freshness of received frames (one per receiving link).

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    allow_unsigned_ids : frozenset of int
        Message ids accepted without a signature (default: RADIO_STATUS only).
    clock_s : callable
        UNIX time [s], for the new-stream window (injectable for tests).
    streams : dict
        ``(link_id, sysid, compid)`` -> the stream's last accepted timestamp.
    newest_ticks : int
        The newest valid timestamp seen on any stream.
    floor_ticks : int
        A stream not in ``streams`` is accepted only above this timestamp (set
        on start from the persisted state; 0: the spec's rule alone).
    heard_s : dict
        Stream -> ``clock_s()`` when its last frame was accepted (this run).
    on_accept : callable, optional
        Called after each accepted signed frame (the persisted state's rate-bounded save).
    """

    key: bytes
    allow_unsigned_ids: frozenset[int] = frozenset({MSG_ID_RADIO_STATUS})
    clock_s: Callable[[], float] = time.time
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    newest_ticks: int = 0
    floor_ticks: int = 0
    heard_s: dict[tuple[int, int, int], float] = field(default_factory=dict)
    on_accept: Callable[[], None] | None = None

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, not {len(self.key)}")

    def check(self, frame: bytes | bytearray) -> Verdict:
        """Verdict on one complete frame (MAVLink 1 frames cannot be signed)."""
        n = len(frame)
        if n < 12:
            return Verdict.MALFORMED
        if frame[0] != 0xFD:
            return Verdict.UNSIGNED  # MAVLink 1 has no signature: never trusted
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        if not frame[2] & IFLAG_SIGNED:
            if n != 12 + frame[1]:
                return Verdict.MALFORMED
            allowed = msgid in self.allow_unsigned_ids
            return Verdict.UNSIGNED_ALLOWED if allowed else Verdict.UNSIGNED
        if n != 12 + frame[1] + SIGNATURE_BYTES:
            return Verdict.MALFORMED
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        if not _consteq(signature_of(self.key, bytes(frame[:-6])), bytes(frame[-6:])):
            return Verdict.BAD_SIGNATURE
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        else:
            if ts <= self.floor_ticks:  # sent before this receiver's restart: seen
                return Verdict.REPLAY
            local = max(self.newest_ticks, unix_to_ticks(self.clock_s()))
            if ts + NEW_STREAM_WINDOW_TICKS < local:
                return Verdict.STALE_STREAM
        self.streams[stream] = ts
        self.newest_ticks = max(self.newest_ticks, ts)
        if self.on_accept is not None:
            self.heard_s[stream] = self.clock_s()
            self.on_accept()
        return Verdict.OK


def _consteq(a: bytes, b: bytes) -> bool:
    import hmac

    return hmac.compare_digest(a, b)


@dataclass
class Signer:
    """Timestamps for outgoing signed frames: never behind the clock, strictly increasing.

    pymavlink's packer computes the flags, the CRC and the signature
    (``MAVLink.signing``); this object owns the timestamp it uses, so it
    starts from the wall clock (a restarted sender is a fresh, newer stream)
    and increases by one tick per frame.

    Parameters
    ----------
    key : bytes
        The 32-byte secret key.
    link_id : int
        This link's id in the signature (0..255).
    clock_s : callable
        UNIX time [s].
    on_sign : callable, optional
        Called after each timestamp issued (the persisted state's rate-bounded save).
    """

    key: bytes
    link_id: int = 0
    clock_s: Callable[[], float] = time.time
    on_sign: Callable[[], None] | None = None
    _last: int = -1
    _issued: int = -1

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"signing key must be {KEY_BYTES} bytes, not {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError("link_id must be 0..255")

    def next_timestamp(self) -> int:
        """The timestamp for the next frame (strictly greater than the previous one)."""
        ts = max(self._last + 1, unix_to_ticks(self.clock_s()))
        self._last = self._issued = ts
        if self.on_sign is not None:
            self.on_sign()
        return ts

    @property
    def issued_ticks(self) -> int | None:
        """The last timestamp put on a frame (None: none yet)."""
        return self._issued if self._issued >= 0 else None

    def advance_to(self, ticks: int) -> None:
        """Make every later timestamp greater than ``ticks`` (a restart's start point)."""
        self._last = max(self._last, ticks)


__all__ = [
    "KEY_BYTES",
    "SigningKeyError",
    "Signer",
    "Verdict",
    "Verifier",
    "key_from_passphrase",
    "load_key",
    "signature_of",
    "unix_to_ticks",
]
