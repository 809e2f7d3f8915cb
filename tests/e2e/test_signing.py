"""MAVLink 2 signing end to end (docs/signing.md): a signed app flies a signed emulator (ArduPilot personality; the
emulated PX4 1.13 / 1.15 have no signing and refuse the key, PX4 main signs: tests/test_demo.py flies the demo
signed with it); an unsigned client gets no answer from it; MAVProxy
with the same passphrase talks to both the emulator and the app; bad key files and backends that cannot sign are
refused before anything is sent."""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path

import pytest

from sim.emulator.cli import main as emulator_main
from tests.e2e.harness import Client, Truth, app_for, read_until, start_vehicle

pytestmark = pytest.mark.e2e

PASSPHRASE = "fault-matrix-passphrase"  # one word: MAVProxy's "signing key" takes its first argument only
APP_ARGS = ("--task", "hover", "--arm", "--duration", "2", "--altitude", "1", "--set-guid-options")
DONE = "MAVProxy has read the app's parameters"


def _key(tmp_path: Path, mode: int = 0o600) -> Path:
    p = tmp_path / "signing.key"
    p.write_text(PASSPHRASE + "\n", encoding="ascii")
    os.chmod(p, mode)
    return p


async def _mavproxy(port: int, tmp_path: Path, target_component: int, passphrase: str | None,
                    needle: bytes) -> list[bytes]:
    """MAVProxy (headless) on the emulator's GCS link: ``signing key PASSPHRASE``, ``param fetch``, read until
    ``needle``; returns what it printed."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}", "--nowait",
        "--target-system", "1", "--target-component", str(target_component), cwd=str(tmp_path),
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
    seen: list[bytes] = []
    try:
        assert proc.stdin is not None
        if passphrase:
            proc.stdin.write(f"signing key {passphrase}\n".encode())
        proc.stdin.write(b"set param_ftp 0\n")  # the emulator has no MAVLink FTP: the classic parameter protocol
        proc.stdin.write(b"param fetch\n")
        await proc.stdin.drain()
        await read_until(proc, needle, seen, timeout=40.0)
    except BaseException:
        print("MAVProxy said:\n" + b"".join(seen).decode(errors="replace"))
        raise
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
    return seen


async def test_signed_app_flies_a_signed_emulator_and_mavproxy_talks_to_both(tmp_path):
    pytest.importorskip("MAVProxy", reason="MAVProxy not installed: pip install --no-deps mavproxy pynmeagps "
                                           "defusedxml")
    key = _key(tmp_path)
    async with start_vehicle("--autopilot", "ardupilot", "--signing-key", str(key),
                             "--gcs", "udpin://127.0.0.1:0") as emu:
        assert emu.ready["signing"]  # the key's fingerprint, never the key
        gcs_port = emu.ready["gcs_local_port"]
        truth = await Truth.open(emu.truth_url)
        # an unsigned client gets no answer
        plain = await Client.open(f"udpout://127.0.0.1:{gcs_port}", sysid=245, compid=190)
        with pytest.raises(TimeoutError):
            await plain.command(512, 148, timeout=2)  # REQUEST_MESSAGE AUTOPILOT_VERSION: no ACK
        plain.close()
        # MAVProxy with the passphrase: the emulator answers its parameter requests
        seen = await _mavproxy(gcs_port, tmp_path, 1, PASSPHRASE, b"Received ")
        assert any(b"parameters" in line for line in seen if b"Received " in line)
        # The flight outlasts MAVProxy's reading, then the test ends it: in lockstep a 2 s hover ended before a
        # MAVProxy starting on a loaded machine had read anything (one of three runs beside two busy loops).
        app = app_for(["--connect", emu.api_url, "--signing-key", str(key), *APP_ARGS, "--duration", "3600"],
                      tmp_path)
        flight = asyncio.ensure_future(app.run())
        while app.personality is None and not flight.done():
            await asyncio.wait([flight], timeout=0.05)
        # MAVProxy with the passphrase reads the app's 14 parameters through the signed emulator
        app_seen = await _mavproxy(gcs_port, tmp_path, 191, PASSPHRASE, b"Received 14 parameters")
        app.request_stop(DONE)
        code = await flight
        stats = await truth.stats()
        truth.close()
    assert code == 0, app.stats.exit_reason
    assert app.stats.exit_reason == DONE  # no failsafe, no refusal: it flew signed until told to stop
    assert any(b"Received 14 parameters" in line for line in app_seen)
    sg = app.stats.extra["signing"]
    assert sg["signed_ok"] > 500 and sg["dropped"] == 0  # everything from the vehicle was signed and verified
    assert stats["signing_unsigned"] >= 2  # the plain client's heartbeat-less command, twice
    assert stats["signing_signed_ok"] > 500
    assert any("MAVLink 2 signing on" in m for m in app.stats.messages)
    assert not any(PASSPHRASE in m for m in app.stats.messages)
    assert (key.parent / "signing.key.timestamp").exists()  # the app persisted its timestamp


async def test_an_unsigned_app_hears_no_signed_vehicle_it_can_use(tmp_path):
    """Against a signed emulator an app without the key still decodes the signed telemetry (signing authenticates,
    it does not encrypt) but nothing it sends is obeyed: it never gets an ACK, so it refuses to fly (exit 2)."""
    key = _key(tmp_path)
    async with start_vehicle("--autopilot", "ardupilot", "--signing-key", str(key)) as emu:
        app = app_for(["--connect", emu.api_url, *APP_ARGS], tmp_path)
        code = await app.run()
    assert code == 2, app.stats.exit_reason
    assert "GUID_OPTIONS could not be read" in app.stats.exit_reason


def test_a_key_file_others_can_read_is_refused_before_anything_is_sent(tmp_path):
    key = _key(tmp_path, 0o644)
    app = app_for(["--connect", "udpout://127.0.0.1:9", "--signing-key", str(key), *APP_ARGS], tmp_path)
    code = asyncio.run(app.run())
    assert code == 2
    assert "chmod 600" in app.stats.exit_reason and PASSPHRASE not in app.stats.exit_reason


def test_the_emulator_refuses_a_key_for_px4(tmp_path, capsys):
    key = _key(tmp_path)
    for version in ("1.13", "1.15"):
        assert emulator_main(["--px4-version", version, "--signing-key", str(key)]) == 2
        assert f"PX4 {version} has no MAVLink 2 signing" in capsys.readouterr().err
    assert emulator_main(["--autopilot", "ardupilot", "--signing-key", str(tmp_path / "none")]) == 2
    assert "signing key file" in capsys.readouterr().err
