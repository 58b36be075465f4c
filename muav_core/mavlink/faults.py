"""A seeded model of a bad radio link: loss, delay, jitter, duplication, reordering, corruption.

Pure: every decision comes from a seeded random generator and the times the
caller passes in; nothing here reads a clock or touches a socket. The emulated
fleet's adapter (``sim_vehicles.fleet``) applies the decisions to whole
datagrams, one model per aircraft and direction:

* **up**: ground station -> aircraft (commands, ``MUAV_STEP``, heartbeats);
* **down**: aircraft -> ground station (telemetry, radar, acks).

For a datagram handed over at time ``t`` (:meth:`FaultModel.plan`), in this order:

1. lost with probability ``loss``;
2. corrupted with probability ``corrupt``: one random bit of one random byte
   flipped (the receiver's CRC or signature check must catch it);
3. delivered at ``t + delay_s + U(0, jitter_s)``, but never before the
   previous datagram of the same direction (a radio link is a FIFO: jitter alone
   does not reorder) -- unless
4. with probability ``reorder`` it skips that queue and is held an extra
   ``U(0, reorder_hold_s)``, so datagrams sent after it may overtake it;
5. with probability ``duplicate`` a second copy follows, ``U(0, jitter_s)``
   after the first.

The flag syntax of ``muav vehicles`` (:func:`parse_pair`): ``--loss 0.2`` is
both directions, ``--loss 0.2:0.1`` is up 0.2 and down 0.1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FaultSpec:
    """Fault rates of one direction of a link.

    Attributes
    ----------
    loss, duplicate, reorder, corrupt : float
        Probabilities per datagram, in [0, 1].
    delay_s, jitter_s : float
        Fixed delay and the width of the uniform extra delay [s], >= 0.
    reorder_hold_s : float
        Largest extra hold of a reordered datagram [s] (default: max(jitter, 0.1 s)).
    """

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    reorder_hold_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder", "corrupt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1], not {v!r}")
        for name in ("delay_s", "jitter_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, not {v!r}")
        if self.reorder_hold_s is not None and not (
            math.isfinite(self.reorder_hold_s) and self.reorder_hold_s >= 0.0
        ):
            raise ValueError("reorder_hold_s must be finite and >= 0")

    @property
    def active(self) -> bool:
        """Whether this spec changes anything at all."""
        return any(
            (self.loss, self.delay_s, self.jitter_s, self.duplicate, self.reorder, self.corrupt)
        )

    @property
    def hold_s(self) -> float:
        return self.reorder_hold_s if self.reorder_hold_s is not None else max(self.jitter_s, 0.1)


@dataclass
class FaultCounts:
    """What a model did (reported by the fleet)."""

    datagrams: int = 0
    lost: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class FaultModel:
    """Decides the fate of each datagram of one direction (module docstring).

    Parameters
    ----------
    spec : FaultSpec
    seed : int or sequence of int
        Seeds the generator (the fleet passes ``(run seed, sysid, direction)``).
    """

    spec: FaultSpec
    seed: int | tuple[int, ...] = 0
    counts: FaultCounts = field(default_factory=FaultCounts)

    def __post_init__(self) -> None:
        seq = self.seed if isinstance(self.seed, tuple) else (self.seed,)
        self._rng = np.random.default_rng(np.random.SeedSequence([0x6D756176, *seq]))
        self._fifo_s = -math.inf  # release time of the latest in-order datagram

    def plan(self, t_s: float, data: bytes) -> list[tuple[float, bytes]]:
        """``(release time, bytes)`` of every copy of ``data`` to deliver (none if lost)."""
        sp = self.spec
        rng = self._rng
        self.counts.datagrams += 1
        if sp.loss and rng.random() < sp.loss:
            self.counts.lost += 1
            return []
        if sp.corrupt and rng.random() < sp.corrupt and data:
            buf = bytearray(data)
            pos = int(rng.integers(len(buf)))
            buf[pos] ^= 1 << int(rng.integers(8))
            data = bytes(buf)
            self.counts.corrupted += 1
        at = t_s + sp.delay_s + (rng.random() * sp.jitter_s if sp.jitter_s else 0.0)
        if sp.reorder and rng.random() < sp.reorder:
            at += rng.random() * sp.hold_s  # out of the queue: later datagrams may pass
            self.counts.reordered += 1
        else:
            at = max(at, self._fifo_s)
            self._fifo_s = at
        out = [(at, data)]
        if sp.duplicate and rng.random() < sp.duplicate:
            out.append((at + (rng.random() * sp.jitter_s if sp.jitter_s else 0.0), data))
            self.counts.duplicated += 1
        return out


def parse_pair(text: str, scale: float = 1.0) -> tuple[float, float]:
    """``"P"`` -> (P, P); ``"UP:DOWN"`` -> (UP, DOWN); each times ``scale``.

    Raises
    ------
    ValueError
        Not one or two numbers.
    """
    parts = text.split(":")
    if len(parts) not in (1, 2) or not all(p.strip() for p in parts):
        raise ValueError(f"expected VALUE or UP:DOWN, not {text!r}")
    vals = [float(p) * scale for p in parts]
    return (vals[0], vals[-1])


def specs_from_flags(
    loss: str = "0",
    delay_ms: str = "0",
    jitter_ms: str = "0",
    duplicate: str = "0",
    reorder: str = "0",
    corrupt: str = "0",
) -> tuple[FaultSpec, FaultSpec]:
    """The (up, down) specs of the ``muav vehicles`` fault flags (module docstring)."""
    lo, de, ji, du, re_, co = (
        parse_pair(loss),
        parse_pair(delay_ms, 1e-3),
        parse_pair(jitter_ms, 1e-3),
        parse_pair(duplicate),
        parse_pair(reorder),
        parse_pair(corrupt),
    )
    up = FaultSpec(lo[0], de[0], ji[0], du[0], re_[0], co[0])
    down = FaultSpec(lo[1], de[1], ji[1], du[1], re_[1], co[1])
    return up, down


__all__ = ["FaultCounts", "FaultModel", "FaultSpec", "parse_pair", "specs_from_flags"]
