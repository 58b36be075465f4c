"""Replay of a ground-station tlog: re-check the decisions, or re-send the traffic.

:func:`check` feeds the logged inbound traffic, in order, to a fresh
:class:`~ground_station.loop.GroundStation` driven by a
:class:`~ground_station.ticks.ReplayTicks`, and compares every heading set-point
it decides with the ones the logged run sent (first transmissions only:
retransmissions carry ``confirmation > 0``). The replay ticks where the logged
run ticked: at each logged tick mark (a realtime run logs one before every tick's
set-points, :class:`~muav_core.orders.TickMark`, never sent), and in a log without
marks (lockstep, whose ``MUAV_STEP`` marks its ticks, or an older log) at the first
logged outbound set-point or ``MUAV_STEP`` that the replay has not just produced
itself (the rest of a tick's set-points, or a set-point restated on a mode change,
belong to what came before). Nothing else is taken from the outbound side.

:func:`resend` re-sends the logged aircraft traffic (inbound packets) to a link
with its original timing, scaled by ``speed``, so a stock ground station can
watch a past run.

Each tlog written by ``muav gcs`` has a sidecar ``<tlog>.json`` naming the
scenario, planner, cost and seed; the command line can override each. A
scenario file is named by its path relative to the tlog's folder (``scenario``),
so a run's folder moved together with the scenarios still replays, and by its
absolute path at the time of the run (``scenario_absolute``), used when the
relative one finds nothing; an absolute ``scenario`` is read as it is.
"""

from __future__ import annotations

import collections
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.loop import GroundStation, Outbound, RunOptions
from ground_station.ticks import ReplayTicks
from muav_core.config import COSTS, PLANNERS, Scenario
from muav_core.mavlink.local_links import read_tlog
from muav_core.mavlink.outbound import encode, logged_order
from muav_core.mavlink.transport import Link
from muav_core.orders import HeadingSetpoint, Step, TickMark
from muav_core.world import Truth


def sidecar_path(tlog: str | Path) -> Path:
    """``run.tlog`` -> ``run.tlog.json``."""
    p = Path(tlog)
    return p.with_name(p.name + ".json")


class SidecarError(ValueError):
    """A sidecar that cannot be used; the message names its file and what is wrong."""


def write_sidecar(tlog: str | Path, meta: dict[str, Any]) -> None:
    """Write the run's metadata beside its tlog; a scenario file relative to the tlog.

    ``meta["scenario"]`` is a built-in name (kept) or a file's path (stored
    relative to the tlog's folder, and absolute as ``scenario_absolute``).
    """
    from muav_core.sources import is_named_scenario

    meta = dict(meta)
    spec = meta.get("scenario")
    if isinstance(spec, str) and not is_named_scenario(spec):
        absolute = Path(spec).resolve()
        folder = Path(tlog).resolve().parent
        meta["scenario"] = Path(os.path.relpath(absolute, folder)).as_posix()
        meta["scenario_absolute"] = str(absolute)
    sidecar_path(tlog).write_text(json.dumps(meta, indent=2) + "\n")


_SIDECAR_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "scenario": (lambda v: isinstance(v, str) and v != "", "a scenario name or file"),
    "scenario_absolute": (lambda v: isinstance(v, str) and Path(v).is_absolute(),
                          "an absolute path"),
    "planner": (lambda v: v in PLANNERS, f"one of {', '.join(PLANNERS)}"),
    "cost": (lambda v: v in COSTS, f"one of {', '.join(COSTS)}"),
    "seed": (lambda v: type(v) is int and v >= 0, "an integer >= 0"),
    "truth": (lambda v: isinstance(v, bool), "true or false"),
    "gcs_sysid": (lambda v: type(v) is int and 1 <= v <= 255, "an integer in [1, 255]"),
}


def read_sidecar(tlog: str | Path) -> dict[str, Any] | None:
    """The run's metadata, or None when the tlog has no sidecar.

    Raises
    ------
    SidecarError
        Not readable, not a JSON object, or a known key of the wrong type; the
        message starts with the sidecar's path.
    """
    p = sidecar_path(tlog)
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SidecarError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SidecarError(f"{p}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise SidecarError(f"{p}: not valid JSON: {exc.msg} at line {exc.lineno} column "
                           f"{exc.colno}") from None  # fmt: skip
    if not isinstance(data, dict):
        raise SidecarError(f"{p}: not a JSON object (got {type(data).__name__})")
    for key, (ok, what) in _SIDECAR_CHECKS.items():
        if key in data and not ok(data[key]):
            raise SidecarError(f"{p}: {key} = {json.dumps(data[key])}: must be {what}")
    return data


def sidecar_scenario(tlog: str | Path, side: dict[str, Any]) -> str | None:
    """A sidecar's scenario as a spec to load, or None when it names none.

    A relative file is taken from the tlog's folder; when nothing is there, the
    run's ``scenario_absolute``.

    Raises
    ------
    SidecarError
        No file is where it says.
    """
    from muav_core.sources import is_named_scenario

    spec = side.get("scenario")
    if spec is None or is_named_scenario(spec):
        return spec
    tried = [Path(spec) if Path(spec).is_absolute() else Path(tlog).parent / spec]
    if "scenario_absolute" in side:
        tried.append(Path(side["scenario_absolute"]))
    for path in tried:
        if path.is_file():
            return str(path)
    raise SidecarError(f"{sidecar_path(tlog)}: scenario {spec}: no such file (looked for "
                       f"{' and '.join(map(str, tried))}); give it with --scenario")  # fmt: skip


