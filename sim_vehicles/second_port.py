"""An aircraft link with a second peer: SITL's SERIAL1, where a radar payload listens.

``muav vehicles --payload udpout:HOST:PORT`` gives every emulated aircraft this
link, so ``muav radar`` hears each autopilot as it hears a SITL instance on its
second serial port.
"""

from __future__ import annotations

from collections.abc import Callable

from muav_core.mavlink.transport import Link, UdpLink


class SecondPortUdpLink(UdpLink):
    """An aircraft's ``udpout`` link that also talks to a second peer (its SERIAL1).

    SITL gives each aircraft several MAVLink serial ports carrying the same
    telemetry; this emulates two with one socket: every datagram goes to the
    ground station and to ``second`` (a radar payload), and both are heard.
    """

    def __init__(self, url: str, host: str, port: int, second: tuple[str, int],
                 source_system: int, source_component: int = 1) -> None:  # fmt: skip
        super().__init__(url, host, port, False, source_system, source_component)
        self.second = second

    def send_bytes(self, data: bytes, target_system: int = 0) -> None:
        super().send_bytes(data, target_system)
        try:
            self._sock.sendto(data, self.second)
        except OSError:
            self.stats.tx_dropped += 1


def second_port_factory(payload_url: str) -> Callable[[str, int], Link]:
    """``link_factory`` for :class:`~sim_vehicles.fleet.Fleet`: each aircraft's link also
    reaches ``payload_url`` (``udpout:HOST:PORT``); the ground-station URL must be udpout too."""
    scheme, _, rest = payload_url.partition(":")
    host, _, port = rest.rpartition(":")
    if scheme != "udpout" or not port.isdigit():
        raise ValueError(f"--payload {payload_url!r}: expected udpout:HOST:PORT")
    second = (host, int(port))

    def factory(url: str, sysid: int) -> Link:
        g_scheme, _, g_rest = url.partition(":")
        g_host, _, g_port = g_rest.rpartition(":")
        if g_scheme != "udpout" or not g_port.isdigit():
            raise ValueError(f"--payload needs --gcs udpout:HOST:PORT, not {url!r}")
        return SecondPortUdpLink(url, g_host, int(g_port), second, sysid)

    return factory
