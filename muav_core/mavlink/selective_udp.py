"""``open_link("udpin:...", hold_frames=True)``: a ``udpin`` link that does not decode the
telemetry a ground station never reads, and can hold the rest undecoded.

A team at 10 Hz sends ~40 packets per aircraft per second, of which the
ground station acts on a handful (radar, HEARTBEAT, COMMAND_ACK, SYSTEM_TIME,
GLOBAL_POSITION_INT). Decoding the rest (ATTITUDE, VFR_HUD, SYS_STATUS,
GPS_RAW_INT) costs ~20 us each in pymavlink for nothing. This link reads the
MAVLink 2 frame header (framing only: start byte, length, flags, sysid, msgid)
and, for those ids from an already-known system, hands on a :class:`RawFrame`
that still routes, logs to the tlog and mirrors like any packet, but is only
evidence that the aircraft is alive. Everything else, and any frame from a
system not yet seen, goes through the full parser with its CRC check, so a
corrupt header can never create an aircraft.

With ``held`` set (the ground station's runner sets it), the frames from known
systems that the station does read travel as :class:`HeldFrame`: their
signature is checked on arrival, in order, and their decoding (CRC check
included) waits until the runner hands them to the station
(:meth:`SelectiveUdpLink.release`). While a realtime epoch's radar arrives, the
runner hands on the radar at once and the rest after the plan, so a burst of a
large team's telemetry is not decoded ahead of the measurements it delays.
"""

from __future__ import annotations

import socket
import struct
import sys
from typing import Any

from muav_core.mavlink.framing import MAGIC_V2
from muav_core.mavlink.transport import UdpLink

# Message ids the ground station never looks into (common.xml numbers).
SKIPPED_IDS = frozenset({1, 24, 30, 74})  # SYS_STATUS, GPS_RAW_INT, ATTITUDE, VFR_HUD
GLOBAL_POSITION_INT_ID = 33
"""Also skipped in lockstep, where radar epochs and SYSTEM_TIME alone carry the clock."""
_NAMES = {1: "SYS_STATUS", 24: "GPS_RAW_INT", 30: "ATTITUDE", 33: "GLOBAL_POSITION_INT",
          74: "VFR_HUD"}


class RawFrame:
    """Undecoded frames: enough of the message interface for routing and logging.

    Consecutive skippable frames of one system in one datagram travel as one
    RawFrame (``frames`` of them, ``get_msgbuf`` their bytes in order): the
    ground station's per-message work is then per datagram. Each frame is still
    checked (signing) and logged to the tlog on its own.
    """

    __slots__ = ("_msgid", "_sysid", "frame_list", "frames")

    def __init__(self, buf: bytes, sysid: int, msgid: int) -> None:
        self.frame_list = [buf]
        self._sysid = sysid
        self._msgid = msgid
        self.frames = 1

    def append(self, buf: bytes) -> None:
        self.frame_list.append(buf)
        self.frames += 1

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's interface
        return self._sysid

    def get_msgId(self) -> int:  # noqa: N802
        """The id of the first frame."""
        return self._msgid

    def get_type(self) -> str:
        """``RAW:<NAME>`` of the first frame: never mistaken for a decoded message."""
        return "RAW:" + _NAMES.get(self._msgid, str(self._msgid))

    def get_msgbuf(self) -> bytes:
        return b"".join(self.frame_list) if self.frames > 1 else self.frame_list[0]


class HeldFrame:
    """One frame from a known system, signature checked, not yet decoded.

    Carries what routing and scheduling need (system, component, message id)
    from the header; :meth:`SelectiveUdpLink.release` decodes it.
    """

    __slots__ = ("addr", "frame", "rx_unix_s", "_compid", "_msgid", "_sysid")

    def __init__(self, frame: bytes, sysid: int, compid: int, msgid: int, addr: Any,
                 rx_unix_s: float | None = None) -> None:  # fmt: skip
        self.frame = frame
        self._sysid = sysid
        self._compid = compid
        self._msgid = msgid
        self.addr = addr
        self.rx_unix_s = rx_unix_s  # the kernel's arrival time of its datagram, if stamped

    def get_srcSystem(self) -> int:  # noqa: N802 - pymavlink's interface
        return self._sysid

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._compid

    def get_msgId(self) -> int:  # noqa: N802
        return self._msgid

    def get_type(self) -> str:
        """``HELD:<id>``: never mistaken for a decoded message."""
        return f"HELD:{self._msgid}"

    def get_msgbuf(self) -> bytes:
        return self.frame


