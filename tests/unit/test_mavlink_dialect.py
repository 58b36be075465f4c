"""The generated dialect: cached outside site-packages, registered for mavutil, ids private."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from pymavlink import mavutil

from muav_core.mavlink import dialect


def test_generates_into_user_cache_not_site_packages(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    path = dialect.module_path()
    assert path.exists()
    assert path.is_relative_to(tmp_path / "muav")
    assert "site-packages" not in str(path)
    # Includes resolve relative to the XML, so pymavlink's XMLs sit beside ours.
    assert (path.parent / "ardupilotmega.xml").exists()
    assert (path.parent / "muav.xml").read_bytes() == dialect.xml_path().read_bytes()
    assert "MUAV_RADAR_MEASUREMENT" in path.read_text()


def test_cache_key_follows_the_xml(tmp_path: Path, monkeypatch) -> None:
    key = dialect.cache_key()
    changed = tmp_path / "muav.xml"
    shutil.copyfile(dialect.xml_path(), changed)
    changed.write_text(changed.read_text().replace("Flags.", "Flag bits."))
    monkeypatch.setattr(dialect, "xml_path", lambda: changed)
    assert dialect.cache_key() != key


def test_registered_for_mavutil() -> None:
    mod = dialect.load()
    assert dialect.load() is mod  # idempotent
    try:
        conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="muav")
        try:
            assert mavutil.mavlink is mod
            assert conn.mav.__class__ is mod.MAVLink
        finally:
            conn.close()
    finally:
        mavutil.set_dialect("ardupilotmega")


def test_private_ids_and_double_fields() -> None:
    mod = dialect.load()
    assert mod.MAVLINK_MSG_ID_MUAV_RADAR_MEASUREMENT == dialect.MSG_ID_RADAR >= 61000
    assert mod.MAVLINK_MSG_ID_MUAV_STEP == dialect.MSG_ID_STEP >= 61001
    cls = mod.MAVLink_muav_radar_measurement_message
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    for name in ("delay", "doppler", "carrier_freq", "rx_north", "rx_east", "rx_vn", "rx_ve"):
        assert types[name] == "double", name
    assert types["time_usec"] == "uint64_t"
    # ArduPlane's modes and the heading command come along through the include.
    assert mod.PLANE_MODE_GUIDED == 15
    assert mod.MAV_CMD_GUIDED_CHANGE_HEADING == 43002


def test_receiver_without_our_dialect_sees_unknown() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as apm

    mod = dialect.load()
    tx = mod.MAVLink(None, 1, 1)
    msg = mod.MAVLink_muav_step_message(time_usec=5, target_system=1, target_component=1,
                                        n_commands=1)
    buf = msg.pack(tx)
    rx = apm.MAVLink(None)
    rx.robust_parsing = True
    got = rx.parse_buffer(buf)
    assert got is not None and got[0].get_type() == "UNKNOWN_61001"


def test_standalone_xml_for_mavsdk() -> None:
    text = dialect.standalone_xml()
    assert "<include>" not in text
    root = ET.fromstring(text)
    names = {m.get("name") for m in root.iter("message")}
    assert names == {"MUAV_RADAR_MEASUREMENT", "MUAV_STEP"}


def test_module_main(capsys: pytest.CaptureFixture[str]) -> None:
    assert dialect._main(["path"]) == 0
    assert capsys.readouterr().out.strip().endswith("muav.py")
    assert dialect._main([]) == 2
