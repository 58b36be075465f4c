"""Fast MAVLink 2 framing of scalar-field messages, byte-identical to pymavlink (no I/O).

pymavlink frames a message (``MAVLink_message._pack``) by building a header
object, two CRC accumulators and a bytearray each time: about 10 us a frame,
and a 900 s lockstep run of the paper scenario frames ~80k telemetry messages
on the critical path of every step. :func:`frame` produces the same bytes from
the generated class's own wire order (``ordered_fieldnames``), ``struct``
layout and CRC extra:

* header ``FD len incompat=0 compat=0 seq sysid compid msgid(3 bytes LE)``;
* the payload with trailing zero bytes removed (at least one byte kept), as
  MAVLink 2 allows and pymavlink does;
* CRC-16/MCRF4XX over everything after the start byte, then the CRC extra
  byte, little-endian.

Only unsigned frames of messages without array fields (every telemetry message
the emulated fleet and the ground station send on the hot path) are handled;
:func:`frame` returns None for anything else and the caller falls back to
pymavlink. ``tests/unit/test_mavlink_encode.py`` checks every message class of
the dialect it handles against pymavlink, bit for bit.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from operator import attrgetter
from typing import Any

_mcrf4xx: Callable[[bytes, int], int] | None
try:  # pymavlink's own dependency; its pure-Python fallback is far slower than pymavlink
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - pymavlink then uses its slow CRC too
    _mcrf4xx = None

_MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")


class _Layout:
    __slots__ = ("crc_extra", "fields", "msgid_hi", "msgid_lo", "pack")

    def __init__(self, cls: Any) -> None:
        names = list(cls.ordered_fieldnames)
        getter = attrgetter(*names)
        if len(names) == 1:  # attrgetter of one name returns the value, not a tuple
            self.fields: Callable[[Any], tuple[Any, ...]] = lambda m: (getter(m),)
        else:
            self.fields = getter
        self.pack = cls.unpacker.pack
        self.crc_extra = bytes([cls.crc_extra])
        self.msgid_lo = cls.id & 0xFFFF
        self.msgid_hi = cls.id >> 16


_LAYOUTS: dict[type, _Layout | None] = {}


def _layout(cls: type) -> _Layout | None:
    try:
        return _LAYOUTS[cls]
    except KeyError:
        pass
    lay: _Layout | None = None
    if (
        _mcrf4xx is not None
        and hasattr(cls, "unpacker")
        and hasattr(cls, "ordered_fieldnames")
        and not any(getattr(cls, "array_lengths", [1]))
    ):
        lay = _Layout(cls)
    _LAYOUTS[cls] = lay
    return lay


def supported(cls: type) -> bool:
    """Can :func:`frame` encode messages of this generated class (scalar fields only)?"""
    return _layout(cls) is not None


def frame(msg: Any, seq: int, src_system: int, src_component: int) -> bytes | None:
    """The unsigned MAVLink 2 frame of ``msg``, or None if this encoder does not handle it.

    Parameters
    ----------
    msg : pymavlink message
        A message of a generated dialect class.
    seq, src_system, src_component : int
        Sequence number (0-255) and source ids of the header.

    Returns
    -------
    bytes or None
        The same bytes pymavlink's ``msg.pack(mav)`` gives for an unsigned
        MAVLink 2 ``mav`` with these ids and sequence number.
    """
    lay = _layout(type(msg))
    if lay is None:
        return None
    payload = lay.pack(*lay.fields(msg))
    body = payload.rstrip(b"\x00") or payload[:1]
    head = _HEADER.pack(
        _MAGIC_V2, len(body), 0, 0, seq, src_system, src_component, lay.msgid_lo, lay.msgid_hi
    )
    assert _mcrf4xx is not None  # a layout exists only with the fast CRC
    crc = _mcrf4xx(head[1:] + body + lay.crc_extra, 0xFFFF)
    return bytes(head + body + crc.to_bytes(2, "little"))


class Decoder:
    """Fast decoding of unsigned-by-pymavlink MAVLink 2 frames of scalar-field messages.

    The inverse of :func:`frame`, giving the same message object pymavlink's
    ``MAVLink.decode`` gives (fields, header, ``get_msgbuf()``, CRC) for a frame
    of a message without array fields. :meth:`decode` returns None for anything
    it does not handle *or* that is not a clean frame (bad CRC, wrong length, a
    payload longer than the message, unknown flags): the caller then runs
    pymavlink's decoder, which counts and reports the fault as before. Signature
    blocks are passed over: verifying them is the link's job, done before
    decoding (``links.FrameParser``), and pymavlink's own decoder here has no key,
    so it does not verify them either.

    Parameters
    ----------
    module : module
        The generated dialect (from ``dialect.load()``).
    """

    def __init__(self, module: Any) -> None:
        self._header = module.MAVLink_header
        self._by_id: dict[int, tuple[Any, Any, bytes, bytes, tuple[int, ...]] | None] = {}
        self._map = module.mavlink_map

    def _entry(self, msgid: int) -> tuple[Any, Any, bytes, bytes, tuple[int, ...]] | None:
        try:
            return self._by_id[msgid]
        except KeyError:
            pass
        cls = self._map.get(msgid)
        entry = None
        if cls is not None and _layout(cls) is not None and sum(cls.lengths) == len(cls.lengths):
            size = cls.unpacker.size
            entry = (cls, cls.unpacker.unpack, bytes([cls.crc_extra]), bytes(size),
                     tuple(cls.orders))  # fmt: skip
        self._by_id[msgid] = entry
        return entry

    def decode(self, frame: bytearray) -> Any | None:
        """The message in one whole MAVLink 2 ``frame``, or None (see the class docstring)."""
        n = len(frame)
        if n < 12 or frame[0] != _MAGIC_V2:
            return None
        mlen = frame[1]
        flags = frame[2]
        if flags & ~0x01:
            return None
        sig = 13 if flags else 0
        if n != 12 + mlen + sig:
            return None
        entry = self._entry(frame[7] | (frame[8] << 8) | (frame[9] << 16))
        if entry is None:
            return None
        cls, unpack, crc_extra, zeros, order = entry
        if mlen > len(zeros):
            return None
        end = 10 + mlen
        crc = frame[end] | (frame[end + 1] << 8)
        assert _mcrf4xx is not None  # an entry exists only with the fast CRC
        if _mcrf4xx(bytes(frame[1:end]) + crc_extra, 0xFFFF) != crc:
            return None
        t = unpack(bytes(frame[10:end]) + zeros[mlen:])
        m = cls(*[t[j] for j in order])
        m._signed = False
        m._msgbuf = frame
        m._payload = frame[6 : n - (2 + sig)]  # pymavlink's own (MAVLink 1) offset
        m._crc = crc
        m._header = self._header(
            cls.id, flags, frame[3], mlen, frame[4], frame[5], frame[6]
        )
        return m
