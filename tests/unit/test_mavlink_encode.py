"""The fast framer gives pymavlink's bytes exactly, for every message class it handles."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muav_core.mavlink import dialect, encode, links

MAV = dialect.load()
SCALAR = sorted(
    (c for c in MAV.mavlink_map.values() if encode.supported(c)), key=lambda c: c.id
)
WITH_ARRAYS = [c for c in MAV.mavlink_map.values() if any(c.array_lengths)]

_INT_RANGES = {  # struct codes of MAVLink's integer types
    code: ((0, 2 ** (8 * size) - 1) if code.isupper() else (-(2 ** (8 * size - 1)),
                                                             2 ** (8 * size - 1) - 1))
    for code, size in (("B", 1), ("b", 1), ("H", 2), ("h", 2), ("I", 4), ("i", 4), ("Q", 8),
                       ("q", 8))
}  # fmt: skip


def _value(code: str) -> st.SearchStrategy[object]:
    if code in _INT_RANGES:
        lo, hi = _INT_RANGES[code]
        return st.one_of(st.just(0), st.just(lo), st.just(hi), st.integers(lo, hi))
    if code == "f":
        return st.floats(width=32, allow_nan=False) | st.just(math.nan) | st.just(0.0)
    assert code == "d", code
    return st.floats(allow_nan=False) | st.just(math.nan) | st.just(-0.0)


def _message(cls: type, values: list[object]) -> object:
    msg = cls.__new__(cls)
    cls.__init__(msg, **dict(zip(cls.ordered_fieldnames, values, strict=True)))
    return msg


def _reference(msg: object, seq: int, sysid: int, compid: int) -> bytes:
    mav = MAV.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


@st.composite
def scalar_messages(draw: st.DrawFn) -> object:
    cls = draw(st.sampled_from(SCALAR))
    codes = cls.unpacker.format[1:]
    return _message(cls, [draw(_value(c)) for c in codes])


@settings(max_examples=400, deadline=None)
@given(
    msg=scalar_messages(),
    seq=st.integers(0, 255),
    sysid=st.integers(0, 255),
    compid=st.integers(0, 255),
)
def test_frame_is_pymavlinks_bytes(msg: object, seq: int, sysid: int, compid: int) -> None:
    assert encode.frame(msg, seq, sysid, compid) == _reference(msg, seq, sysid, compid)


@pytest.mark.parametrize("fill", ["zeros", "max"])
def test_every_scalar_class_all_zero_and_all_max(fill: str) -> None:
    # All-zero payloads shrink to one byte; all-max ones keep every byte.
    assert len(SCALAR) > 100  # the dialect's scalar-only messages, ours among them
    for cls in SCALAR:
        codes = cls.unpacker.format[1:]
        vals: list[object] = [
            (0 if c in _INT_RANGES else 0.0)
            if fill == "zeros"
            else (_INT_RANGES[c][1] if c in _INT_RANGES else 1e30)
            for c in codes
        ]
        msg = _message(cls, vals)
        assert encode.frame(msg, 7, 3, 1) == _reference(msg, 7, 3, 1), cls.msgname


def test_hot_messages_are_handled_and_arrays_are_not() -> None:
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS",
                 "SYSTEM_TIME", "COMMAND_LONG", "COMMAND_ACK", "MUAV_RADAR_MEASUREMENT",
                 "MUAV_STEP"):  # fmt: skip
        cls = MAV.mavlink_map[getattr(MAV, f"MAVLINK_MSG_ID_{name}")]
        assert cls in SCALAR, name
    statustext = MAV.MAVLink_statustext_message(6, b"hello")
    assert encode.frame(statustext, 0, 1, 1) is None  # char[50]: pymavlink frames it
    assert WITH_ARRAYS and not any(c in SCALAR for c in WITH_ARRAYS)


def test_a_link_sends_the_fast_bytes_and_counts_its_sequence() -> None:
    with links.open_link("mem:test-encode", 1, 1) as tx, links.open_link(
        "mem:test-encode", 255, 190
    ) as rx:
        got: list[object] = []
        for k in range(300):  # wraps the 8-bit sequence
            tx.send(MAV.MAVLink_attitude_message(k, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
            got += rx.recv()  # as it goes: the in-memory bus holds a bounded queue
        assert [m.time_boot_ms for m in got] == list(range(300))
        assert [m.get_seq() for m in got] == [k % 256 for k in range(300)]
        assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in got)


def _same_decoded(fast: object, ref: object) -> None:
    assert type(fast) is type(ref)
    # Field by field through the wire format, so NaN compares equal to NaN.
    mav = MAV.MAVLink(None)
    assert bytes(fast.pack(mav)) == bytes(ref.pack(mav))  # type: ignore[attr-defined]
    for name in ref.fieldnames:  # type: ignore[attr-defined]
        a, b = getattr(fast, name), getattr(ref, name)
        assert type(a) is type(b) and (a == b or (a != a and b != b)), name
    for attr in ("msgId", "incompat_flags", "compat_flags", "mlen", "seq", "srcSystem",
                 "srcComponent"):  # fmt: skip
        assert getattr(fast._header, attr) == getattr(ref._header, attr), attr  # type: ignore[attr-defined]
    assert fast.get_msgbuf() == ref.get_msgbuf()  # type: ignore[attr-defined]
    assert fast._payload == ref._payload and fast._crc == ref._crc  # type: ignore[attr-defined]
    assert fast._signed is ref._signed is False  # type: ignore[attr-defined]


@settings(max_examples=400, deadline=None)
@given(msg=scalar_messages(), seq=st.integers(0, 255), sysid=st.integers(0, 255))
def test_decoder_gives_pymavlinks_message(msg: object, seq: int, sysid: int) -> None:
    raw = _reference(msg, seq, sysid, 1)
    fast = encode.Decoder(MAV).decode(bytearray(raw))
    ref = MAV.MAVLink(None).decode(bytearray(raw))
    assert fast is not None
    _same_decoded(fast, ref)


@settings(max_examples=200, deadline=None)
@given(msg=scalar_messages(), where=st.integers(0, 300), bit=st.integers(0, 7))
def test_decoder_declines_every_damaged_frame(msg: object, where: int, bit: int) -> None:
    # A flipped bit anywhere is never decoded here: the caller's pymavlink path then
    # rejects and counts it (a flip in the CRC or the length, too).
    raw = bytearray(_reference(msg, 3, 1, 1))
    raw[where % len(raw)] ^= 1 << bit
    assert encode.Decoder(MAV).decode(raw) is None


def test_decoder_declines_arrays_truncation_and_signed_flags_it_does_not_know() -> None:
    dec = encode.Decoder(MAV)
    text = bytearray(_reference(MAV.MAVLink_statustext_message(6, b"hello"), 0, 1, 1))
    assert dec.decode(text) is None  # char[50]: pymavlink decodes it
    att = bytearray(_reference(MAV.MAVLink_attitude_message(1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5),
                               0, 1, 1))  # fmt: skip
    assert dec.decode(att[:-1]) is None
    odd = bytearray(att)
    odd[2] = 0x02  # an incompat flag MAVLink does not define
    assert dec.decode(odd) is None
