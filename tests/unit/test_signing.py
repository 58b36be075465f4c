"""MAVLink 2 signing in the link layer: keys, signed round trips, every rejection case."""

from __future__ import annotations

import hashlib
import itertools
import time
from pathlib import Path

import pytest

from muav_core.mavlink import links, signing, transport
from muav_core.mavlink import telemetry as tm
from muav_core.mavlink import translate as tr
from tests.fleet_helpers import drain

MAV = tr.mav
KEY = hashlib.sha256(b"muav test key").digest()
OTHER_KEY = hashlib.sha256(b"someone else").digest()
_names = itertools.count()


def _bus() -> str:
    return f"mem:test-signing-{next(_names)}"


def _settle(link: transport.Link, timeout_s: float = 0.3) -> list:
    """Everything that arrives within ``timeout_s`` (to show that nothing did)."""
    got: list = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        transport.wait_readable([link], 0.05)
        got += link.recv()
    return got


def _packer(sysid: int = 255, compid: int = 190, key: bytes | None = None, ts: int | None = None):
    p = MAV.MAVLink(None, sysid, compid)
    if key is not None:
        p.signing.secret_key = key
        p.signing.sign_outgoing = True
        p.signing.timestamp = signing.unix_to_ticks(time.time()) if ts is None else ts
    return p


def _cmd(target: int = 1) -> object:
    return tr.heading_command_long(target, 1.0, 10.0)


def test_key_file_raw_bytes_or_passphrase(tmp_path: Path) -> None:
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert signing.load_key(raw) == KEY
    phrase = tmp_path / "phrase.txt"
    phrase.write_text("correct horse battery staple\n")
    assert signing.load_key(phrase) == hashlib.sha256(b"correct horse battery staple").digest()
    assert signing.key_from_passphrase("abc") == hashlib.sha256(b"abc").digest()
    (tmp_path / "empty").write_bytes(b"")
    with pytest.raises(signing.SigningKeyError, match="empty"):
        signing.load_key(tmp_path / "empty")
    (tmp_path / "bin").write_bytes(b"\xff\xfe\x00" * 5)
    with pytest.raises(signing.SigningKeyError):
        signing.load_key(tmp_path / "bin")
    with pytest.raises(signing.SigningKeyError):
        signing.load_key(tmp_path / "missing")


def test_signed_round_trip_and_pymavlink_agrees() -> None:
    url = _bus()
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 1, 1) as ac:
        gcs.setup_signing(KEY)
        ac.setup_signing(KEY)
        gcs.send(_cmd())
        (m,) = drain(ac, 1)
        assert m.get_type() == "COMMAND_LONG"
        buf = bytes(m.get_msgbuf())
        assert buf[2] & signing.IFLAG_SIGNED and len(buf) == 12 + buf[1] + 13
        # An independent verifier, pymavlink's own, accepts what we signed.
        rx = MAV.MAVLink(None)
        rx.signing.secret_key = KEY
        assert rx.decode(bytearray(buf)).get_type() == "COMMAND_LONG"
        assert rx.signing.badsig_count == 0
        # ... and we accept what pymavlink signed.
        ac.send_bytes(bytes(_cmd(255).pack(_packer(7, 1, KEY))))
        (m2,) = drain(gcs, 1)
        assert m2.get_srcSystem() == 7
        assert ac.stats.rejected == 0 and gcs.stats.rejected == 0


def test_timestamps_increase_and_follow_the_clock() -> None:
    t = [1.8e9]
    s = signing.Signer(KEY, clock_s=lambda: t[0])
    a, b = s.next_timestamp(), s.next_timestamp()
    assert b == a + 1 and a == signing.unix_to_ticks(1.8e9)
    t[0] += 10.0
    assert s.next_timestamp() == signing.unix_to_ticks(t[0])


def test_unsigned_rejected_except_radio_status_and_configured_heartbeat() -> None:
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as raw:
        ac.setup_signing(KEY)
        p = _packer()
        raw.send_bytes(bytes(_cmd().pack(p)))
        raw.send_bytes(bytes(tr.gcs_heartbeat_msg().pack(p)))
        radio = MAV.MAVLink_radio_status_message(200, 180, 80, 10, 5, 0, 0)
        raw.send_bytes(bytes(radio.pack(p)))
        got = _settle(ac)
        assert [m.get_type() for m in got] == ["RADIO_STATUS"]
        assert ac.stats.unsigned == 2
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as raw:
        ac.setup_signing(KEY, allow_unsigned_heartbeat=True)
        p = _packer()
        raw.send_bytes(bytes(tr.gcs_heartbeat_msg().pack(p)))
        raw.send_bytes(bytes(_cmd().pack(p)))
        got = _settle(ac)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert ac.stats.unsigned == 1


def test_wrong_key_is_a_bad_signature() -> None:
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as gcs:
        ac.setup_signing(KEY)
        gcs.setup_signing(OTHER_KEY)
        gcs.send(_cmd())
        assert _settle(ac) == []
        assert ac.stats.bad_signature == 1 and ac.stats.rx_packets == 0


def test_replayed_and_reordered_signed_frames_are_rejected() -> None:
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as raw:
        ac.setup_signing(KEY)
        p = _packer(key=KEY)
        first = bytes(_cmd().pack(p))
        second = bytes(_cmd().pack(p))
        raw.send_bytes(second)
        raw.send_bytes(first)  # older timestamp on the same stream: reordered
        raw.send_bytes(second)  # the very same frame again: replayed
        got = _settle(ac)
        assert len(got) == 1 and ac.stats.replay == 2
        # Another stream (link id) of the same sender is judged on its own.
        p2 = _packer(key=KEY)
        p2.signing.link_id = 3
        raw.send_bytes(bytes(_cmd().pack(p2)))
        assert len(drain(ac, 1)) == 1


