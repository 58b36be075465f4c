"""Links that need no network: the in-memory ``mem`` bus and the ``tlog`` reader.

Opened by :func:`muav_core.mavlink.links.open_link` (``mem:NAME``, ``tlog:PATH``).
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from muav_core.mavlink.framing import MAGIC_V1, MAGIC_V2, RECV_BATCH, LinkError, Message, TlogWriter
from muav_core.mavlink.transport import Link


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
        for _ in range(RECV_BATCH):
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
        if first[0] == MAGIC_V2:
            total = 10 + first[1] + 2 + (13 if first[2] & 1 else 0)
        elif first[0] == MAGIC_V1:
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
        for _ in range(RECV_BATCH):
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


__all__ = [
    "MemLink",
    "TlogLink",
    "read_tlog",
]
