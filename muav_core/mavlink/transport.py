"""The :class:`Link` base of every transport (packing, parsing, signing, peers, corking,
logging) and the UDP link; waiting on several links at once.

Links are opened from a URL by :func:`muav_core.mavlink.links.open_link`.
"""

from __future__ import annotations

import abc
import collections
import errno
import math
import select
import socket
import sys
import time
from collections.abc import Callable
from typing import Any

from muav_core.mavlink import dialect, encode
from muav_core.mavlink.framing import (
    MAX_DATAGRAM_BYTES,
    RECV_BATCH,
    FrameParser,
    LinkError,
    LinkStats,
    Message,
    TlogWriter,
    count_frames,
)
from muav_core.mavlink.signing import MSG_ID_HEARTBEAT, MSG_ID_RADIO_STATUS, Signer, Verifier
from muav_core.mavlink.signing_state import SigningState, link_name

_HAS_TARGET: dict[type, bool] = {}


def _target_of(msg: Message) -> int:
    """``target_system`` of a message (0 = broadcast, or a message without one)."""
    cls = type(msg)
    has = _HAS_TARGET.get(cls)
    if has is None:  # per message class, once
        has = _HAS_TARGET[cls] = "target_system" in msg.get_fieldnames()
    return int(getattr(msg, "target_system", 0)) if has else 0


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
        for _ in range(RECV_BATCH):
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


def print_event(line: str) -> None:
    """The default :attr:`Link.on_event`: the line on stderr, so every command shows it."""
    print(line, file=sys.stderr, flush=True)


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
    "Link",
    "UdpLink",
    "print_event",
    "share_replay_protection",
    "wait_readable",
]