def test_a_frame_accepted_on_one_link_is_a_replay_on_another_of_the_same_station() -> None:
    """The ground station's links share one table of streams, as ArduPilot's do."""
    frame = bytes(_cmd(255).pack(_packer(sysid=1, compid=1, key=KEY)))
    for shared in (False, True):
        with links.open_link("udpin:127.0.0.1:0", 255, 190) as a, \
                links.open_link("udpin:127.0.0.1:0", 255, 190) as b:  # fmt: skip
            a.setup_signing(KEY)
            b.setup_signing(KEY)
            if shared:
                transport.share_replay_protection([a, b])
            a.deliver(frame, ("127.0.0.1", 9))
            b.deliver(frame, ("127.0.0.1", 9))  # the frame captured on a, replayed into b
            assert len(a.recv()) == 1
            assert len(b.recv()) == (0 if shared else 1)
            assert b.stats.replay == (1 if shared else 0)


def test_new_stream_more_than_a_minute_old_is_rejected() -> None:
    now = 1.8e9
    v = signing.Verifier(KEY, clock_s=lambda: now)
    old = bytes(_cmd().pack(_packer(key=KEY, ts=signing.unix_to_ticks(now - 120.0))))
    recent = bytes(_cmd().pack(_packer(2, 1, key=KEY, ts=signing.unix_to_ticks(now - 30.0))))
    assert v.check(old) is signing.Verdict.STALE_STREAM
    assert v.check(recent) is signing.Verdict.OK


def test_forged_frame_does_not_advance_the_stream() -> None:
    """Unlike pymavlink, only a valid signature moves a stream's timestamp on."""
    v = signing.Verifier(KEY)
    far = signing.unix_to_ticks(time.time()) + 10**9
    forged = bytes(_cmd().pack(_packer(key=OTHER_KEY, ts=far)))
    assert v.check(forged) is signing.Verdict.BAD_SIGNATURE
    genuine = bytes(_cmd().pack(_packer(key=KEY)))
    assert v.check(genuine) is signing.Verdict.OK


def _unknown_id_frame(msgid: int, signed_with: bytes | None) -> bytes:
    """A well-formed frame of a message id no dialect defines (CRC_EXTRA 0)."""
    payload = b"\x01\x02\x03\x04"
    flags = signing.IFLAG_SIGNED if signed_with else 0
    hdr = bytes([0xFD, len(payload), flags, 0, 9, 255, 190,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    crc = MAV.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([0]))
    frame = hdr + payload + crc.crc.to_bytes(2, "little")
    if signed_with:
        frame += bytes([0]) + signing.unix_to_ticks(time.time()).to_bytes(6, "little")
        frame += signing.signature_of(signed_with, frame)
    return frame


def test_unknown_message_id_never_bypasses_the_signature_check() -> None:
    """pymavlink's unknown-id gap, closed: checked on the raw frame before decoding."""
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as raw:
        raw.send_bytes(_unknown_id_frame(60500, None))
        assert _settle(ac) == [] and ac.stats.unknown_id == 1  # no signing: counted unknown
        ac.setup_signing(KEY)
        raw.send_bytes(_unknown_id_frame(60500, None))
        raw.send_bytes(_unknown_id_frame(60501, OTHER_KEY))
        assert _settle(ac) == []
        assert ac.stats.unsigned == 1 and ac.stats.bad_signature == 1
        assert ac.stats.unknown_id == 1  # neither reached the decoder
        raw.send_bytes(_unknown_id_frame(60502, KEY))  # genuine but unknown: still dropped
        assert _settle(ac) == [] and ac.stats.unknown_id == 2


def test_batched_datagram_of_signed_frames() -> None:
    """send_batch: several signed frames in one datagram, each verified."""
    url = _bus()
    with links.open_link(url, 1, 1) as ac, links.open_link(url, 255, 190) as gcs:
        ac.setup_signing(KEY)
        gcs.setup_signing(KEY)
        ac.send_batch([tr.heartbeat_msg(tr.PlaneMode.GUIDED, True), tm.system_time_msg(1.0, 0),
                       tr.statustext_msg("hello")])
        got = drain(gcs, 3)
        assert [m.get_type() for m in got] == ["HEARTBEAT", "SYSTEM_TIME", "STATUSTEXT"]
        assert ac.stats.tx_datagrams == 1 and ac.stats.tx_packets == 3


def test_radar_payload_signs_what_it_sends_for_each_aircraft() -> None:
    from sim_vehicles.payload import PAYLOAD_COMPID, Sender

    url = _bus()
    with links.open_link(url, 255, 190) as gcs, links.open_link(url, 254, PAYLOAD_COMPID) as out:
        gcs.setup_signing(KEY)
        sender = Sender(out, KEY)
        for sysid in (1, 2, 1):
            sender.send(sysid, tr.statustext_msg("radar"))
        got = drain(gcs, 3)
        assert [m.get_srcSystem() for m in got] == [1, 2, 1] and gcs.stats.rejected == 0
        Sender(out).send(1, tr.statustext_msg("unsigned"))  # without the key: rejected
        assert _settle(gcs) == [] and gcs.stats.unsigned == 1