class SelectiveUdpLink(UdpLink):
    """``udpin`` that passes ``skip_ids`` from known systems on undecoded.

    ``skip_ids`` starts as :data:`SKIPPED_IDS`; the runner adds
    GLOBAL_POSITION_INT once the team is known to run in lockstep.
    """

    def __init__(self, host: str, port: int, source_system: int = 255,
                 source_component: int = 190) -> None:
        super().__init__(f"udpin:{host}:{port}", host, port, True, source_system,
                         source_component)
        self.skipped = 0
        self.skip_ids: frozenset[int] = SKIPPED_IDS
        self.held = False  # hand on known systems' other frames as HeldFrame (module docstring)
        self._arrival_s: float | None = None  # the datagram being ingested (stamp_arrivals)
        self.stamping = False

    def stamp_arrivals(self) -> bool:
        """Stamp each :class:`HeldFrame` with its datagram's kernel arrival time
        (``SO_TIMESTAMPNS``, UNIX seconds): for measuring latency from arrival, queueing
        included. Costs a ``recvmsg`` per datagram; Linux only (False elsewhere)."""
        if not sys.platform.startswith("linux"):
            return False
        self._sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_TIMESTAMPNS", 35), 1)
        self.stamping = True
        return True

    def _recvfrom(self) -> tuple[bytes, Any]:
        if not self.stamping:
            return super()._recvfrom()
        data, anc, _flags, addr = self._sock.recvmsg(65535, 64)
        self._arrival_s = None
        for _level, _kind, cdata in anc:
            if len(cdata) >= 16:  # struct timespec
                sec, ns = struct.unpack_from("qq", cdata)
                self._arrival_s = sec + ns * 1e-9
        return data, addr

    def release(self, h: HeldFrame) -> Any | None:
        """The message of a :class:`HeldFrame`, routed as on arrival; None if it does not
        decode (counted in ``stats`` as the parser counts it)."""
        m = self._parser.decode_frame(h.frame)
        if m is not None:
            self._route(m, h.addr)
        return m

    def _ingest(self, data: bytes, addr: Any) -> None:
        # A datagram may hold several frames (the fleet sends an instant's messages
        # together): walk the headers, pass skippable frames on undecoded (a run of
        # them from one system as one RawFrame) and parse the others one by one, in
        # order. Anything that does not frame cleanly goes, from there on, to the
        # full parser.
        n = len(data)
        i = 0
        run: RawFrame | None = None
        while i < n:
            if n - i < 12 or data[i] != MAGIC_V2:
                break
            total = 12 + data[i + 1] + (13 if data[i + 2] & 0x01 else 0)
            if i + total > n:
                break
            sysid = data[i + 5]
            msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            frame = data[i : i + total] if (i or total != n) else data
            i += total
            if msgid in self.skip_ids and sysid in self.peers:
                self.stats.rx_bytes += total
                if not self.accept_frame(frame):  # signing: checked even undecoded
                    continue
                self.peers[sysid] = addr
                self.stats.rx_packets += 1
                self.skipped += 1
                if self._tlog is not None:
                    self._log(frame, sent=False)
                if run is not None and run.get_srcSystem() == sysid:
                    run.append(frame)
                else:
                    run = RawFrame(frame, sysid, msgid)
                    self._queue.append(run)
            elif self.held and sysid in self.peers:
                run = None
                self.stats.rx_bytes += total
                if self.accept_frame(frame):  # signing: in arrival order, as the parser would
                    self._queue.append(HeldFrame(frame, sysid, frame[6], msgid, addr,
                                                 self._arrival_s))
            else:
                run = None
                super()._ingest(frame, addr)
        if i < n:
            super()._ingest(data[i:], addr)


__all__ = [
    "GLOBAL_POSITION_INT_ID",
    "HeldFrame",
    "RawFrame",
    "SKIPPED_IDS",
    "SelectiveUdpLink",
]
