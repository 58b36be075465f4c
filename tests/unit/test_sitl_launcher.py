"""``muav sitl``'s plan: one instance per aircraft, home at its position, the SITL ports."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from muav.sitl import SitlError, SitlTeam, find_binary, find_defaults, plan_instances
from muav_core.config import ConfigError
from muav_core.geometry import geodetic_to_ned
from muav_core.sources import load_scenario

REPO = Path(__file__).resolve().parents[2]


def test_each_instance_takes_off_from_its_vehicle_with_its_own_ports(tmp_path: Path) -> None:
    sc = load_scenario(str(REPO / "scenarios" / "sitl-pair.toml"))
    insts = plan_instances(sc, tmp_path)
    assert [(i.index, i.sysid) for i in insts] == [(0, 1), (1, 2)]
    assert [i.gcs_url for i in insts] == ["tcp:127.0.0.1:5760", "tcp:127.0.0.1:5770"]
    assert [i.payload_url for i in insts] == ["tcp:127.0.0.1:5762", "tcp:127.0.0.1:5772"]
    for inst, v in zip(insts, sc.vehicles, strict=True):
        lat, lon, alt, hdg = inst.home
        n, e, _d = geodetic_to_ned(lat, lon, alt, sc.base.origin)
        assert math.hypot(n - v.north_m, e - v.east_m) < 0.01  # within a centimetre
        assert alt == sc.base.alt_m and hdg == v.heading_deg
        assert inst.workdir == tmp_path / f"i{inst.index}"
    cmd = SitlTeam(insts, Path("/bin/arduplane"), Path("/p.parm"), 10).command(insts[1])
    assert cmd[cmd.index("-I1") + 1 : cmd.index("-I1") + 3] == ["--sysid", "2"]
    assert cmd[cmd.index("--home") + 1] == insts[1].home_arg and cmd[-1] == "-w"
    with pytest.raises(ConfigError, match="--count must be 1..2"):
        plan_instances(sc, tmp_path, count=3)


def test_a_missing_binary_or_defaults_file_says_where_to_look(tmp_path: Path) -> None:
    with pytest.raises(SitlError, match="not an executable file"):
        find_binary(str(tmp_path / "arduplane"))
    exe = tmp_path / "arduplane"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    assert find_binary(str(exe)) == exe.resolve()
    with pytest.raises(SitlError, match="plane.parm"):
        find_defaults(None, exe)
    (tmp_path / "plane.parm").write_text("")
    assert find_defaults(None, exe) == (tmp_path / "plane.parm").resolve()
