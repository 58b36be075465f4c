"""Stream links: TCP client and server over a shared hub (serial builds on the same hub).

Stream links (``tcp``, ``tcpin``, ``serial``) report each change of state
once, as one line passed to :attr:`Link.on_event` (default
:func:`~muav_core.mavlink.transport.print_event`: stderr) and kept in :attr:`Link.events`::

    tcp:127.0.0.1:5762: waiting for the peer (connection refused); retrying
    tcp:127.0.0.1:5762: connected
    tcp:127.0.0.1:5762: peer closed the connection; reconnecting
    tcpin:0.0.0.0:5770: client 127.0.0.1:40412 connected
    tcpin:0.0.0.0:5770: client 127.0.0.1:40412 disconnected (peer closed the connection)
    serial:/dev/ttyUSB0:57600: device lost (hang-up); reopening
    serial:/dev/ttyUSB0:57600: device reopened

and count them in :class:`LinkStats` (``connects``, ``disconnects``). Their
:meth:`Link.fileno` is an epoll descriptor that stays the same across
reconnections (the socket or device behind it changes);
:func:`~muav_core.mavlink.transport.wait_readable`
also drives their reconnection and bounds its wait by the next retry. The same
``tcpin`` port or serial device opened again in one process is shared: each
link gets every byte read, as on a ``mem`` bus (the emulated fleet opens one
link per aircraft on the same URL).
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
import time
from collections.abc import Callable
from typing import Any

from muav_core.mavlink.framing import RECV_BATCH, FrameParser, LinkStats, count_frames
from muav_core.mavlink.transport import Link

log = logging.getLogger(__name__)


BACKOFF_FIRST_S = 0.5  # first retry after a refusal or a lost connection
BACKOFF_MAX_S = 2.0  # retries back off to this period and stay there
_STABLE_S = 2.0  # a connection that lived this long resets the backoff


class Conn:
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
        self.conns: dict[int, Conn] = {}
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
    def _add_conn(self, fd: int, obj: Any, label: str) -> Conn:
        c = Conn(self._next_cid, fd, obj, label)
        self._next_cid += 1
        self.conns[c.cid] = c
        self._watch(fd, select.EPOLLIN)
        for v in self.views:
            v.stats.connects += 1
        return c

    def _drop_conn(self, c: Conn, reason: str | None) -> None:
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
    def lost(self, c: Conn, reason: str) -> None:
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
            for _ in range(RECV_BATCH):
                try:
                    data = os.read(c.fd, 65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:
                    self._drop_conn(c, why(exc))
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

    def end_of_input(self, c: Conn) -> str | None:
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

    def _flush(self, c: Conn) -> None:
        while c.out:
            try:
                n = os.write(c.fd, c.out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                c.out.clear()
                self._drop_conn(c, why(exc))
                return
            del c.out[:n]
        want_out = bool(c.out)
        if want_out != c.watch_out:  # wake the caller when the backlog can move
            c.watch_out = want_out
            self._watch(c.fd, select.EPOLLIN | (select.EPOLLOUT if want_out else 0))


_MAX_EVENTS = 100
_MAX_INBOX = 4096  # chunks read for a view of a shared hub and not yet parsed by it
_HUBS: dict[tuple[Any, ...], StreamHub] = {}


def why(exc: BaseException) -> str:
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
            self._failed(why(exc))
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self._connecting_since_s = now
        try:
            err = sock.connect_ex(self.addr)
        except OSError as exc:  # a name that does not resolve (yet): retry like a refusal
            self._failed(f"cannot resolve {self.addr[0]}" if isinstance(exc, socket.gaierror)
                         else why(exc))  # fmt: skip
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

    def lost(self, c: Conn, reason: str) -> None:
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

    def lost(self, c: Conn, reason: str) -> None:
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


__all__ = [
    "BACKOFF_FIRST_S",
    "BACKOFF_MAX_S",
    "Conn",
    "StreamHub",
    "StreamLink",
    "TcpLink",
    "TcpServerLink",
    "shared_hub",
    "why",
]
