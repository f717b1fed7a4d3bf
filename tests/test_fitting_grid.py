"""The real-data fit in a reduced form: lip tracks of a few GRID s1 sentences, built from the shared
data with the head builder, fitted with ``python -m fitting`` for the shipped head.

The full fit (160 sentences) is the command in the README; this runs its whole path on real video.
Skipped where the shared GRID data is absent (a user's clone).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

GRID = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (GRID / "video").is_dir(), reason="the shared GRID s1 data is absent"),
]


def test_fit_on_real_grid_tracks(tmp_path):
    pytest.importorskip("dlib")
    tracks = tmp_path / "tracks"
    build = [sys.executable, "-m", "jaxtalk.capture", "build", "--grid", str(GRID), "--limit", "20",
             "--out", str(tmp_path / "head"), "--tracks", str(tracks), "-q"]  # fmt: skip
    res = subprocess.run(build, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    assert len(list(tracks.glob("*.npz"))) == 20
    out = tmp_path / "params.npz"
    cmd = [sys.executable, "-m", "fitting", "--tracks", str(tracks), "--out", str(out), "--held-out", "0.2",
           "--report", str(tmp_path / "r.json"), "--max-steps", "60"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    figures = report["held_out_figures"]
    assert len(report["fitted_on"]) == 16 and len(report["held_out"]) == 4
    # even from 16 sentences, the fit beats the uniform defaults on held-out real speech
    assert figures["fitted"]["rmse_px"] < figures["default"]["rmse_px"]
    assert figures["fitted"]["gap_correlation"] > figures["default"]["gap_correlation"]
