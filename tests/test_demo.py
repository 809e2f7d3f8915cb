"""`make demo`'s flight part: the emulator and the app as separate processes, hover then slide, plots written."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.e2e


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def test_demo_flies_hover_then_slide_signed_and_plots(tmp_path):
    """The demo's flights, signed end to end (the unsigned flight is every other e2e test's): the emulator's PX4
    main personality and the app share one MAVLink 2 key; everything the app used was signed and verified."""
    key = tmp_path / "demo.key"
    key.write_text("demo-passphrase\n")
    key.chmod(0o600)
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "demo", "--no-scenarios", "--speedup", "20",
                          "--signing-key", str(key), "--out", str(tmp_path)], cwd=ROOT, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "hover: exit code 0" in out.stdout and "duration 10 s reached" in out.stdout
    assert "slide: exit code 0" in out.stdout and "task slide: complete" in out.stdout
    for name in ("hover", "slide"):
        sg = json.loads((tmp_path / name / "summary.json").read_text())["signing"]
        assert sg["signed_ok"] > 1000 and sg["dropped"] == 0, sg
    assert "demo-passphrase" not in out.stdout + out.stderr
    for name in ("hover", "slide"):
        pngs = list((tmp_path / name).glob("*.png"))
        assert len(pngs) == 1
        w, h = _png_size(pngs[0])
        assert w >= 800 and h >= 600
        assert list((tmp_path / name).glob("*.tlog")) and list((tmp_path / name).glob("*.csv"))


def test_demo_refuses_a_bad_speedup():
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "demo", "--speedup", "500"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--speedup must be between" in out.stderr
