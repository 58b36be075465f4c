"""Links: one URL factory for every MAVLink transport, non-blocking, never raising on bad bytes.

``open_link(url)`` gives the same interface for

``udpin:HOST:PORT``
    A listening UDP socket that talks to many peers. Each received packet
    records the address its system id was last heard from; a sent message
    with a non-zero ``target_system`` goes to that peer only, anything else
    (HEARTBEAT, broadcasts) to every known peer. Port 0 binds an ephemeral port
    (see :attr:`Link.local_address`).
``udpout:HOST:PORT``
    A UDP socket sending to one address (bound to an ephemeral local port) and
    receiving whatever comes back, like one ArduPlane SITL serial port.
``tcp:HOST:PORT``
    A TCP client (a stream: frames may span reads). Opening it never fails
    for want of a peer: it connects without blocking, and while the peer is
    not listening (refused, unreachable, a name that does not resolve yet) or
    after the peer closed or reset the connection, it retries after 0.5 s,
    backing off to every 2 s. Meanwhile :meth:`Link.recv` returns ``[]`` and
    :meth:`Link.send` counts ``tx_dropped``. A frame cut short by a lost
    connection is counted as truncated, never glued to the next connection's
    bytes.
``tcpin:HOST:PORT``
    A listening TCP socket (a companion computer or a radio bridge that
    connects out). Any number of clients at once, each a stream with its own
    parser; like ``udpin``, a message with a non-zero ``target_system`` goes to
    the client that system was last heard on, anything else to every client.
    Port 0 binds an ephemeral port.
``serial:DEVICE:BAUD``
    A serial port (a telemetry radio), raw 8N1 at BAUD via ``termios``
    (:mod:`muav_core.mavlink.serial_link`); a stream link. A device that
    cannot be opened raises at once; one that disappears later is reopened by
    path with the same backoff.
``tlog:PATH``
    A reader of a ``.tlog``; :meth:`Link.recv` yields the logged packets in
    order, each with ``_timestamp`` (s) and ``_tlog_usec`` / ``_tlog_sent``.
    Read-only.
``mem:NAME``
    An in-memory bus for tests, like python-can's virtual bus: every endpoint
    opened with the same NAME in this process receives every packet any other
    endpoint sends (routing by ``target_system`` is the receiver's business,
    as on a shared radio). Backed by Unix datagram socket pairs so that
    :meth:`Link.fileno` works with ``select``/asyncio.

Stream links (``tcp``, ``tcpin``, ``serial``) report each change of state
once, as one line passed to :attr:`Link.on_event` (default
:func:`print_event`: stderr) and kept in :attr:`Link.events`::

    tcp:127.0.0.1:5762: waiting for the peer (connection refused); retrying
    tcp:127.0.0.1:5762: connected
    tcp:127.0.0.1:5762: peer closed the connection; reconnecting
    tcpin:0.0.0.0:5770: client 127.0.0.1:40412 connected
    tcpin:0.0.0.0:5770: client 127.0.0.1:40412 disconnected (peer closed the connection)
    serial:/dev/ttyUSB0:57600: device lost (hang-up); reopening
    serial:/dev/ttyUSB0:57600: device reopened

and count them in :class:`LinkStats` (``connects``, ``disconnects``). Their
:meth:`Link.fileno` is an epoll descriptor that stays the same across
reconnections (the socket or device behind it changes); :func:`wait_readable`
also drives their reconnection and bounds its wait by the next retry. The same
``tcpin`` port or serial device opened again in one process is shared: each
link gets every byte read, as on a ``mem`` bus (the emulated fleet opens one
link per aircraft on the same URL).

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

import abc
import collections
import contextlib
import errno
import logging
import math
import os
import select
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, BinaryIO

from muav_core.mavlink import dialect, encode
from muav_core.mavlink.signing import (
    MSG_ID_HEARTBEAT,
    MSG_ID_RADIO_STATUS,
    Signer,
    Verdict,
    Verifier,
)
from muav_core.mavlink.signing_state import SigningState, link_name

Message = Any
log = logging.getLogger(__name__)

_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD
_MAX_FRAME = 10 + 255 + 2 + 13
_RECV_BATCH = 512  # datagrams drained per recv() call, bounds the time one call takes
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
            if b != _MAGIC_V2 and b != _MAGIC_V1:
                j = i + 1
                while j < n and buf[j] != _MAGIC_V2 and buf[j] != _MAGIC_V1:
                    j += 1
                if j > quiet_until:
                    self.stats.junk_bytes += j - max(i, quiet_until)
                i = j
                continue
            hlen = 10 if b == _MAGIC_V2 else 6
            if n - i < 3:
                total = -1
            else:
                total = hlen + buf[i + 1] + 2
                if b == _MAGIC_V2 and buf[i + 2] & 0x01:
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
    while i + 3 <= n and data[i] in (_MAGIC_V1, _MAGIC_V2):
        b = data[i]
        total = (10 if b == _MAGIC_V2 else 6) + data[i + 1] + 2
        if b == _MAGIC_V2 and data[i + 2] & 0x01:
            total += 13
        i += total
        frames += 1
    return frames if frames else (1 if n else 0)


_HAS_TARGET: dict[type, bool] = {}


def _target_of(msg: Message) -> int:
    """``target_system`` of a message (0 = broadcast, or a message without one)."""
    cls = type(msg)
    has = _HAS_TARGET.get(cls)
    if has is None:  # per message class, once
        has = _HAS_TARGET[cls] = "target_system" in msg.get_fieldnames()
    return int(getattr(msg, "target_system", 0)) if has else 0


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


def read_tlog(path: str | Path) -> Iterator[tuple[int, bool, Message]]:
    """Records of a tlog as ``(t_us, sent, message)``; bad records are skipped and counted.

    ``t_us`` has the direction bits cleared. Frames are parsed as a stream after
    each 8-byte timestamp (a record's packet is one frame).
    """
    link = TlogLink(f"tlog:{path}", str(path))
    try:
        while True:
            msgs = link.recv()
            if not msgs:
                return
            for m in msgs:
                yield m._tlog_usec, m._tlog_sent, m
    finally:
        link.close()


# ----------------------------------------------------------------------------- links


class Link(abc.ABC):
    """Common part of every link: packing, parsing, stats, peers, logging.

    Attributes
    ----------
    url : str
        The URL it was opened with.
    stats : LinkStats
        Counters (see :class:`LinkStats`).
    peers : dict[int, object]
        System id -> the address it was last heard from.
    on_event : callable or None
        Called with one line of text at each change of a stream link's state
        (``"tcp:127.0.0.1:5762: connected"``); by default :func:`print_event`
        (stderr). Set it to None to keep quiet, or to your own callable.
    events : list[str]
        The last 100 such lines, oldest first (also kept when ``on_event`` is None).
    drained : bool
        The last :meth:`recv` read everything the transport had. False when it
        stopped at its batch limit with input still waiting: a caller that judges
        timeouts (an overdue ack, a silent peer) waits until it has read up, or what
        it is waiting for may be sitting unread in the socket.
    """

    datagram = True
    drained = True

    def __init__(self, url: str, source_system: int, source_component: int) -> None:
        self.url = url
        self.stats = LinkStats()
        self._parser = FrameParser(self.stats)
        mod = dialect.load()
        self._packer = mod.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.peers: dict[int, Any] = {}
        self._autopilots: set[int] = set()  # systems whose component 1 was heard
        self._queue: collections.deque[Message] = collections.deque()
        self._tlog: TlogWriter | None = None
        self._clock_us: Callable[[], int] | None = None
        self.closed = False
        self._signer: Signer | None = None
        self._signing_state: SigningState | None = None
        # Fault injection and other adapters: when set, raw datagrams go through these
        # instead of straight to the socket / the parser (see :meth:`deliver`).
        self.tx_interceptor: Callable[[bytes, int], None] | None = None
        self._corked: dict[int, bytearray] | None = None  # see cork()
        self.rx_interceptor: Callable[[bytes, Any], None] | None = None
        self.on_event: Callable[[str], None] | None = print_event
        self.events: list[str] = []

    # -- identity
    @property
    def source_system(self) -> int:
        return int(self._packer.srcSystem)

    @property
    def source_component(self) -> int:
        return int(self._packer.srcComponent)

    @property
    def mav(self) -> Any:
        """pymavlink ``MAVLink`` used to pack (``mav.xxx_encode`` builds messages)."""
        return self._packer

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound (host, port) of a socket link, else None."""
        return None

    # -- signing
    def setup_signing(
        self,
        key: bytes,
        link_id: int = 0,
        allow_unsigned_heartbeat: bool = False,
        clock_s: Callable[[], float] = time.time,
        state: SigningState | None = None,
    ) -> None:
        """Sign every frame sent and accept only correctly signed, fresh frames.

        Unsigned frames are accepted only for RADIO_STATUS (as ArduPilot does) and,
        with ``allow_unsigned_heartbeat``, HEARTBEAT. Rejections are counted in
        :attr:`stats` (``unsigned``, ``bad_signature``, ``replay``); see
        :mod:`muav_core.mavlink.signing`. With ``state`` the timestamps survive a
        restart (:mod:`muav_core.mavlink.signing_state`; written again on :meth:`close`).
        """
        allowed = {MSG_ID_RADIO_STATUS}
        if allow_unsigned_heartbeat:
            allowed.add(MSG_ID_HEARTBEAT)
        self._parser.verifier = Verifier(key, frozenset(allowed), clock_s)
        self._signer = Signer(key, link_id, clock_s)
        if state is not None:
            name = link_name(self.source_system, self.source_component, self.url)
            state.attach(name, self._parser.verifier, self._signer)
        self._signing_state = state
        sig = self._packer.signing
        sig.secret_key = key
        sig.link_id = link_id
        sig.sign_outgoing = True

    @property
    def signing(self) -> bool:
        """Whether this link signs and verifies."""
        return self._signer is not None

    def accept_frame(self, frame: bytes | bytearray) -> bool:
        """Signature check of one raw frame for code that bypasses the parser (counted)."""
        return self._parser.check_signature(frame)

    def log_to(self, writer: TlogWriter | None, clock_us: Callable[[], int] | None) -> None:
        """Log every packet sent and received to ``writer``, stamped by ``clock_us()``."""
        self._tlog = writer
        self._clock_us = clock_us

    def _log(self, packet: bytes, sent: bool) -> None:
        if self._tlog is not None and self._clock_us is not None:
            self._tlog.write(self._clock_us(), packet, sent)

    # -- receiving
    def _receive(self, data: bytes, addr: Any) -> None:
        """A datagram (or stream chunk) off the transport."""
        if self.rx_interceptor is not None:
            self.rx_interceptor(data, addr)
        else:
            self._ingest(data, addr)

    def deliver(self, data: bytes, addr: Any) -> None:
        """Hand raw bytes to the parser as if just received (for an ``rx_interceptor``)."""
        self._ingest(data, addr)

    def _ingest(self, data: bytes, addr: Any) -> None:
        self._accept(self._parser.feed(data, self.datagram), addr)

    def _route(self, m: Message, addr: Any) -> None:
        """Learn where ``m``'s system is reached from a message just parsed from ``addr``."""
        sysid = int(m.get_srcSystem())
        # A system is reached where its autopilot (component 1) speaks from: once it
        # has been heard, another component of that system (a radar payload on its
        # own socket) never takes the route.
        if m.get_srcComponent() == 1:
            self._autopilots.add(sysid)
            self.peers[sysid] = addr
        elif sysid not in self._autopilots:
            self.peers[sysid] = addr

    def _accept(self, msgs: list[Message], addr: Any) -> None:
        """Route, log and queue messages just parsed from ``addr``."""
        for m in msgs:
            self._route(m, addr)
            if self._tlog is not None:
                self._log(bytes(m.get_msgbuf()), sent=False)
            self._queue.append(m)

    @abc.abstractmethod
    def _pump(self) -> None:
        """Read whatever the transport has, without blocking."""

    @property
    def pending(self) -> bool:
        """Whether :meth:`recv` has input already read off the transport."""
        return bool(self._queue)

    def service(self) -> None:
        """Housekeeping that is due (a stream link reconnects here); never blocks."""
        return None

    def next_service_s(self) -> float:
        """``time.monotonic()`` at which :meth:`service` next has work (inf: none)."""
        return math.inf

    def recv(self, max_messages: int | None = None) -> list[Message]:
        """Every message available now (at most ``max_messages``); never blocks."""
        if not self.closed:
            self._pump()
        out: list[Message] = []
        while self._queue and (max_messages is None or len(out) < max_messages):
            out.append(self._queue.popleft())
        return out

    def recv_msg(self) -> Message | None:
        """One message if available, else None."""
        got = self.recv(1)
        return got[0] if got else None

    # -- sending
    def pack(self, msg: Message) -> bytes:
        """Serialise with this link's system/component id and sequence number (signed
        when :meth:`setup_signing` was called)."""
        mav = self._packer
        if self._signer is not None:
            mav.signing.timestamp = self._signer.next_timestamp()
            buf = bytes(msg.pack(mav))
        else:  # the same bytes as pymavlink's, several times faster (encode.py)
            buf = encode.frame(msg, mav.seq, mav.srcSystem, mav.srcComponent) or bytes(
                msg.pack(mav)
            )
        mav.seq = (mav.seq + 1) % 256
        return buf

    def send(self, msg: Message) -> None:
        """Pack and send; routing by ``target_system`` on ``udpin``. Never raises on loss."""
        if self.closed:
            raise LinkError(f"{self.url}: link is closed")
        buf = self.pack(msg)
        self._log(buf, sent=True)
        self._transmit(buf, _target_of(msg))

    def send_batch(self, msgs: list[Message]) -> None:
        """Send several messages as few datagrams as possible.

        Several MAVLink frames in one datagram are valid (pymavlink, MAVProxy and
        ArduPilot parse a datagram as a byte stream). Frames for the same
        destination are concatenated in order, up to :data:`MAX_DATAGRAM_BYTES`
        per datagram; each frame is still its own tlog record.
        """
        if self.closed:
            raise LinkError(f"{self.url}: link is closed")
        groups: dict[int, bytearray] = {}
        for msg in msgs:
            buf = self.pack(msg)
            self._log(buf, sent=True)
            target = self._route_key(_target_of(msg))
            cur = groups.get(target)
            if cur is not None and len(cur) + len(buf) > MAX_DATAGRAM_BYTES:
                self._transmit(bytes(cur), target)
                cur = None
            if cur is None:
                groups[target] = bytearray(buf)
            else:
                cur.extend(buf)
        for target, data in groups.items():
            if data:
                self._transmit(bytes(data), target)

    def _route_key(self, target_system: int) -> int:
        """Messages with equal keys go to the same destinations (0 = broadcast)."""
        return 0

    def cork(self) -> None:
        """Hold what is sent from now on until :meth:`uncork` (like ``TCP_CORK``).

        Frames are packed and logged as they are sent, but their datagrams are
        concatenated per destination, up to :data:`MAX_DATAGRAM_BYTES` each, and
        go out together: a burst costs the receiver one wake-up, not one per
        message. The order of frames on the wire is unchanged.
        """
        if self._corked is None:
            self._corked = {}

    def uncork(self) -> None:
        """Send what :meth:`cork` held; a no-op when not corked."""
        held, self._corked = self._corked, None
        for target, data in (held or {}).items():
            if data:
                self._transmit(bytes(data), target)

    def _transmit(self, data: bytes, target_system: int) -> None:
        held = self._corked
        if held is not None:
            cur = held.get(target_system)
            if cur is None:
                held[target_system] = bytearray(data)
                return
            if len(cur) + len(data) <= MAX_DATAGRAM_BYTES:
                cur.extend(data)
                return
            held[target_system] = bytearray(data)
            data = bytes(cur)  # the full one goes now, the new one waits
        if self.tx_interceptor is not None:
            self.tx_interceptor(data, target_system)
        else:
            self.send_bytes(data, target_system)

    @abc.abstractmethod
    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        """Send raw bytes to ``target_system``'s route (0: every peer)."""

    def _count_tx(self, data: bytes) -> None:
        self.stats.tx_datagrams += 1
        self.stats.tx_packets += count_frames(data)
        self.stats.tx_bytes += len(data)

    @abc.abstractmethod
    def fileno(self) -> int:
        """A descriptor that becomes readable when input may be waiting (for select)."""

    def close(self) -> None:
        if not self.closed and self._signing_state is not None:  # the exit write
            self._signing_state.release(
                link_name(self.source_system, self.source_component, self.url))
        self.closed = True

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpLink(Link):
    """``udpin`` (listen, many peers) or ``udpout`` (one remote address)."""

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        listen: bool,
        source_system: int,
        source_component: int,
    ) -> None:
        super().__init__(url, source_system, source_component)
        self.listen = listen
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if listen:
            self._sock.bind((host, port))
            self._remote: tuple[str, int] | None = None
        else:
            self._sock.bind(("0.0.0.0" if host not in ("127.0.0.1", "localhost") else host, 0))
            self._remote = (host, port)
        self._sock.setblocking(False)

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def _recvfrom(self) -> tuple[bytes, Any]:
        """One datagram and its sender (raises as ``socket.recvfrom`` does)."""
        return self._sock.recvfrom(65535)

    def _pump(self) -> None:
        self.drained = False
        for _ in range(_RECV_BATCH):
            try:
                data, addr = self._recvfrom()
            except (BlockingIOError, InterruptedError):
                self.drained = True
                return
            except ConnectionRefusedError:  # ICMP from an earlier send; keep going
                continue
            except OSError:
                self.drained = True
                return
            self._receive(data, addr)

    def _route_key(self, target_system: int) -> int:
        if self._remote is not None:
            return 0
        return target_system if target_system and target_system in self.peers else 0

    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        addr = self.peers.get(target_system) if target_system and self._remote is None else None
        if addr is not None:  # to one known peer: the ground station's set-points
            try:
                self._sock.sendto(data, addr)
                self._count_tx(data)
            except OSError:
                self.stats.tx_dropped += 1
            return
        if self._remote is not None:
            dests = [self._remote]
        else:
            dests = list(dict.fromkeys(self.peers.values()))
        if not dests:
            self.stats.tx_dropped += 1
            return
        for addr in dests:
            try:
                self._sock.sendto(data, addr)
                self._count_tx(data)
            except OSError:
                self.stats.tx_dropped += 1

    def fileno(self) -> int:
        return self._sock.fileno()

    def close(self) -> None:
        if not self.closed:
            self._sock.close()
        super().close()


