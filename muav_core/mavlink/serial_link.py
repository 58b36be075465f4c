"""``serial:DEVICE:BAUD``: MAVLink over a serial port (a telemetry radio), termios only.

The device is opened non-blocking and set to raw 8N1 at ``BAUD`` with
``termios`` from the standard library (no pyserial at run time): no parity,
one stop bit, no flow control (RTS/CTS off, XON/XOFF off), no line
discipline (no echo, no CR/LF translation), reads return whatever arrived.
It is a stream link (:class:`~muav_core.mavlink.stream_link.StreamLink`), like TCP.

A device that cannot be opened when the link is opened raises
:class:`~muav_core.mavlink.framing.LinkError` at once (bad path, not a
terminal, a baud rate the system has no constant for). A device that
disappears later (a USB radio unplugged, read error or hang-up) is closed and
reopened by path with backoff (0.5 s up to 2 s), with one event line each way:
``serial:/dev/ttyUSB0:57600: device lost (input/output error); reopening`` and
``serial:/dev/ttyUSB0:57600: device reopened``. Open a stable name (a
``/dev/serial/by-id/...`` symlink) so that a replug that renumbers the device
is found again.

Opening the same device twice in one process (the emulated fleet opens one
link per aircraft) shares the device: each link gets every byte read, as
endpoints of a ``mem`` bus do, and routing by ``target_system`` is the
receiver's business, as on a shared radio channel.
"""

from __future__ import annotations

import math
import os
import select
import termios
import time

from muav_core.mavlink.framing import LinkError
from muav_core.mavlink.stream_link import (
    BACKOFF_FIRST_S,
    BACKOFF_MAX_S,
    Conn,
    StreamHub,
    StreamLink,
    shared_hub,
    why,
)

_BITS_PER_BYTE = 10  # 8N1: start bit, 8 data bits, stop bit


def parse_serial_url(url: str, rest: str) -> tuple[str, int]:
    """``DEVICE:BAUD`` -> (device, baud); raises :class:`LinkError` on a malformed URL."""
    device, sep, baud_text = rest.rpartition(":")
    if not sep or not device:
        raise LinkError(f"{url}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyUSB0:57600")
    if not baud_text.isascii() or not baud_text.isdigit():
        raise LinkError(f"{url}: bad baud rate {baud_text!r}")
    baud = int(baud_text)
    if not hasattr(termios, f"B{baud}"):
        raise LinkError(f"{url}: unsupported baud rate {baud} (e.g. 57600, 115200)")
    return device, baud


def line_bytes_per_s(baud: int) -> float:
    """The most bytes a second an 8N1 line at ``baud`` carries (57600 -> 5760)."""
    return baud / _BITS_PER_BYTE


def open_raw(device: str, baud: int) -> int:
    """Open ``device`` non-blocking, raw 8N1 at ``baud``; returns the descriptor.

    Raises OSError or ``termios.error`` (the caller words it).
    """
    fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        if not os.isatty(fd):
            raise OSError(f"{device} is not a serial device (not a terminal)")
        iflag, oflag, cflag, lflag, _ispeed, _ospeed, cc = termios.tcgetattr(fd)
        iflag &= ~(
            termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP
            | termios.INLCR | termios.IGNCR | termios.ICRNL | termios.IXON
            | termios.IXOFF | termios.IXANY | termios.INPCK
        )  # fmt: skip
        oflag &= ~termios.OPOST
        lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
        cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | termios.CRTSCTS)
        cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
        cc[termios.VMIN] = 1  # with O_NONBLOCK: EAGAIN when empty, whatever arrived otherwise
        cc[termios.VTIME] = 0
        speed = getattr(termios, f"B{baud}")
        termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, speed, speed, cc])
        termios.tcflush(fd, termios.TCIFLUSH)  # bytes queued before we took the port are stale
    except BaseException:
        os.close(fd)
        raise
    return fd


class _SerialHub(StreamHub):
    """One serial device: opened at once, reopened when it disappears."""

    def end_of_input(self, c: Conn) -> str | None:
        # A terminal's read can return nothing without a hang-up: ask poll which it was.
        p = select.poll()
        p.register(c.fd, select.POLLIN)
        hung = any(ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL) for _, ev in p.poll(0))
        return "hang-up" if hung else None

    def __init__(self, url: str, device: str, baud: int) -> None:
        # About a second of line time may wait in our buffer; beyond that a radio that
        # cannot keep up is behind for good: drop (counted) rather than add latency.
        super().__init__(url, max(1024, int(line_bytes_per_s(baud))))
        self.device = device
        self.baud = baud
        self._retry_at_s = 0.0
        self._backoff_s = BACKOFF_FIRST_S
        try:
            fd = open_raw(device, baud)
        except (OSError, termios.error) as exc:
            raise LinkError(f"{url}: cannot open {device}: {_words(exc)}") from exc
        self._add_conn(fd, None, device)

    def next_service_s(self) -> float:
        return self._retry_at_s if not self.conns and not self.closed else math.inf

    def service(self) -> None:
        if self.closed or self.conns or time.monotonic() < self._retry_at_s:
            return
        try:
            fd = open_raw(self.device, self.baud)
        except (OSError, termios.error):
            self._retry_at_s = time.monotonic() + self._backoff_s
            self._backoff_s = min(self._backoff_s * 2, BACKOFF_MAX_S)
            return
        self._backoff_s = BACKOFF_FIRST_S
        self._add_conn(fd, None, self.device)
        self.emit(f"{self.url}: device reopened")

    def lost(self, c: Conn, reason: str) -> None:
        self._retry_at_s = time.monotonic() + BACKOFF_FIRST_S
        self._backoff_s = min(2 * BACKOFF_FIRST_S, BACKOFF_MAX_S)
        self.emit(f"{self.url}: device lost ({reason}); reopening")


def _words(exc: BaseException) -> str:
    if isinstance(exc, termios.error):
        return str(exc.args[-1]).lower() if exc.args else "termios error"
    if isinstance(exc, OSError) and exc.errno is not None:
        return why(exc)
    return str(exc)


class SerialLink(StreamLink):
    """``serial:DEVICE:BAUD`` (module docstring).

    Parameters
    ----------
    url : str
        The URL (for messages).
    device : str
        Path of the serial device (``/dev/ttyUSB0``, a pty, a by-id symlink).
    baud : int
        Line rate in bit/s (a rate ``termios`` has a constant for).
    source_system, source_component : int
        Our MAVLink identity on this link.
    """

    def __init__(
        self, url: str, device: str, baud: int, source_system: int, source_component: int
    ) -> None:
        key = ("serial", device)
        hub = shared_hub(key, lambda: _SerialHub(url, device, baud))
        assert isinstance(hub, _SerialHub)
        if hub.baud != baud:
            raise LinkError(f"{url}: {device} is already open at {hub.baud} baud")
        super().__init__(url, hub, source_system, source_component)
        self.device = device
        self.baud = baud


__all__ = ["SerialLink", "line_bytes_per_s", "open_raw", "parse_serial_url"]
