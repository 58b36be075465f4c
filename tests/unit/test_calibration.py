"""The emulated ``arduplane`` profile against a recorded ArduPlane SITL flight (no SITL needed).

``tests/data/sitl_heading_steps.tlog`` is SITL flying 15 GUIDED heading steps (+-30, +-90,
three ~175 degree reversals, +-10) at 1500 m AMSL, recorded by ``python -m
muav.calibrate record``. Each test replays the recorded commands, at the vehicle
times SITL received them, on the emulation from SITL's heading and turn rate at the first
scored command. ``python -m muav.calibrate compare`` prints the same figures:

- before (eq. 3, alpha_psi = 1/s, 10 m/s): heading RMS 28.8 deg, ground speed -15.4 m/s;
- the calibrated profile (bank-limited, 25.47 m/s): heading RMS 0.53 deg (max 3.8 deg),
  ground speed +0.03 m/s (RMS 0.24).

The thresholds (2 deg RMS, 0.5 m/s) sit between the two, so the old model fails them.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from muav import calibrate
from muav_core import vehicle
from muav_core.config import FleetConfig, paper_scenario
from muav_core.mavlink import translate as tr
from muav_core.mavlink.local_links import read_tlog
from sim_vehicles.profiles import PARAM_TYPES, ArduPlaneAircraft, make_aircraft
from tests.fleet_helpers import heard

TLOG = Path(__file__).resolve().parents[1] / "data" / "sitl_heading_steps.tlog"
HEADING_RMS_MAX_DEG = 2.0
SPEED_ERROR_MAX_MPS = 0.5


@pytest.fixture(scope="module")
def rec() -> calibrate.Recording:
    return calibrate.load_recording(TLOG)


def test_recording_is_the_heading_sequence(rec: calibrate.Recording) -> None:
    # The commands read back from the tlog are the sequence flown, 15-30 s apart.
    assert [round(math.degrees(h)) % 360 for _t, h, _a in rec.commands] == [
        round(h) % 360 for h, _hold in calibrate.SEQUENCE]  # fmt: skip
    gaps = [b[0] - a[0] for a, b in zip(rec.commands, rec.commands[1:], strict=False)]
    holds = [hold for _h, hold in calibrate.SEQUENCE[:-1]]
    assert all(hold <= gap < hold + 2.0 for gap, hold in zip(gaps, holds, strict=True))
    assert all(a == calibrate.ACCEL_MPS2 for _t, _h, a in rec.commands)
    assert rec.alt_amsl_m == pytest.approx(1500.0, abs=5.0)


def test_calibrated_profile_flies_the_sitl_heading_sequence(rec: calibrate.Recording) -> None:
    model, speed = calibrate.profile_model()
    assert model.kind == "bank-limited"
    new = calibrate.score(rec, model, speed)
    old = calibrate.score(rec, calibrate.PAPER_MODEL, calibrate.PAPER_SPEED_MPS)
    assert new.t1_s - new.t0_s > 300.0  # the whole sequence is scored
    assert new.heading_rms_deg < HEADING_RMS_MAX_DEG < old.heading_rms_deg
    assert new.heading_max_deg < 10.0
    assert abs(new.speed_error_mps) < SPEED_ERROR_MAX_MPS < abs(old.speed_error_mps)


def test_first_order_at_sitl_speed_still_fails(rec: calibrate.Recording) -> None:
    # The speed alone is not the fix: eq. 3's heading does not depend on it.
    _model, speed = calibrate.profile_model()
    assert calibrate.score(rec, calibrate.PAPER_MODEL, speed).heading_rms_deg > 10.0


def test_sitl_ground_speed_is_airspeed_cruise_over_sigma(rec: calibrate.Recording) -> None:
    # VFR_HUD reports AIRSPEED_CRUISE (an equivalent airspeed); over the ground in still air
    # SITL flies it divided by the ISA density ratio, not by its square root (the true
    # airspeed of a real aircraft): 25.5 m/s, not 23.7 m/s, at 1500 m.
    assert rec.airspeed_mps == pytest.approx(22.0, abs=0.1)
    straight = sorted(rec.ground_speed_mps)[len(rec.ground_speed_mps) // 2]
    sigma = vehicle.isa_density_ratio(rec.alt_amsl_m)
    assert straight == pytest.approx(rec.airspeed_mps / sigma, rel=0.01)
    assert abs(straight - rec.airspeed_mps / math.sqrt(sigma)) > 1.0


def _read(ac: ArduPlaneAircraft, name: str) -> list[object]:
    msg = tr.mav.MAVLink_param_request_read_message(1, 1, name.encode(), -1)
    return ac.handle(heard(msg), 30.0)


def test_profile_answers_parameters_as_sitl_did(rec: calibrate.Recording) -> None:
    # Every parameter both have: the same value (TKOFF_ALT was set by the recorder), type and
    # by-name index; SITL's count is its whole table, the profile's the parameters it has.
    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep=False)
    assert isinstance(ac, ArduPlaneAircraft)
    shared = set(PARAM_TYPES) & set(rec.params)
    assert {"AIRSPEED_CRUISE", "ROLL_LIMIT_DEG", "AIRSPEED_MIN", "AIRSPEED_MAX",
            "TKOFF_ALT", "FS_GCS_ENABL", "MAV_GCS_SYSID"} <= shared  # fmt: skip
    for name in sorted(shared):
        (reply,) = _read(ac, name)
        value, ptype, index, _count = rec.params[name]
        assert (tr.param_name(reply), reply.param_type, reply.param_index) == (name, ptype, index)
        assert reply.param_count == len(PARAM_TYPES)
        if name != "TKOFF_ALT":
            assert reply.param_value == value, name
    assert _read(ac, "NO_SUCH_PARAM") == []  # SITL did not answer it either


def test_integer_parameter_keeps_the_integer_part_like_sitl() -> None:
    # The recorder set TKOFF_ALT (INT16) to 100.6; SITL echoed 100. The profile does the same.
    records = [(sent, m) for _t, sent, m in read_tlog(TLOG)
               if m.get_type() in ("PARAM_SET", "PARAM_VALUE") and tr.param_name(m) == "TKOFF_ALT"]
    i = next(i for i, (sent, m) in enumerate(records)
             if sent and m.param_value != round(m.param_value))  # the fractional PARAM_SET
    set_value = records[i][1].param_value
    echo = next(m for sent, m in records[i + 1:] if not sent)  # fmt: skip
    assert set_value == pytest.approx(100.6) and echo is not None
    sc = paper_scenario().replace(fleet=FleetConfig(profile="arduplane"))
    ac = make_aircraft(1, sc.vehicles[0], sc, lockstep=False)
    (reply,) = ac.handle(heard(tr.param_set_msg(1, "TKOFF_ALT", set_value)), 30.0)
    assert (reply.param_value, reply.param_type) == (echo.param_value, echo.param_type) == (
        100.0, tr.PARAM_TYPE_INT16)  # fmt: skip


def test_trim_keeps_the_recorded_flight_and_thins_the_airspeed(tmp_path: Path) -> None:
    """The calibration tlog (ArduPlane's and PX4's): from the first PARAM_REQUEST_READ, the
    kept types only, no own HEARTBEATs, only the autopilot's inbound, every n-th VFR_HUD."""
    from muav import calibrate, px4probe
    from muav_core.mavlink import translate as tr
    from muav_core.mavlink.framing import TlogWriter
    from muav_core.mavlink.local_links import read_tlog

    def frame(msg: object, sysid: int, compid: int) -> bytes:
        return bytes(msg.pack(tr.mav.MAVLink(None, sysid, compid)))  # type: ignore[attr-defined]

    hb = tr.mav.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3)
    hud = tr.mav.MAVLink_vfr_hud_message(20.0, 22.0, 90, 50, 100.0, 0.0)
    text = tr.mav.MAVLink_statustext_message(6, b"hello")
    records = [(hb, 1, 1, False),  # before the first parameter request: dropped
               (tr.param_request_read_msg(1, "TKOFF_ALT"), 255, 190, True),
               (hb, 255, 190, True),  # our own heartbeat: dropped
               (hb, 1, 1, False), (hb, 1, 158, False),  # the payload's: dropped
               *[(hud, 1, 1, False)] * 5, (text, 1, 1, False)]
    raw = tmp_path / "raw.tlog"
    with TlogWriter(raw) as w:
        for k, (msg, sysid, compid, sent) in enumerate(records):
            w.write(k * 1000, frame(msg, sysid, compid), sent)
    n = calibrate.trim(raw, tmp_path / "a.tlog", hud_every=2)
    kept = [(m.get_type(), sent) for _t, sent, m in read_tlog(tmp_path / "a.tlog")]
    assert kept == [("PARAM_REQUEST_READ", True), ("HEARTBEAT", False),
                    ("VFR_HUD", False), ("VFR_HUD", False), ("VFR_HUD", False)]
    assert n == len(kept)
    # PX4's recording keeps STATUSTEXT too (px4probe.KEEP), the same way otherwise.
    px4probe.trim(raw, tmp_path / "p.tlog", hud_every=5)
    kept = [m.get_type() for _t, _s, m in read_tlog(tmp_path / "p.tlog")]
    assert kept == ["PARAM_REQUEST_READ", "HEARTBEAT", "VFR_HUD", "STATUSTEXT"]
