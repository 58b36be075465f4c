"""Re-record the calibration flight on real ArduPlane SITL and score the profile against it.

``python -m muav.calibrate record`` starts SITL in a loopback-only network
namespace of its own, flies the bring-up and the heading sequence at 10x (about a
minute of wall time) and writes the tlog; the calibrated ``arduplane`` profile must
then fly it within the same 2 deg RMS as the shipped recording
(``tests/unit/test_calibration.py``). Skipped where the SITL binary or ``unshare``
is absent (a fresh clone), with the reason.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from muav import calibrate
from tests.sitl_helpers import require_sitl

pytestmark = pytest.mark.slow


def test_recorded_sitl_flight_matches_the_calibrated_profile(tmp_path: Path) -> None:
    binary = require_sitl()  # skips, saying why, where there is none (fails in CI)
    out = tmp_path / "steps.tlog"
    proc = subprocess.run(
        [sys.executable, "-m", "muav.calibrate", "record", "--binary", str(binary),
         "--out", str(out), "--speedup", "10"],
        capture_output=True, text=True, timeout=400, cwd=calibrate.REPO,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert out.stat().st_size < 500_000
    rec = calibrate.load_recording(out)
    assert len(rec.commands) == len(calibrate.SEQUENCE)
    assert rec.params["AIRSPEED_CRUISE"][:3] == (22.0, 9, 65535)
    assert rec.params["ROLL_LIMIT_DEG"][:3] == (65.0, 9, 65535)
    model, speed = calibrate.profile_model(rec.alt_amsl_m)
    new = calibrate.score(rec, model, speed)
    old = calibrate.score(rec, calibrate.PAPER_MODEL, calibrate.PAPER_SPEED_MPS)
    assert new.heading_rms_deg < 2.0 < old.heading_rms_deg
    assert abs(new.speed_error_mps) < 0.5
