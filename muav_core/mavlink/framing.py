"""MAVLink framing shared by every link: the frame parser, its counters, the tlog writer.

Every link has non-blocking ``recv()``/``send(msg)`` and ``fileno()``. The
parser frames bytes itself and decodes each frame with pymavlink's
``MAVLink.decode``; junk bytes, bad CRC, unknown message ids, truncated frames
(datagram ends mid-frame) and oversized frames (payload longer than the message
defines) are counted in :class:`LinkStats` and dropped, never raised. After a
bad frame it resynchronises one byte later, so a valid frame behind a corrupt
one is not lost.

Tlogs: :class:`TlogWriter` writes records of a big-endian uint64 timestamp in
microseconds followed by the raw packet. The caller supplies the time (a clock
callable passed to :meth:`Link.log_to`), so lockstep runs and replays write
deterministic logs; only a realtime clock reads the wall clock. The low 2 bits
of the timestamp mark the direction as MAVProxy does (it stores the receiving
link number there and 3 for packets it sent): ``0`` = received by this end,
``3`` = sent by this end, so MAVProxy's tools read our logs the same way.
The writer flushes at least once a second of wall time (whenever it is
written to or :meth:`TlogWriter.poll` is called) and on close.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, BinaryIO

from muav_core.mavlink import dialect, encode
from muav_core.mavlink.signing import Verdict, Verifier

Message = Any

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
_MAX_FRAME = 10 + 255 + 2 + 13
RECV_BATCH = 512  # datagrams drained per recv() call, bounds the time one call takes
MAX_DATAGRAM_BYTES = 1400  # send_batch splits above this: fits a 1500-byte Ethernet MTU


class LinkError(OSError):
    """A link cannot be opened or used (bad URL, read-only link, closed)."""


@dataclass
class LinkStats:
    """Counters of one link. Rejected input is counted here and dropped.

    Attributes
    ----------
    rx_packets, rx_bytes, tx_packets, tx_bytes : int
        Good packets received / sent and raw bytes.
    junk_bytes : int
        Bytes that were not part of any frame (runs before a start marker).
    bad_crc : int
        Frames whose CRC (or CRC_EXTRA) did not match.
    unknown_id : int
        Frames with a message id outside our dialect (untrusted: see
        :mod:`muav_core.mavlink.signing`).
    truncated : int
        Frames cut short (a datagram ended mid-frame, or the stream closed).
    oversized : int
        Frames with a payload longer than their message defines.
    bad_signature : int
        Signed frames whose signature does not match our key, or malformed
        signed frames (signing links only).
    unsigned : int
        Unsigned frames on a signing link, other than the ids allowed unsigned.
    replay : int
        Correctly signed frames whose timestamp is not newer than their stream's
        (replayed, duplicated or reordered), or a new stream over a minute old.
    bad_other : int
        Any other decode failure.
    tx_dropped : int
        Sends that could not be delivered (no route yet, not connected, buffer
        full, refused).
    tx_datagrams : int
        Datagrams (or stream writes) sent.
    connects, disconnects : int
        Stream links: connections made (a TCP connect, an accepted client, a
        serial device reopened) and lost (peer closed, reset, device gone).
    """

    rx_packets: int = 0
    rx_bytes: int = 0
    tx_packets: int = 0
    tx_bytes: int = 0
    junk_bytes: int = 0
    bad_crc: int = 0
    unknown_id: int = 0
    truncated: int = 0
    oversized: int = 0
    bad_signature: int = 0
    unsigned: int = 0
    replay: int = 0
    bad_other: int = 0
    tx_dropped: int = 0
    tx_datagrams: int = 0
    connects: int = 0
    disconnects: int = 0

    @property
    def rejected(self) -> int:
        """Frames rejected for any reason (junk byte runs not included)."""
        return (
            self.bad_crc
            + self.unknown_id
            + self.truncated
            + self.oversized
            + self.bad_signature
            + self.unsigned
            + self.replay
            + self.bad_other
        )

    def as_dict(self) -> dict[str, int]:
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


class FrameParser:
    """Bytes -> messages, counting every kind of bad input instead of raising.

    Parameters
    ----------
    stats : LinkStats
        Where to count.
    """

    def __init__(self, stats: LinkStats) -> None:
        self._mod = dialect.load()
        self._mav = self._mod.MAVLink(None)
        self._mav.robust_parsing = True
        self._fast = encode.Decoder(self._mod)
        self.stats = stats
        self._pending = bytearray()
        self.verifier: Verifier | None = None  # set by Link.setup_signing

    @property
    def mav(self) -> Any:
        """The pymavlink ``MAVLink`` object used for decoding (signing setup goes here)."""
        return self._mav

    def feed(self, data: bytes, datagram: bool) -> list[Message]:
        """Parse ``data``; a datagram must hold whole frames, a stream may split them."""
        self.stats.rx_bytes += len(data)
        buf = self._pending + data if self._pending else bytearray(data)
        self._pending = bytearray()
        out: list[Message] = []
        i = 0
        n = len(buf)
        quiet_until = 0  # failures inside a span already counted as one bad frame are junk
        counted_truncated = False
        while i < n:
            b = buf[i]
            if b != MAGIC_V2 and b != MAGIC_V1:
                j = i + 1
                while j < n and buf[j] != MAGIC_V2 and buf[j] != MAGIC_V1:
                    j += 1
                if j > quiet_until:
                    self.stats.junk_bytes += j - max(i, quiet_until)
                i = j
                continue
            hlen = 10 if b == MAGIC_V2 else 6
            if n - i < 3:
                total = -1
            else:
                total = hlen + buf[i + 1] + 2
                if b == MAGIC_V2 and buf[i + 2] & 0x01:
                    total += 13
            if total < 0 or n - i < total:
                if not datagram:
                    self._pending = buf[i:]
                    return out
                if not counted_truncated and i >= quiet_until:
                    self.stats.truncated += 1
                    counted_truncated = True
                quiet_until = max(quiet_until, n)
                i += 1
                continue
            frame = buf[i : i + total]
            if self.verifier is not None and not self.check_signature(frame, i >= quiet_until):
                # Checked on the raw frame before decoding: an id our dialect does not
                # know, or any other, never bypasses it. Resynchronise as after bad CRC.
                quiet_until = max(quiet_until, i + total)
                i += 1
                continue
            counted = i >= quiet_until
            m = self._decode(frame, counted)
            if m is None:
                if self._resync:  # did not decode: resynchronise as pymavlink does
                    if counted:
                        quiet_until = i + total
                    i += 1
                else:  # decoded but refused (unknown id, oversized): the next frame
                    i += total
                continue
            out.append(m)
            i += total
        return out

    _resync = False  # the last refused frame did not decode (True) or was refused whole

    def _decode(self, frame: bytearray, count: bool = True) -> Message | None:
        """One whole frame's message, or None with the fault counted (``count``)."""
        try:
            # pymavlink's decoder for what the fast one declines (and every fault).
            m = self._fast.decode(frame) or self._mav.decode(frame)
        except self._mod.MAVError as exc:
            if count:
                self._count_error(str(exc))
            self._resync = True
            return None
        except Exception:  # noqa: BLE001 - a hostile frame must never escape
            if count:
                self.stats.bad_other += 1
            self._resync = True
            return None
        self._resync = False
        if m.get_msgId() == self._mod.MAVLINK_MSG_ID_UNKNOWN or m.get_type().startswith(
            "UNKNOWN_"
        ):
            self.stats.unknown_id += 1
            return None
        if m._header.mlen > type(m).unpacker.size:
            self.stats.oversized += 1
            return None
        self.stats.rx_packets += 1
        return m

    def decode_frame(self, frame: bytes | bytearray) -> Message | None:
        """Decode one whole frame whose signature was already checked (faults counted)."""
        return self._decode(bytearray(frame))  # as feed() hands it: pymavlink wants one

    def check_signature(self, frame: bytes | bytearray, count: bool = True) -> bool:
        """Signing links: verify one raw frame, counting a rejection; True if accepted.

        ``count=False`` inside a span already counted as one bad frame (resync).
        """
        if self.verifier is None:
            return True
        v = self.verifier.check(frame)
        if v.accepted:
            return True
        if not count:
            return False
        if v is Verdict.UNSIGNED:
            self.stats.unsigned += 1
        elif v in (Verdict.REPLAY, Verdict.STALE_STREAM):
            self.stats.replay += 1
        else:
            self.stats.bad_signature += 1
        return False

    def _count_error(self, reason: str) -> None:
        r = reason.lower()
        if "crc" in r:
            self.stats.bad_crc += 1
        elif "signature" in r:
            self.stats.bad_signature += 1
        else:
            self.stats.bad_other += 1


