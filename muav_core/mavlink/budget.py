"""The link budget of a run, measured from its tlog: bytes per second per aircraft.

``python -m muav_core.mavlink.budget RUN/gcs.tlog [--baud 57600] [--fleet 2,4]``
reads every record of a tlog written by ``muav gcs`` (or ``muav vehicles
--tlog``), counts the bytes of each frame as it went over the wire (MAVLink
framing included) by direction and message type, divides by the run's span of
tlog time (vehicle seconds: at speed-up S a radio carries S times this per
wall second), and compares what N aircraft need with what a serial line at
``--baud`` carries with 8N1 framing (baud / 10 bytes/s).

Downlink is what the aircraft (and their payloads) send, averaged per
aircraft; uplink is what the ground station sends, shared by the aircraft it
addresses. A telemetry radio such as a SiK pair shares its air time between
both directions, so the total of the two is what is compared with the line's
byte rate. Only frames that reached the tlog are counted: over a lossy link
the gcs's own tlog undercounts the downlink (use the aircraft side's tlog,
``muav vehicles --tlog``). A frame logged again with the same bytes within a
second is counted once.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from muav_core.mavlink.local_links import read_tlog

GCS_SYSIDS = frozenset({255})  # the ground station's own system id
# The same bytes (sequence number included) logged again this soon are one frame on
# the air: the aircraft of an emulated fleet sharing one serial device each log it.
_SAME_FRAME_US = 1_000_000


@dataclass
class Budget:
    """Bytes and frames per message type and direction over a tlog's span.

    Attributes
    ----------
    span_s : float
        First to last record, tlog time [s].
    aircraft : list[int]
        System ids heard from an autopilot (component 1).
    down, up : dict[str, tuple[int, int]]
        Message type -> (frames, bytes), from the aircraft / from the ground station.
    """

    span_s: float = 0.0
    aircraft: list[int] = field(default_factory=list)
    down: dict[str, tuple[int, int]] = field(default_factory=dict)
    up: dict[str, tuple[int, int]] = field(default_factory=dict)

    def per_aircraft_bytes_per_s(self) -> tuple[float, float]:
        """(downlink, uplink) bytes per second per aircraft."""
        n = max(1, len(self.aircraft))
        span = max(self.span_s, 1e-9)
        down = sum(b for _, b in self.down.values()) / span / n
        up = sum(b for _, b in self.up.values()) / span / n
        return down, up


def measure(path: str | Path) -> Budget:
    """Count a tlog's frames by direction and type (module docstring)."""
    down: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    up: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    first = last = None
    aircraft: set[int] = set()
    seen_us: dict[bytes, int] = {}
    for t_us, _sent, m in read_tlog(path):
        raw = bytes(m.get_msgbuf())
        if t_us - seen_us.get(raw, -(1 << 62)) < _SAME_FRAME_US:
            continue  # one frame logged by several links sharing a device (fleet side)
        seen_us[raw] = t_us
        first = t_us if first is None else min(first, t_us)
        last = t_us if last is None else max(last, t_us)
        sysid = int(m.get_srcSystem())
        side = up if sysid in GCS_SYSIDS else down
        if side is down and m.get_srcComponent() == 1:  # an autopilot (payloads share its sysid)
            aircraft.add(sysid)
        row = side[m.get_type()]
        row[0] += 1
        row[1] += len(raw)
    span = ((last or 0) - (first or 0)) / 1e6
    return Budget(
        span_s=span,
        aircraft=sorted(aircraft),
        down={k: (v[0], v[1]) for k, v in down.items()},
        up={k: (v[0], v[1]) for k, v in up.items()},
    )


def report(b: Budget, baud: int, fleet_sizes: list[int]) -> str:
    """A plain-text table of the budget and the fit for each fleet size."""
    span = max(b.span_s, 1e-9)
    n = max(1, len(b.aircraft))
    line_Bps = baud / 10.0
    lines = [f"span {b.span_s:.1f} s of tlog time, aircraft {b.aircraft}", ""]
    lines.append(f"{'direction':<5} {'message':<24} {'Hz/aircraft':>11} {'B/s/aircraft':>12}")
    for name, rows in (("down", b.down), ("up", b.up)):
        for typ, (frames, nbytes) in sorted(rows.items(), key=lambda kv: -kv[1][1]):
            lines.append(
                f"{name:<5} {typ:<24} {frames / span / n:>11.2f} {nbytes / span / n:>12.1f}"
            )
    down, up = b.per_aircraft_bytes_per_s()
    lines += ["", f"per aircraft: down {down:.0f} B/s + up {up:.0f} B/s = {down + up:.0f} B/s"]
    for k in fleet_sizes:
        need = k * (down + up)
        lines.append(
            f"{k} aircraft: {need:.0f} B/s of {line_Bps:.0f} B/s at {baud} baud 8N1 "
            f"= {100 * need / line_Bps:.0f}% ({'fits' if need <= 0.5 * line_Bps else 'too much'}"
            " with 50% margin)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m muav_core.mavlink.budget", description=__doc__)
    p.add_argument("tlog", type=Path)
    p.add_argument("--baud", type=int, default=57600, help="serial line rate (default 57600)")
    p.add_argument("--fleet", default="2,4", help="fleet sizes to check (default 2,4)")
    args = p.parse_args(argv)
    if not args.tlog.is_file():
        print(f"budget: error: {args.tlog}: no such file", file=sys.stderr)
        return 2
    try:
        sizes = [int(x) for x in args.fleet.split(",") if x]
    except ValueError:
        print(f"budget: error: --fleet {args.fleet!r}: expected e.g. 2,4", file=sys.stderr)
        return 2
    b = measure(args.tlog)
    if not b.aircraft:
        print(f"budget: error: {args.tlog}: no aircraft traffic in it", file=sys.stderr)
        return 1
    print(report(b, args.baud, sizes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
