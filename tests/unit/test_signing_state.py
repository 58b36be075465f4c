"""The persisted signing state: atomic writes, bounded rate, the start rule, bad files."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

import pytest

from muav_core.mavlink import signing
from muav_core.mavlink.signing import TICKS_PER_S, Signer, Verdict, Verifier, unix_to_ticks
from muav_core.mavlink.signing_state import (
    STATE_FORMAT,
    SigningState,
    SigningStateError,
    state_path,
)
from tests.gcs_helpers import run_muav

KEY = hashlib.sha256(b"state test key").digest()
T0 = 1_700_000_000.0
T_START = T0 - 0.1  # the processes below start just before T0
SLACK_S = 2.0  # default interval 1 s + margin 1 s


class Clock:
    """A settable wall clock and monotonic clock."""

    def __init__(self, t: float = T_START) -> None:
        self.t = t

    def wall(self) -> float:
        return self.t

    def mono(self) -> float:
        return self.t - T_START


def _frame(ts: int, sysid: int = 1, compid: int = 1, link_id: int = 0) -> bytes:
    from muav_core.mavlink import translate as tr

    p = tr.mav.MAVLink(None, sysid, compid)
    p.signing.secret_key = KEY
    p.signing.sign_outgoing = True
    p.signing.link_id = link_id
    p.signing.timestamp = ts
    return bytes(tr.mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(p))


def _open(path: Path, clock: Clock) -> SigningState:
    st = SigningState(path, clock_s=clock.wall, monotonic_s=clock.mono)
    st.load()
    return st


def _receiver(st: SigningState, clock: Clock, name: str = "255/190 udpin:x") -> Verifier:
    v = Verifier(KEY, clock_s=clock.wall)
    st.attach(name, verifier=v)
    return v


def test_written_atomically_at_a_bounded_rate(tmp_path: Path) -> None:
    clock = Clock()
    path = state_path(tmp_path / "team.key", "gcs")
    assert path.name == "team.key.gcs.state"
    st = _open(path, clock)
    v = _receiver(st, clock)
    for i in range(50):  # 50 frames within 0.5 s: the first is written at once, then none
        clock.t = T0 + i * 0.01
        assert v.check(_frame(unix_to_ticks(clock.t))) is Verdict.OK
    assert st.saves == 1
    clock.t = T0 + 1.2
    assert v.check(_frame(unix_to_ticks(clock.t))) is Verdict.OK
    assert st.saves == 2
    doc = json.loads(path.read_text())
    assert doc["format"] == STATE_FORMAT and doc["saved_unix_s"] == pytest.approx(T0 + 1.2)
    assert doc["links"]["255/190 udpin:x"]["streams"]["0/1/1"] == unix_to_ticks(T0 + 1.2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["team.key.gcs.state"]  # no temp left


def test_a_failed_write_keeps_the_old_file_and_warns_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    clock = Clock()
    path = tmp_path / "k.gcs.state"
    st = _open(path, clock)
    v = _receiver(st, clock)
    assert v.check(_frame(unix_to_ticks(T0))) is Verdict.OK
    before = path.read_bytes()

    def refuse(src: str, dst: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", refuse)
    caplog.clear()
    with caplog.at_level(logging.WARNING, "muav.signing"):
        assert st.save() is False and st.save() is False
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.gcs.state"]
    assert len(caplog.records) == 1 and "No space left" in caplog.records[0].getMessage()


def test_a_frame_accepted_after_the_last_write_is_refused_after_a_crash(tmp_path: Path) -> None:
    """SIGKILL between two writes: on start everything up to the write + interval + margin
    counts as seen, for a sender on our clock and for one whose clock runs 30 s ahead."""
    clock = Clock()
    path = tmp_path / "k.aircraft1.state"
    st = _open(path, clock)
    v = _receiver(st, clock)
    clock.t = T0
    ahead = 30 * TICKS_PER_S
    assert v.check(_frame(unix_to_ticks(T0) + ahead, sysid=7)) is Verdict.OK  # written
    assert v.check(_frame(unix_to_ticks(T0), sysid=255)) is Verdict.OK  # not written
    clock.t = T0 + 0.9  # not written: less than the interval since the last write
    late = [_frame(unix_to_ticks(clock.t), sysid=255), _frame(unix_to_ticks(clock.t) + ahead, 7)]
    assert [v.check(f) for f in late] == [Verdict.OK, Verdict.OK]
    assert st.saves == 1
    # A stream first heard in the window is not in the file at all: refused as long
    # as its sender's clock is not more than the margin ahead of ours.
    new = _frame(unix_to_ticks(clock.t), sysid=9)
    assert v.check(new) is Verdict.OK

    clock.t = T0 + 1.5  # restarted half a second later, well inside the one-minute window
    v2 = _receiver(_open(path, clock), clock)
    assert [v2.check(f) for f in [*late, new]] == [Verdict.REPLAY] * 3
    # Fresh frames once the start point (last write + 2 s) has passed.
    clock.t = T0 + SLACK_S + 0.1
    assert v2.check(_frame(unix_to_ticks(clock.t), sysid=255)) is Verdict.OK
    assert v2.check(_frame(unix_to_ticks(clock.t), sysid=9)) is Verdict.OK
    assert v2.check(_frame(unix_to_ticks(clock.t) + ahead, sysid=7)) is Verdict.OK
    # Without the state file the spec's rule alone would have let the first one through.
    assert Verifier(KEY, clock_s=clock.wall).check(late[0]) is Verdict.OK


@pytest.mark.parametrize("clean", [False, True])
def test_own_signing_starts_above_the_stored_timestamp_even_if_the_clock_went_back(
    tmp_path: Path, clean: bool
) -> None:
    clock = Clock()
    path = tmp_path / "k.gcs.state"
    st = _open(path, clock)
    s = Signer(KEY, clock_s=clock.wall)
    st.attach("255/190 udpin:x", signer=s)
    sent = [s.next_timestamp() for _ in range(3)]
    assert st.saves == 1  # the first timestamp issued is written
    clock.t = T0 + 0.5
    sent.append(s.next_timestamp())  # not written unless the exit write follows
    if clean:
        st.release("255/190 udpin:x")
    clock.t = T0 - 3600.0  # restarted with the clock an hour behind
    s2 = Signer(KEY, clock_s=clock.wall)
    _open(path, clock).attach("255/190 udpin:x", signer=s2)
    first = s2.next_timestamp()
    assert first > max(sent)
    if not clean:  # a crash: above the last write + interval + margin
        assert first > unix_to_ticks(T_START + SLACK_S)


def test_after_a_clean_exit_fresh_frames_pass_at_once_and_captured_ones_do_not(
    tmp_path: Path,
) -> None:
    clock = Clock()
    path = tmp_path / "k.gcs.state"
    st = _open(path, clock)
    v = _receiver(st, clock)
    clock.t = T0
    captured = [_frame(unix_to_ticks(T0 + 0.1 * i)) for i in range(5)]
    for i, f in enumerate(captured):
        clock.t = T0 + 0.1 * i
        assert v.check(f) is Verdict.OK
    st.release("255/190 udpin:x")  # the link closed: the exit write
    assert json.loads(path.read_text())["clean_exit"] is True
    clock.t = T0 + 0.5  # restarted at once
    v2 = _receiver(_open(path, clock), clock)
    assert [v2.check(f) for f in captured] == [Verdict.REPLAY] * 5
    assert v2.check(_frame(unix_to_ticks(clock.t))) is Verdict.OK


def test_roles_do_not_clobber_each_other_and_other_links_are_kept(tmp_path: Path) -> None:
    clock = Clock()
    key = tmp_path / "team.key"
    gcs, ac = _open(state_path(key, "gcs"), clock), _open(state_path(key, "aircraft1"), clock)
    vg, va = _receiver(gcs, clock, "gcs-link"), _receiver(ac, clock, "ac-link")
    clock.t = T0
    assert vg.check(_frame(unix_to_ticks(T0), sysid=1)) is Verdict.OK
    assert va.check(_frame(unix_to_ticks(T0), sysid=255, compid=190)) is Verdict.OK
    gcs.close()
    ac.close()
    assert list(json.loads(state_path(key, "gcs").read_text())["links"]) == ["gcs-link"]
    assert list(json.loads(state_path(key, "aircraft1").read_text())["links"]) == ["ac-link"]
    # A run that attaches another link keeps the first one's streams.
    clock.t = T0 + 10.0
    again = _open(state_path(key, "gcs"), clock)
    _receiver(again, clock, "another-link")
    again.close()
    links = json.loads(state_path(key, "gcs").read_text())["links"]
    assert sorted(links) == ["another-link", "gcs-link"]
    assert links["gcs-link"]["streams"]["0/1/1"] == unix_to_ticks(T0) + 10 * TICKS_PER_S


@pytest.mark.parametrize("content", [
    b"", b"{not json", b"\xff\xfe", b"[]", b'{"format": "something else"}',
    json.dumps({"format": STATE_FORMAT, "saved_unix_s": "soon", "interval_s": 1,
                "links": {}}).encode(),
    json.dumps({"format": STATE_FORMAT, "saved_unix_s": T0, "interval_s": 1,
                "links": {"x": {"tx": -5, "streams": {}}}}).encode(),
    json.dumps({"format": STATE_FORMAT, "saved_unix_s": T0, "interval_s": 1,
                "links": {"x": {"streams": {"0/1/999": 5}}}}).encode(),
])  # fmt: skip
def test_corrupt_state_file_warns_in_one_line_and_starts_safely(
    tmp_path: Path, content: bytes, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "k.gcs.state"
    path.write_bytes(content)
    os.utime(path, (T0, T0))  # last written at T0
    clock = Clock(T0 + 0.5)
    with caplog.at_level(logging.WARNING, "muav.signing"):
        st = _open(path, clock)
    [rec] = caplog.records
    assert str(path) in rec.getMessage() and "\n" not in rec.getMessage()
    assert "unusable" in rec.getMessage()
    v = _receiver(st, clock)
    assert st.floor_ticks == unix_to_ticks(T0 + SLACK_S)  # its mtime + interval + margin
    assert v.check(_frame(unix_to_ticks(T0 + 0.2))) is Verdict.REPLAY
    clock.t = T0 + SLACK_S + 0.1
    assert v.check(_frame(unix_to_ticks(clock.t))) is Verdict.OK
    st.close()
    assert json.loads(path.read_text())["format"] == STATE_FORMAT  # replaced by a good one


def test_missing_state_file_warns_and_starts_with_the_spec_rule(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "k.gcs.state"
    clock = Clock()
    with caplog.at_level(logging.WARNING, "muav.signing"):
        st = _open(path, clock)
    [rec] = caplog.records
    assert str(path) in rec.getMessage() and "not found" in rec.getMessage()
    v = _receiver(st, clock)
    # Nothing was ever accepted here: a frame queued before the start is no replay.
    assert v.check(_frame(unix_to_ticks(T_START - 5.0))) is Verdict.OK
    assert v.check(_frame(unix_to_ticks(T_START - 70.0), sysid=2)) is Verdict.STALE_STREAM
    st.close()
    assert path.exists()


def test_unreadable_state_file_is_an_error_naming_it(tmp_path: Path) -> None:
    path = tmp_path / "k.gcs.state"
    path.mkdir()  # (as root a chmod would not stop the read)
    with pytest.raises(SigningStateError, match=str(path)):
        SigningState.open(tmp_path / "k", "gcs")
    assert issubclass(SigningStateError, signing.SigningKeyError)


@pytest.mark.parametrize("argv, role", [
    (["vehicles", "--gcs", "udpout:127.0.0.1:9", "--only", "1"], "aircraft1"),
    (["gcs", "--listen", "udpin:127.0.0.1:0", "--duration", "1"], "gcs"),
])  # fmt: skip
def test_commands_exit_2_with_one_line_on_an_unreadable_state_file(
    tmp_path: Path, argv: list[str], role: str
) -> None:
    key = tmp_path / "team.key"
    key.write_bytes(KEY)
    state_path(key, role).mkdir()
    extra = ["--out", str(tmp_path / "out")] if argv[0] == "gcs" else []
    res = run_muav([*argv, *extra, "--signing-key", str(key)], timeout_s=60)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "error" in ln]
    assert len(lines) == 1 and str(state_path(key, role)) in lines[0], res.stderr
    assert "Traceback" not in res.stderr
