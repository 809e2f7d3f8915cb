"""The command line and the links: ready line, clear refusals, TCP and several clients, GCS <-> API forwarding,
--duration with the final stats (the benchmark path), world files with the ceiling, F/T sensor and wrenches."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim.emulator.bench import ROOT, run_emulator_for_stats
from sim.emulator.world import load_world
from tests.e2e.harness import Client, Truth, start_emulator

pytestmark = pytest.mark.e2e


@pytest.mark.parametrize(("args", "needle"), [
    (["--api", "udp://:14540"], "udpin://0.0.0.0:14540"),
    (["--param", "COM_OF_LOSS_T=nan"], "COM_OF_LOSS_T"),
    (["--param", "NOPE=1"], "unknown parameter"),
    (["--vehicle", "/nonexistent.toml"], "does not exist"),
    (["--fault", "api:loss=7"], "probability"),
    (["--rate", "api:ATTITUDE"], "ROLE:MSG=HZ"),
    (["--boot", "warp=1"], "unknown stage"),
    (["--speedup", "-3"], "speedup"),
])
def test_bad_command_lines_exit_2_with_a_clear_message(args: list[str], needle: str) -> None:
    p = subprocess.run([sys.executable, "-m", "sim", "--gcs", "none", *args], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, check=False)
    assert p.returncode == 2 and needle in p.stderr and "Traceback" not in p.stderr


def test_duration_exits_with_stats() -> None:
    st = run_emulator_for_stats("--speedup", "max", "--duration", "1")
    assert st["t"] == pytest.approx(1.0, abs=0.002) and st["wall_s"] > 0 and st["cpu_s"] > 0


async def test_tcp_server_link_with_two_clients_and_gcs_forwarding() -> None:
    gcs = await Client.open("udpin://127.0.0.1:0", sysid=255, compid=190)
    async with start_emulator("--api", "tcpin://127.0.0.1:0", "--gcs", f"udpout://127.0.0.1:{gcs.conn.link.local_port}",
                              "--speedup", "4", truth=False) as emu:
        port = emu.ready["api_local_port"]
        assert emu.ready["api"] == "tcpin://127.0.0.1:0" and port > 0
        a = await Client.open(f"tcpout://127.0.0.1:{port}", sysid=200, compid=191)
        b = await Client.open(f"tcpout://127.0.0.1:{port}", sysid=201, compid=191)
        try:
            for c in (a, b):
                hb = await c.wait("HEARTBEAT")
                assert hb.get_srcSystem() == 1
            assert await a.command(512, 148) == 0
            assert await b.command(512, 148) == 0
            # the GCS reaches the companion app through the vehicle, and back
            await gcs.wait("HEARTBEAT")
            got = a.expect(lambda m: m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 255)
            gcs.send(gcs.mav.statustext_encode(6, b"hello from the ground"))
            assert (await got).text == "hello from the ground"
            back = gcs.expect(lambda m: m.get_type() == "NAMED_VALUE_FLOAT" and m.get_srcSystem() == 200)
            a.send(a.mav.named_value_float_encode(0, b"app", 1.5))
            assert (await back).value == pytest.approx(1.5)
        finally:
            a.close()
            b.close()
            gcs.close()


def test_world_file_is_validated(tmp_path) -> None:
    w = tmp_path / "w.toml"
    w.write_text('[ceiling]\nheight = -1.5\nprofile = "rough"\n[tool]\noffset = [0.2, 0.0, -0.2]\n'
                 '[[wrench]]\nkind = "pulse"\nstart = 1.0\nduration = 1.0\ntorque_body = [1.0, 0.0, 0.0]\n')
    world = load_world(w)
    assert world.ceiling is not None and world.ceiling.height == -1.5 and len(world.wrench_tables) == 1
    w.write_text('[ceiling]\nprofile = "wavy"\n')
    with pytest.raises(ValueError, match="flat"):
        load_world(w)
    w.write_text("[cieling]\nheight = 1\n")
    with pytest.raises(ValueError, match="unknown section"):
        load_world(w)


async def test_ceiling_contact_reaches_the_ft_sensor(tmp_path) -> None:
    """A ceiling 1 cm below the resting tool tip (0.2 m above the CoG): FT_SENSOR (#350, body FRD, the wrench of the
    environment on the tool) shows the push down (+z) the ceiling applies, consistent with k_wall and the truth."""
    w = tmp_path / "ceiling.toml"
    w.write_text('[ceiling]\nheight = -0.19\nk_wall = 2000\nmu = 0.1\n[tool]\noffset = [0.2, 0.0, -0.2]\n')
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--api", f"udpout://127.0.0.1:{c.conn.link.local_port}", "--gcs", "none",
                              "--world", str(w), "--truth", "tcpin://127.0.0.1:0", "--speedup", "4",
                              "--ft-rate", "50") as emu:
        tr = await Truth.open(emu.truth_url)
        try:
            s = await tr.wait(lambda s: s["t"] > 1.0)
            ft = await c.wait(lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.name == "FT_SENSOR"
                              and m.time_usec > 1.0e6)
            assert ft.array_id == 1 and ft.get_srcSystem() == 1 and ft.get_srcComponent() == 158
            _fx, fy, fz, tx, ty, tz = ft.data[:6]
            assert 2.0 < fz < 25.0  # about k_wall x (1 cm less what the tilt and the floor give)
            assert abs(fy) < 1e-6 and (tx, ty, tz) == (0.0, 0.0, 0.0)
            assert s["ftz"] == pytest.approx(fz, rel=0.2)
        finally:
            tr.close()
            c.close()


@pytest.mark.parametrize("path", sorted((ROOT / "config" / "emulator").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_world_files_load(path) -> None:
    world = load_world(path)
    assert world.ceiling is not None or world.wrench_tables or world.faults


async def test_tool_wrench_is_applied_at_the_tip_and_measured(tmp_path) -> None:
    """A scripted [[tool_wrench]] (a 1 N m roll couple for 1 s): the F/T sensor reports it during the pulse and not
    outside, and the vehicle feels it (it is on the ground: the legs react, the truth tilts a little)."""
    w = tmp_path / "tool.toml"
    w.write_text('[[tool_wrench]]\nkind = "pulse"\nstart = 1.0\nduration = 1.0\ntorque_body = [1.0, 0.0, 0.0]\n')
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--api", f"udpout://127.0.0.1:{c.conn.link.local_port}", "--gcs", "none",
                              "--world", str(w), "--speedup", "4", "--ft-rate", "50", truth=False):
        try:
            def ft(pred):
                return c.wait(lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.name == "FT_SENSOR" and pred(m))
            before = await ft(lambda m: 0.5e6 < m.time_usec < 0.9e6)
            during = await ft(lambda m: 1.2e6 < m.time_usec < 1.8e6)
            after = await ft(lambda m: m.time_usec > 2.2e6)
            assert before.data[3] == 0.0 and after.data[3] == 0.0
            assert during.data[3] == pytest.approx(1.0) and during.data[:3] == [0.0, 0.0, 0.0]
        finally:
            c.close()


def test_offboard_emulate_is_the_same_entry_point() -> None:
    cmd = [sys.executable, "-m", "offboard.cli", "emulate", "--api", "udpin://127.0.0.1:0", "--gcs", "none",
           "--speedup", "max", "--duration", "0.5"]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert p.returncode == 0
    ready = [line for line in p.stdout.splitlines() if line.startswith("EMULATOR READY ")]
    assert len(ready) == 1 and '"api_local_port"' in ready[0]


async def test_udpin_api_serves_several_clients_at_once() -> None:
    async with start_emulator("--api", "udpin://127.0.0.1:0", "--gcs", "none", "--speedup", "4", truth=False) as emu:
        port = emu.ready["api_local_port"]
        clients = [await Client.open(f"udpout://127.0.0.1:{port}", sysid=210 + i) for i in range(3)]
        try:
            for c in clients:  # a udpin link answers whoever spoke to it
                c.send(c.mav.heartbeat_encode(18, 8, 0, 0, 4))
            for c in clients:
                assert (await c.wait("HEARTBEAT")).get_srcSystem() == 1
                assert await c.command(512, 148) == 0
        finally:
            for c in clients:
                c.close()