@dataclass(frozen=True)
class SetPoint:
    """One heading set-point: which step (when known), which aircraft, and what the wire
    said (:func:`muav_core.mavlink.outbound.logged_order`: ArduPilot's float32 degrees,
    PX4's reposition point)."""

    k: int
    sysid: int
    wire: tuple[float, ...]


@dataclass
class ReplayResult:
    """Outcome of :func:`check`."""

    station: GroundStation
    logged: list[SetPoint] = field(default_factory=list)
    recomputed: list[SetPoint] = field(default_factory=list)
    mismatch: str | None = None

    @property
    def ok(self) -> bool:
        """Every logged set-point was recomputed identically."""
        return self.mismatch is None and len(self.logged) > 0


def check(
    tlog: str | Path,
    scenario: Scenario,
    config: RunOptions,
    truth: Truth | None = None,
    before_record: Callable[[int, GroundStation], None] | None = None,
) -> ReplayResult:
    """Re-run estimator and planner on the logged inbound traffic; compare set-points.

    The comparison is exact on the float32 degrees that travelled in param2.
    ``mismatch`` names the first differing step, or says how the counts differ.
    ``before_record(t_us, station)`` is called before each logged record with its
    tlog time [us] (``muav replay --web`` paces the replay and feeds its page there).
    """
    st = GroundStation(scenario, config, ticks=ReplayTicks(), truth=truth)
    res = ReplayResult(station=st)
    step_of_tick = -1
    # The markers (first set-points, MUAV_STEPs) the replay itself just produced, in order:
    # the logged run's markers that match them belong to the same tick (or restatement) and
    # must not tick the next epoch early. The log holds frames in the order the station
    # handled them, so a tick's markers follow the message that caused it, together.
    expected: collections.deque[tuple[str, int]] = collections.deque()
    marked = False  # the log marks every realtime tick (TickMark): no tick is inferred
    last_mark_us = -1  # the time of the replay's own latest tick mark

    def collect(out: list[Outbound]) -> None:
        nonlocal last_mark_us
        expected.clear()
        for o in out:
            if isinstance(o.order, TickMark):
                last_mark_us = o.order.time_usec
                continue
            if not isinstance(o.order, HeadingSetpoint | Step):
                continue
            seen = logged_order(encode(o.sysid, o.order, o.autopilot))
            if seen is None:
                continue
            kind, sysid, wire = seen
            expected.append((kind, sysid))
            if kind == "heading":
                res.recomputed.append(SetPoint(step_of_tick, sysid, wire))

    for t_us, sent, msg in read_tlog(tlog):
        if before_record is not None:
            before_record(t_us, st)
        if sent:
            logged = logged_order(msg)
            if logged is None:
                continue
            kind, sysid, wire = logged
            if kind == "tick":
                # The run planned the epoch at wire[0] here: tick up to it (an epoch the
                # replay holds that the run never had would be older: planned on the way).
                marked = True
                while st.open_epochs and last_mark_us < wire[0]:
                    step_of_tick = st.oldest_open_k
                    collect(st.force_tick(None))
                continue
            key = (kind, sysid)
            if expected and expected[0] == key:
                expected.popleft()
            elif not marked:
                # An unmarked log (lockstep, or written before tick marks): an epoch planned
                # on nothing (every measurement gated) sends nothing and leaves no trace, so
                # the live run ticked it before the one that made this marker: tick on until
                # one does.
                while st.open_epochs and not expected:
                    step_of_tick = st.oldest_open_k
                    collect(st.force_tick(None))
                if expected and expected[0] == key:
                    expected.popleft()
            if kind == "heading":
                res.logged.append(SetPoint(-1, sysid, wire))
            continue
        collect(st.receive(msg, None, None))
    while st.open_epochs:  # measurements after the last logged tick: planned, not compared
        st.force_tick(None)
    res.mismatch = _compare(res.logged, res.recomputed)
    return res


def _compare(logged: list[SetPoint], recomputed: list[SetPoint]) -> str | None:
    for i, (a, b) in enumerate(zip(logged, recomputed, strict=False)):
        if a.sysid != b.sysid or a.wire != b.wire:
            return (
                f"first mismatch at step {b.k} (set-point #{i}): logged sysid {a.sysid} "
                f"{a.wire!r}, recomputed sysid {b.sysid} {b.wire!r}"
            )
    if len(logged) > len(recomputed):
        return f"the log has {len(logged) - len(recomputed)} set-points the replay did not decide"
    if not logged:
        return "no heading set-points in the log"
    return None


def resend(
    tlog: str | Path,
    link: Link,
    speed: float = 1.0,
    sleep: Callable[[float], None] = time.sleep,
    monotonic: Callable[[], float] = time.monotonic,
    max_packets: int | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> int:
    """Re-send the logged aircraft packets with their original timing / ``speed``.

    Returns the number of packets sent. Our own logged packets are not re-sent:
    the watcher is shown the aircraft, not an old ground station's commands.
    ``progress(sent, log_s)`` is called after each packet with the count so far
    and its time into the log [s].
    """
    if not speed > 0 or not math.isfinite(speed):
        raise ValueError("speed must be a positive number")
    t0_us: int | None = None
    start = monotonic()
    n = 0
    for t_us, sent, msg in read_tlog(tlog):
        if sent:
            continue
        if t0_us is None:
            t0_us = t_us
        due = start + (t_us - t0_us) / 1e6 / speed
        wait = due - monotonic()
        if wait > 0:
            sleep(wait)
        link.send_bytes(bytes(msg.get_msgbuf()))
        n += 1
        if progress is not None:
            progress(n, (t_us - t0_us) / 1e6)
        if max_packets is not None and n >= max_packets:
            break
    return n