# ----------------------------------------------------------------------------- streams

BACKOFF_FIRST_S = 0.5  # first retry after a refusal or a lost connection
BACKOFF_MAX_S = 2.0  # retries back off to this period and stay there
_STABLE_S = 2.0  # a connection that lived this long resets the backoff


def print_event(line: str) -> None:
    """The default :attr:`Link.on_event`: the line on stderr, so every command shows it."""
    print(line, file=sys.stderr, flush=True)


class _Conn:
    """One open descriptor of a stream hub (a TCP socket or a serial device)."""

    __slots__ = ("cid", "fd", "obj", "out", "label", "opened_s", "watch_out")

    def __init__(self, cid: int, fd: int, obj: Any, label: str) -> None:
        self.cid = cid
        self.fd = fd
        self.obj = obj  # the socket object, or None for a raw descriptor
        self.out = bytearray()
        self.label = label
        self.opened_s = time.monotonic()
        self.watch_out = False


class StreamHub(abc.ABC):
    """The operating-system side of a stream link: descriptors, reconnection, events.

    A hub is shared by every :class:`StreamLink` this process opened on the
    same endpoint (a serial device, a listening TCP port): each link (a *view*)
    has its own MAVLink identity, parsers and queue and gets every byte the hub
    reads, as endpoints of a ``mem`` bus get every packet. Each view has its own
    epoll descriptor (:meth:`StreamLink.fileno`), stable for the view's life,
    in which the hub registers whatever descriptors it has open now, so a
    caller's ``select`` keeps working across reconnections.

    Parameters
    ----------
    url : str
        The link URL, the first word of every event line.
    max_out_bytes : int
        Largest send backlog per connection; beyond it a send is dropped and
        counted in ``tx_dropped``.
    """

    key: tuple[Any, ...] | None = None  # set when registered for sharing

    def __init__(self, url: str, max_out_bytes: int) -> None:
        self.url = url
        self.max_out_bytes = max_out_bytes
        self.views: list[StreamLink] = []
        self.conns: dict[int, _Conn] = {}
        self._watched: dict[int, int] = {}
        self._next_cid = 1
        self.closed = False

    # -- views
    def attach(self, view: StreamLink) -> None:
        self.views.append(view)
        view.stats.connects += len(self.conns)  # a device opened (or clients accepted) already
        for fd, mask in self._watched.items():
            view._epoll.register(fd, mask)

    def detach(self, view: StreamLink) -> None:
        if view in self.views:
            self.views.remove(view)
        if not self.views:
            self.shutdown()

    def shutdown(self) -> None:
        """Close every descriptor (the last view closed)."""
        if self.closed:
            return
        self.closed = True
        for c in list(self.conns.values()):
            self._drop_conn(c, None)
        self._close_extra()
        if self.key is not None and _HUBS.get(self.key) is self:
            del _HUBS[self.key]

    def _close_extra(self) -> None:
        """Close descriptors other than connections (a listening socket)."""
        return None

    # -- epoll registrations, mirrored into every view
    def _watch(self, fd: int, mask: int) -> None:
        old = self._watched.get(fd)
        if old == mask:
            return
        self._watched[fd] = mask
        for v in self.views:
            if old is None:
                v._epoll.register(fd, mask)
            else:
                v._epoll.modify(fd, mask)

    def _unwatch(self, fd: int) -> None:
        if self._watched.pop(fd, None) is None:
            return
        for v in self.views:
            with contextlib.suppress(OSError):  # already gone with its descriptor
                v._epoll.unregister(fd)

    # -- events
    def emit(self, line: str) -> None:
        """Report one state change: recorded on every view, each distinct hook called once."""
        hooks: dict[Callable[[str], None], None] = {}
        for v in self.views:
            v.events.append(line)
            del v.events[:-_MAX_EVENTS]
            if v.on_event is not None:
                hooks[v.on_event] = None
        for hook in hooks:
            hook(line)

    # -- connections
    def _add_conn(self, fd: int, obj: Any, label: str) -> _Conn:
        c = _Conn(self._next_cid, fd, obj, label)
        self._next_cid += 1
        self.conns[c.cid] = c
        self._watch(fd, select.EPOLLIN)
        for v in self.views:
            v.stats.connects += 1
        return c

    def _drop_conn(self, c: _Conn, reason: str | None) -> None:
        """Close one connection; views count a frame cut short by it as truncated."""
        self.conns.pop(c.cid, None)
        self._unwatch(c.fd)
        try:
            if c.obj is not None:
                c.obj.close()
            else:
                os.close(c.fd)
        except OSError:
            pass
        for v in self.views:
            v._inbox.append((c.cid, None))
            if reason is not None:
                v.stats.disconnects += 1
        if reason is not None:
            self.lost(c, reason)

    @abc.abstractmethod
    def lost(self, c: _Conn, reason: str) -> None:
        """A connection ended (``reason`` in words): report it, plan the retry."""

    def service(self) -> None:
        """Connect, accept or reopen when due (never blocks)."""
        return None

    def next_service_s(self) -> float:
        """Monotonic time of the next :meth:`service` that has something to do."""
        return math.inf

    # -- data
    def pump(self) -> None:
        """Read every connection once and hand the bytes to every view."""
        self.service()
        for c in list(self.conns.values()):
            if c.out:
                self._flush(c)
            if c.cid not in self.conns:
                continue
            for _ in range(_RECV_BATCH):
                try:
                    data = os.read(c.fd, 65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:
                    self._drop_conn(c, _why(exc))
                    break
                if not data:
                    reason = self.end_of_input(c)
                    if reason is not None:
                        self._drop_conn(c, reason)
                    break
                for v in self.views:
                    if len(v._inbox) < _MAX_INBOX:
                        v._inbox.append((c.cid, data))
                    else:  # a view nobody reads (shared device): bounded, counted
                        v.stats.junk_bytes += len(data)

    def end_of_input(self, c: _Conn) -> str | None:
        """Why a read of ``c`` returned nothing (None: it did not end, just no data)."""
        return "peer closed the connection"  # a socket's end of file

    def write(self, data: bytes, cid: int | None, stats: LinkStats) -> None:
        """Queue ``data`` for connection ``cid`` (None or unknown: every connection)."""
        c = self.conns.get(cid) if cid is not None else None
        dests = [c] if c is not None else list(self.conns.values())
        if not dests:
            stats.tx_dropped += 1
            return
        for c in dests:
            if len(c.out) + len(data) > self.max_out_bytes:
                stats.tx_dropped += 1  # peer (or radio) not keeping up: drop, don't grow
                continue
            c.out += data
            stats.tx_datagrams += 1
            stats.tx_packets += count_frames(data)
            stats.tx_bytes += len(data)
            self._flush(c)

    def _flush(self, c: _Conn) -> None:
        while c.out:
            try:
                n = os.write(c.fd, c.out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                c.out.clear()
                self._drop_conn(c, _why(exc))
                return
            del c.out[:n]
        want_out = bool(c.out)
        if want_out != c.watch_out:  # wake the caller when the backlog can move
            c.watch_out = want_out
            self._watch(c.fd, select.EPOLLIN | (select.EPOLLOUT if want_out else 0))


_MAX_EVENTS = 100
_MAX_INBOX = 4096  # chunks read for a view of a shared hub and not yet parsed by it
_HUBS: dict[tuple[Any, ...], StreamHub] = {}


def _why(exc: BaseException) -> str:
    """An OS error in a few words (``connection refused``)."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return os.strerror(exc.errno).lower()
    return str(exc) or type(exc).__name__


class StreamLink(Link):
    """A link over a byte stream (TCP, serial): one view of a :class:`StreamHub`.

    Frames may span reads; each connection has its own parser, and a frame cut
    short when its connection ends is counted as truncated and dropped. While
    nothing is connected :meth:`recv` returns ``[]`` and :meth:`send` counts
    ``tx_dropped``; the hub reconnects by itself (driven by :meth:`recv`,
    :meth:`send` and :func:`wait_readable`).
    """

    datagram = False

    def __init__(
        self, url: str, hub: StreamHub, source_system: int, source_component: int
    ) -> None:
        super().__init__(url, source_system, source_component)
        self._hub = hub
        self._epoll = select.epoll()
        self._inbox: collections.deque[tuple[int, bytes | None]] = collections.deque()
        self._parsers: dict[int, FrameParser] = {}
        hub.attach(self)

    @property
    def connected(self) -> bool:
        """Whether a peer (a device, a client) is connected now."""
        return bool(self._hub.conns)

    @property
    def pending(self) -> bool:
        return bool(self._queue or self._inbox)

    def service(self) -> None:
        if not self.closed:
            self._hub.service()

    def next_service_s(self) -> float:
        return self._hub.next_service_s()

    def _pump(self) -> None:
        self._hub.pump()
        inbox = self._inbox
        while inbox:
            cid, data = inbox.popleft()
            p = self._parsers.get(cid)
            if data is None:  # that connection ended: a partial frame in it is lost
                if p is not None:
                    del self._parsers[cid]
                    if p._pending:
                        self.stats.truncated += 1
                continue
            if p is None:
                p = self._parsers[cid] = FrameParser(self.stats)
                p.verifier = self._parser.verifier
            self._receive(data, cid)

    def _ingest(self, data: bytes, addr: Any) -> None:
        p = self._parsers.get(addr)
        if p is None:  # deliver() from an interceptor after its connection ended
            p = self._parsers[addr] = FrameParser(self.stats)
            p.verifier = self._parser.verifier
        self._accept(p.feed(data, False), addr)

    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        self._hub.service()
        cid = self.peers.get(target_system) if target_system else None
        self._hub.write(data, cid, self.stats)

    def fileno(self) -> int:
        return self._epoll.fileno()

    def close(self) -> None:
        if not self.closed:
            self._hub.detach(self)
            self._epoll.close()
        super().close()


class _TcpClientHub(StreamHub):
    """``tcp:`` client: connects without blocking, reconnects with backoff."""

    def __init__(self, url: str, host: str, port: int, timeout_s: float) -> None:
        super().__init__(url, 1 << 22)
        self.addr = (host, port)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None  # connecting or connected
        self._connecting_since_s = 0.0
        self._retry_at_s = 0.0
        self._backoff_s = BACKOFF_FIRST_S
        self._state = "new"  # new, waiting, connected, lost

    @property
    def local_address(self) -> tuple[str, int] | None:
        if self._sock is None or not self.conns:
            return None
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def next_service_s(self) -> float:
        if self.closed or self.conns:
            return math.inf
        if self._sock is not None:
            return self._connecting_since_s + self.timeout_s
        return self._retry_at_s

    def service(self) -> None:
        if self.closed or self.conns:
            return
        now = time.monotonic()
        if self._sock is None:
            if now >= self._retry_at_s:
                self._start(now)
            return
        err = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            self._failed(os.strerror(err).lower())
            return
        try:
            self._sock.getpeername()
        except OSError:
            if now - self._connecting_since_s > self.timeout_s:
                self._failed("timed out")
            return
        self._connected()

    def _start(self, now: float) -> None:
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        except OSError as exc:
            self._failed(_why(exc))
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._connecting_since_s = now
        try:
            err = sock.connect_ex(self.addr)
        except OSError as exc:  # a name that does not resolve (yet): retry like a refusal
            self._failed(f"cannot resolve {self.addr[0]}" if isinstance(exc, socket.gaierror)
                         else _why(exc))  # fmt: skip
            return
        if err == 0:
            self._connected()
        elif err in (errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
            self._watch(sock.fileno(), select.EPOLLIN | select.EPOLLOUT)  # wakes on the outcome
        else:
            self._failed(os.strerror(err).lower())

    def _failed(self, reason: str) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            self._unwatch(sock.fileno())
            sock.close()
        self._retry_at_s = time.monotonic() + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2, BACKOFF_MAX_S)
        if self._state == "new":  # after a loss, "reconnecting" already said it
            self._state = "waiting"
            self.emit(f"{self.url}: waiting for the peer ({reason}); retrying")

    def _connected(self) -> None:
        sock = self._sock
        assert sock is not None
        self._unwatch(sock.fileno())
        self._add_conn(sock.fileno(), sock, f"{self.addr[0]}:{self.addr[1]}")
        self._state = "connected"
        self.emit(f"{self.url}: connected")

    def lost(self, c: _Conn, reason: str) -> None:
        self._sock = None
        now = time.monotonic()
        if now - c.opened_s >= _STABLE_S:
            self._backoff_s = BACKOFF_FIRST_S
        self._retry_at_s = now + self._backoff_s
        self._backoff_s = min(self._backoff_s * 2, BACKOFF_MAX_S)
        self._state = "lost"
        self.emit(f"{self.url}: {reason}; reconnecting")

    def shutdown(self) -> None:
        super().shutdown()
        if self._sock is not None:  # still connecting
            self._unwatch(self._sock.fileno())
            self._sock.close()
            self._sock = None


class _TcpServerHub(StreamHub):
    """``tcpin:`` listener: any number of clients at once, each its own connection."""

    def __init__(self, url: str, host: str, port: int) -> None:
        super().__init__(url, 1 << 22)
        self._lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._lsock.bind((host, port))  # an address in use raises (the CLI explains)
            self._lsock.listen(8)
        except OSError:
            self._lsock.close()
            raise
        self._lsock.setblocking(False)
        self._watch(self._lsock.fileno(), select.EPOLLIN)

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._lsock.getsockname()[:2]
        return str(host), int(port)

    def service(self) -> None:
        if self.closed:
            return
        for _ in range(16):
            try:
                sock, addr = self._lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. too many open files: try again later
                log.warning("%s: accept failed: %s", self.url, exc)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            label = f"{addr[0]}:{addr[1]}"
            self._add_conn(sock.fileno(), sock, label)
            self.emit(f"{self.url}: client {label} connected")

    def lost(self, c: _Conn, reason: str) -> None:
        self.emit(f"{self.url}: client {c.label} disconnected ({reason})")

    def _close_extra(self) -> None:
        self._unwatch(self._lsock.fileno())
        self._lsock.close()


def shared_hub(key: tuple[Any, ...] | None, make: Callable[[], StreamHub]) -> StreamHub:
    """The hub already open on ``key`` in this process, else a new one (shared from now)."""
    if key is not None:
        hub = _HUBS.get(key)
        if hub is not None and not hub.closed:
            return hub
    hub = make()
    if key is not None:
        hub.key = key
        _HUBS[key] = hub
    return hub


class TcpLink(StreamLink):
    """``tcp:HOST:PORT`` client: waits for its peer and reconnects (module docstring)."""

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        source_system: int,
        source_component: int,
        timeout_s: float = 5.0,
    ) -> None:
        super().__init__(
            url, _TcpClientHub(url, host, port, timeout_s), source_system, source_component
        )

    @property
    def local_address(self) -> tuple[str, int] | None:
        hub = self._hub
        assert isinstance(hub, _TcpClientHub)
        return hub.local_address


class TcpServerLink(StreamLink):
    """``tcpin:HOST:PORT``: listens; every client that connects is a route (module docstring)."""

    def __init__(
        self, url: str, host: str, port: int, source_system: int, source_component: int
    ) -> None:
        key = ("tcpin", host, port) if port else None
        hub = shared_hub(key, lambda: _TcpServerHub(url, host, port))
        super().__init__(url, hub, source_system, source_component)

    @property
    def local_address(self) -> tuple[str, int]:
        hub = self._hub
        assert isinstance(hub, _TcpServerHub)
        return hub.local_address


class _MemBus:
    """Registry of named in-memory buses (the python-can virtual-bus pattern)."""

    buses: dict[str, list[MemLink]] = {}


class MemLink(Link):
    """``mem:NAME``: an endpoint on an in-process bus."""

    def __init__(self, url: str, name: str, source_system: int, source_component: int) -> None:
        super().__init__(url, source_system, source_component)
        self.name = name
        self._rx, self._wx = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._rx.setblocking(False)
        self._wx.setblocking(False)
        _MemBus.buses.setdefault(name, []).append(self)

    def _pump(self) -> None:
        for _ in range(_RECV_BATCH):
            try:
                data = self._rx.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            self._receive(data, self.name)

    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        others = [e for e in _MemBus.buses.get(self.name, []) if e is not self]
        if not others:
            self.stats.tx_dropped += 1
            return
        for e in others:
            try:
                e._wx.send(data)
                self._count_tx(data)
            except OSError:
                self.stats.tx_dropped += 1

    def fileno(self) -> int:
        return self._rx.fileno()

    def close(self) -> None:
        if not self.closed:
            members = _MemBus.buses.get(self.name, [])
            if self in members:
                members.remove(self)
            if not members:
                _MemBus.buses.pop(self.name, None)
            self._rx.close()
            self._wx.close()
        super().close()


class TlogLink(Link):
    """``tlog:PATH`` reader.

    Messages carry ``_timestamp`` [s], ``_tlog_usec`` and ``_tlog_sent``.
    """

    datagram = True

    def __init__(self, url: str, path: str) -> None:
        super().__init__(url, 255, 0)
        try:
            self._f: BinaryIO = open(path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LinkError(f"{url}: {exc}") from exc
        self.eof = False

    def _read_record(self) -> bool:
        head = self._f.read(8)
        if len(head) < 8:
            if head:
                self.stats.truncated += 1
            self.eof = True
            return False
        (stamp,) = struct.unpack(">Q", head)
        first = self._f.read(3)
        if len(first) < 3:
            self.stats.truncated += 1
            self.eof = True
            return False
        if first[0] == _MAGIC_V2:
            total = 10 + first[1] + 2 + (13 if first[2] & 1 else 0)
        elif first[0] == _MAGIC_V1:
            total = 6 + first[1] + 2
        else:
            # Not a packet start: resynchronise byte by byte is impossible without the
            # record length, so count it and stop (a tlog is written by us or MAVProxy).
            self.stats.junk_bytes += 3
            self.eof = True
            return False
        rest = self._f.read(total - 3)
        data = first + rest
        before = len(self._queue)
        self._ingest(data, "tlog")
        for m in list(self._queue)[before:]:
            m._tlog_usec = stamp & ~3
            m._tlog_sent = (stamp & 3) == TlogWriter.SENT
            m._timestamp = (stamp & ~3) / 1e6
        return True

    def _pump(self) -> None:
        if self.eof:
            return
        for _ in range(_RECV_BATCH):
            if not self._read_record():
                return
            if self._queue:
                return

    def recv(self, max_messages: int | None = None) -> list[Message]:
        """The next logged message(s) in file order; empty at end of file."""
        if not self._queue:
            self._pump()
        return super().recv(max_messages if max_messages is not None else 1)

    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        raise LinkError(f"{self.url}: a tlog link is read-only")

    def send(self, msg: Message) -> None:
        raise LinkError(f"{self.url}: a tlog link is read-only")

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        if not self.closed:
            self._f.close()
        super().close()


def _host_port(url: str, rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"{url}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError as exc:
        raise LinkError(f"{url}: bad port {port!r}") from exc
    if not 0 <= p <= 65535:
        raise LinkError(f"{url}: port {p} out of range 0-65535")
    return host, p


SCHEMES = ("udpin", "udpout", "tcp", "tcpin", "serial", "tlog", "mem")
"""The URL schemes of :func:`open_link` (``udp`` is an alias of ``udpin``)."""


def parse_url(url: str) -> tuple[str, str, int]:
    """Check a link URL as :func:`open_link` reads it, without opening anything.

    Returns
    -------
    scheme : str
        One of :data:`SCHEMES` (``udp`` given as ``udpin``).
    where : str
        The host (``udpin``, ``udpout``, ``tcp``, ``tcpin``), the device
        (``serial``), the file (``tlog``) or the bus name (``mem``).
    number : int
        The port, or the baud rate of a ``serial`` URL; 0 for ``tlog``/``mem``.

    Raises
    ------
    LinkError
        No scheme, an unknown scheme, a malformed HOST:PORT, a port out of
        range, a bad baud rate, an empty path or name.
    """
    scheme, sep, rest = url.partition(":")
    if not sep:
        raise LinkError(f"{url}: expected SCHEME:..., one of {' '.join(SCHEMES)}")
    if scheme == "udp":
        scheme = "udpin"
    if scheme in ("udpin", "udpout", "tcp", "tcpin"):
        host, port = _host_port(url, rest)
        return scheme, host, port
    if scheme == "serial":
        from muav_core.mavlink.serial_link import parse_serial_url

        device, baud = parse_serial_url(url, rest)
        return scheme, device, baud
    if scheme in ("tlog", "mem"):
        if not rest:
            raise LinkError(f"{url}: expected {'tlog:PATH' if scheme == 'tlog' else 'mem:NAME'}")
        return scheme, rest, 0
    raise LinkError(f"{url}: unknown scheme {scheme!r}, one of {' '.join(SCHEMES)}")


def open_link(
    url: str,
    source_system: int = 255,
    source_component: int = 190,
    timeout_s: float = 5.0,
) -> Link:
    """Open a link from a URL (module docstring lists the schemes).

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
        ``tcpin:HOST:PORT``, ``serial:DEVICE:BAUD``, ``tlog:PATH`` or
        ``mem:NAME``. ``udp:`` is an alias of ``udpin:`` (pymavlink's meaning).
    source_system, source_component : int
        Our MAVLink identity on this link (a ground station: 255, 190).
    timeout_s : float
        TCP connect timeout (one attempt; the link keeps retrying).

    Raises
    ------
    LinkError
        A malformed URL, an unknown scheme, a serial device that cannot be
        opened, a tlog that cannot be read.
    OSError
        A listening address in use (``udpin``, ``tcpin``).
    """
    scheme, where, number = parse_url(url)
    if scheme == "udpin":
        return UdpLink(url, where, number, True, source_system, source_component)
    if scheme == "udpout":
        return UdpLink(url, where, number, False, source_system, source_component)
    if scheme == "tcp":
        return TcpLink(url, where, number, source_system, source_component, timeout_s)
    if scheme == "tcpin":
        return TcpServerLink(url, where, number, source_system, source_component)
    if scheme == "serial":
        from muav_core.mavlink.serial_link import SerialLink

        return SerialLink(url, where, number, source_system, source_component)
    if scheme == "tlog":
        return TlogLink(url, where)
    return MemLink(url, where, source_system, source_component)


def share_replay_protection(links: list[Link]) -> None:
    """One table of signing streams for all the signing links of one process.

    ArduPilot keeps one table for all its links; with one per link, a signed
    frame captured on one link would be accepted once more on another. After
    this, the newest timestamp of each stream ``(link id, sysid, compid)`` is
    shared: a frame accepted on any of the links is a replay on all of them.
    Call it after :meth:`Link.setup_signing` on each.
    """
    verifiers = [v for lk in links if (v := lk._parser.verifier) is not None]
    if len(verifiers) < 2:
        return
    streams, heard = verifiers[0].streams, verifiers[0].heard_s
    for v in verifiers[1:]:
        for stream, ts in v.streams.items():
            streams[stream] = max(streams.get(stream, 0), ts)
        heard.update(v.heard_s)
        v.streams, v.heard_s = streams, heard


def wait_readable(links: list[Link], timeout_s: float) -> list[Link]:
    """Block up to ``timeout_s`` until some link has data (``select``); returns those.

    Links with input already read (:attr:`Link.pending`) count as readable at
    once. Each link's :meth:`Link.service` runs first and the wait ends by the
    time the next one is due, so a stream link waiting to reconnect retries on
    time even though its descriptor has nothing to report meanwhile.
    """
    if timeout_s < 0:
        timeout_s = 0.0
    live = [lk for lk in links if not lk.closed]
    if not live:
        if timeout_s:
            time.sleep(timeout_s)
        return []
    now = time.monotonic()
    due = math.inf
    early: list[Link] = []
    for lk in live:
        lk.service()
        if lk.pending:
            early.append(lk)
        due = min(due, lk.next_service_s())
    if early:
        timeout_s = 0.0
    elif due < math.inf:
        timeout_s = min(timeout_s, max(0.0, due - now))
    try:
        ready, _, _ = select.select(live, [], [], timeout_s)
    except OSError as exc:  # pragma: no cover - a link closed under us
        if exc.errno == errno.EBADF:
            return early
        raise
    return list(dict.fromkeys([*early, *ready]))


__all__ = [
    "FrameParser",
    "Link",
    "LinkError",
    "LinkStats",
    "MemLink",
    "StreamHub",
    "StreamLink",
    "TcpLink",
    "TcpServerLink",
    "TlogLink",
    "TlogWriter",
    "UdpLink",
    "open_link",
    "parse_url",
    "print_event",
    "read_tlog",
    "wait_readable",
]

