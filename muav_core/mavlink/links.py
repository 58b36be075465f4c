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

Each kind lives in its own module: the framing, the parser's counters and the tlog
writer in :mod:`muav_core.mavlink.framing`; the :class:`~muav_core.mavlink.transport.Link`
base and UDP in :mod:`muav_core.mavlink.transport`; TCP and the stream hubs in
:mod:`muav_core.mavlink.stream_link`; ``mem`` and ``tlog`` in
:mod:`muav_core.mavlink.local_links`; ``serial`` in :mod:`muav_core.mavlink.serial_link`.
This module is the factory alone.
"""

from __future__ import annotations

from muav_core.mavlink.framing import LinkError
from muav_core.mavlink.local_links import MemLink, TlogLink
from muav_core.mavlink.selective_udp import SelectiveUdpLink
from muav_core.mavlink.stream_link import TcpLink, TcpServerLink
from muav_core.mavlink.transport import Link, UdpLink


def host_port(url: str, rest: str) -> tuple[str, int]:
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
        host, port = host_port(url, rest)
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
    hold_frames: bool = False,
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
    hold_frames : bool
        For a ground station's ``udpin``: a
        :class:`~muav_core.mavlink.selective_udp.SelectiveUdpLink`, which passes the
        telemetry a station never reads on undecoded and, once its ``held`` is set, holds
        known systems' other frames undecoded until released. Other schemes ignore it.

    Raises
    ------
    LinkError
        A malformed URL, an unknown scheme, a serial device that cannot be
        opened, a tlog that cannot be read.
    OSError
        A listening address in use (``udpin``, ``tcpin``).
    """
    scheme, where, number = parse_url(url)
    if scheme == "udpin" and hold_frames:
        return SelectiveUdpLink(where, number, source_system, source_component)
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


__all__ = [
    "SCHEMES",
    "host_port",
    "open_link",
    "parse_url",
]
