"""Shared helpers of the sim_vehicles / MAVLink tests (no fixtures: plain functions)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

from muav_core.mavlink import translate as tr
from muav_core.mavlink import transport
from muav_core.mavlink.vehicle_wire import VehicleEvent, vehicle_event_from_msg

MAV = tr.mav


def wire(msg: Any, sysid: int = 255, compid: int = 190) -> Any:
    """``msg`` as a receiver decodes it after ``sysid``/``compid`` sent it."""
    tx = MAV.MAVLink(None, sysid, compid)
    return MAV.MAVLink(None).decode(bytearray(msg.pack(tx)))


def heard(msg: Any, sysid: int = 255, compid: int = 190) -> VehicleEvent:
    """``msg`` as a vehicle hears it after ``sysid``/``compid`` sent it: its event."""
    return vehicle_event_from_msg(wire(msg, sysid, compid))


def acks(replies: list[Any]) -> list[tuple[int, int]]:
    """(command, result) of every COMMAND_ACK among ``replies``."""
    return [(r.command, r.result) for r in replies if r.get_type() == "COMMAND_ACK"]


class FleetThread:
    """Runs a :class:`~sim_vehicles.fleet.Fleet` in a thread; always stopped and closed."""

    def __init__(self, fleet: Any) -> None:
        self.fleet = fleet
        self.report: Any = None
        self.error: BaseException | None = None
        self._th = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        try:
            self.report = self.fleet.run()
        except BaseException as exc:  # surfaced by stop()
            self.error = exc

    def __enter__(self) -> FleetThread:
        self._th.start()
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        self.fleet.stop.set()
        self._th.join(timeout_s)
        self.fleet.close()
        if self._th.is_alive():
            raise RuntimeError("fleet thread did not stop")
        if self.error is not None:
            raise self.error

    def join(self, timeout_s: float) -> None:
        self._th.join(timeout_s)

    def __exit__(self, *exc: object) -> None:
        self.stop()


def pump(
    link: transport.Link,
    until: Callable[[], bool],
    timeout_s: float,
    on_msg: Callable[[Any], None] | None = None,
) -> bool:
    """Receive on ``link`` (calling ``on_msg``) until ``until()`` or the timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if until():
            return True
        transport.wait_readable([link], 0.05)
        for m in link.recv():
            if on_msg is not None:
                on_msg(m)
    return until()


class ScriptedGcs:
    """A minimal lockstep ground station: answers every radar epoch.

    For each epoch it sends, per aircraft, ``policy(sysid, k, radar_msg)`` as a
    heading command (None: no command) and then ``MUAV_STEP``. It records every
    radar message's bytes and decoded measurement.
    """

    def __init__(
        self,
        link: transport.Link,
        n_aircraft: int,
        dt_s: float,
        policy: Callable[[int, int, Any], float | None],
        use_command_int: bool = False,
    ) -> None:
        self.link = link
        self.n = n_aircraft
        self.dt_s = dt_s
        self.policy = policy
        self.use_command_int = use_command_int
        self.radar: list[tuple[int, int, bytes]] = []
        self.measurements: list[Any] = []
        self.acks: list[tuple[int, int, int]] = []
        self._seen: set[int] = set()
        self._next_hb = 0.0

    def heartbeat_if_due(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb and self._seen:
            self._next_hb = now + 0.5
            self.link.send(tr.gcs_heartbeat_msg())

    def handle(self, m: Any) -> None:
        self._seen.add(m.get_srcSystem())
        typ = m.get_type()
        if typ == "COMMAND_ACK":
            self.acks.append((m.get_srcSystem(), m.command, m.result))
        if typ != "MUAV_RADAR_MEASUREMENT":
            return
        sysid = m.get_srcSystem()
        k = tr.usec_to_step(m.time_usec, self.dt_s)
        self.radar.append((k, sysid, bytes(m.get_msgbuf())))
        self.measurements.append(tr.radar_from_msg(m))
        cmd = self.policy(sysid, k, m)
        n_cmd = 0
        if cmd is not None and math.isfinite(cmd):
            build = tr.heading_command_int if self.use_command_int else tr.heading_command_long
            self.link.send(build(sysid, cmd, 10.0))
            n_cmd = 1
        self.link.send(tr.step_msg(sysid, m.time_usec, n_cmd))

    def run(self, steps: int, timeout_s: float) -> bool:
        """Serve until ``steps`` epochs of radar from every aircraft arrived."""
        want = steps * self.n

        def done() -> bool:
            self.heartbeat_if_due()
            return len(self.radar) >= want

        return pump(self.link, done, timeout_s, self.handle)


def drain(link: transport.Link, want: int, timeout_s: float = 2.0) -> list[Any]:
    """Read from ``link`` until ``want`` messages arrived or ``timeout_s`` passed."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        transport.wait_readable([link], 0.05)
        got += link.recv()
    return got