def count_frames(data: bytes | bytearray) -> int:
    """Frames in a datagram, by walking the headers (at least 1 for non-empty data)."""
    n = len(data)
    i = 0
    frames = 0
    while i + 3 <= n and data[i] in (MAGIC_V1, MAGIC_V2):
        b = data[i]
        total = (10 if b == MAGIC_V2 else 6) + data[i + 1] + 2
        if b == MAGIC_V2 and data[i + 2] & 0x01:
            total += 13
        i += total
        frames += 1
    return frames if frames else (1 if n else 0)


class TlogWriter:
    """Writes a ``.tlog``: big-endian uint64 microseconds + raw packet per record.

    The low 2 bits of the timestamp mark the direction: 0 received, 3 sent
    (module docstring). Usable by both ends of a link.

    Parameters
    ----------
    path : str or Path
        File to create (truncated).
    flush_interval_s : float
        Longest wall time between flushes while being written to.
    """

    RECEIVED = 0
    SENT = 3

    def __init__(self, path: str | Path, flush_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self._f: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()
        self.records = 0

    def write(self, t_us: int, packet: bytes, sent: bool) -> None:
        """Append one packet logged at ``t_us`` (supplied by the caller)."""
        stamp = (int(t_us) & ~3) | (self.SENT if sent else self.RECEIVED)
        self._f.write(struct.pack(">Q", stamp & 0xFFFFFFFFFFFFFFFF))
        self._f.write(packet)
        self.records += 1
        self.poll()

    def poll(self) -> None:
        """Flush if the last flush was ``flush_interval_s`` ago or more."""
        now = time.monotonic()
        if now - self._last_flush >= self._flush_interval_s:
            self._f.flush()
            self._last_flush = now

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = [
    "FrameParser",
    "LinkError",
    "LinkStats",
    "MAGIC_V1",
    "MAGIC_V2",
    "MAX_DATAGRAM_BYTES",
    "Message",
    "RECV_BATCH",
    "TlogWriter",
    "count_frames",
]
