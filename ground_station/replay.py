"""Replay of a ground-station tlog: re-check the decisions, or re-send the traffic.

:func:`check` feeds the logged inbound traffic, in order, to a fresh
:class:`~ground_station.loop.GroundStation` driven by a
:class:`~ground_station.clock.ReplayClock`, and compares every heading set-point
it decides with the ones the logged run sent (first transmissions only:
retransmissions carry ``confirmation > 0``). The replay ticks where the logged
run ticked: at the first logged outbound set-point or ``MUAV_STEP`` that the
replay has not just produced itself (the rest of a tick's set-points, or a
set-point restated on a mode change, belong to what came before). Nothing else
is taken from the outbound side.

:func:`resend` re-sends the logged aircraft traffic (inbound packets) to a link
with its original timing, scaled by ``speed``, so a stock ground station can
watch a past run.

Each tlog written by ``muav gcs`` has a sidecar ``<tlog>.json`` naming the
scenario, planner, cost and seed; the command line can override each.
"""

from __future__ import annotations

import collections
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ground_station.clock import ReplayClock
from ground_station.loop import GroundStation, Outbound, StationConfig
from muav_core.config import Scenario
from muav_core.mavlink import translate as tr
from muav_core.mavlink.links import Link, read_tlog
from muav_core.world import Truth


def sidecar_path(tlog: str | Path) -> Path:
    """``run.tlog`` -> ``run.tlog.json``."""
    p = Path(tlog)
    return p.with_name(p.name + ".json")


def write_sidecar(tlog: str | Path, meta: dict[str, Any]) -> None:
    """Write the run's metadata beside its tlog."""
    sidecar_path(tlog).write_text(json.dumps(meta, indent=2) + "\n")


def read_sidecar(tlog: str | Path) -> dict[str, Any]:
    """The run's metadata, or ``{}`` when the tlog has no sidecar."""
    p = sidecar_path(tlog)
    if not p.exists():
        return {}
    data: dict[str, Any] = json.loads(p.read_text())
    return data


@dataclass(frozen=True)
class SetPoint:
    """One heading set-point: which step (when known), which aircraft, param2 degrees."""

    k: int
    sysid: int
    deg: float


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


def _is_first_heading(msg: Any) -> bool:
    return (
        msg.get_type() == "COMMAND_LONG"
        and int(msg.command) == tr.CMD_GUIDED_CHANGE_HEADING
        and int(msg.confirmation) == 0
    )


def _marker(msg: Any) -> tuple[str, int] | None:
    """A tick's outbound trace: a first heading set-point or a MUAV_STEP, and to whom."""
    if _is_first_heading(msg):
        return ("heading", int(msg.target_system))
    if msg.get_type() == "MUAV_STEP":
        return ("step", int(msg.target_system))
    return None


def check(
    tlog: str | Path,
    scenario: Scenario,
    config: StationConfig,
    truth: Truth | None = None,
    before_record: Callable[[int, GroundStation], None] | None = None,
) -> ReplayResult:
    """Re-run estimator and planner on the logged inbound traffic; compare set-points.

    The comparison is exact on the float32 degrees that travelled in param2.
    ``mismatch`` names the first differing step, or says how the counts differ.
    ``before_record(t_us, station)`` is called before each logged record with its
    tlog time [us] (``muav replay --web`` paces the replay and feeds its page there).
    """
    st = GroundStation(scenario, config, clock=ReplayClock(), truth=truth)
    res = ReplayResult(station=st)
    step_of_tick = -1
    # The markers (first set-points, MUAV_STEPs) the replay itself just produced, in order:
    # the logged run's markers that match them belong to the same tick (or restatement) and
    # must not tick the next epoch early. The log holds frames in the order the station
    # handled them, so a tick's markers follow the message that caused it, together.
    expected: collections.deque[tuple[str, int]] = collections.deque()

    def collect(out: list[Outbound]) -> None:
        expected.clear()
        for o in out:
            key = _marker(o.msg)
            if key is not None:
                expected.append(key)
            if _is_first_heading(o.msg):
                res.recomputed.append(SetPoint(step_of_tick, int(o.msg.target_system),
                                               float(o.msg.param2)))

    for t_us, sent, msg in read_tlog(tlog):
        if before_record is not None:
            before_record(t_us, st)
        if sent:
            key = _marker(msg)
            if key is not None:
                if expected and expected[0] == key:
                    expected.popleft()
                else:
                    # An epoch planned on nothing (every measurement gated) sends nothing
                    # and leaves no trace in the log: the live run ticked it before the one
                    # that made this marker, so tick on until one does.
                    while st.open_epochs and not expected:
                        step_of_tick = st.oldest_open_k
                        collect(st.force_tick(None))
                    if expected and expected[0] == key:
                        expected.popleft()
            if _is_first_heading(msg):
                res.logged.append(SetPoint(-1, int(msg.target_system), float(msg.param2)))
            continue
        collect(st.receive(msg, None, None))
    while st.open_epochs:  # measurements after the last logged tick: planned, not compared
        st.force_tick(None)
    res.mismatch = _compare(res.logged, res.recomputed)
    return res


def _compare(logged: list[SetPoint], recomputed: list[SetPoint]) -> str | None:
    for i, (a, b) in enumerate(zip(logged, recomputed, strict=False)):
        if a.sysid != b.sysid or a.deg != b.deg:
            return (
                f"first mismatch at step {b.k} (set-point #{i}): logged sysid {a.sysid} "
                f"{a.deg!r} deg, recomputed sysid {b.sysid} {b.deg!r} deg"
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
