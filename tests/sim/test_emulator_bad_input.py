"""Bad input on the wire: ignored or refused (COMMAND_ACK / STATUSTEXT) and counted; never a crash, never a NaN
into the physics. One emulator takes every kind; its EMUSTATS counters and the truth prove each was handled."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.generator.mavcrc import x25crc

from tests.e2e.harness import MAV_CMD_DO_SET_MODE, Client, Truth, start_emulator

pytestmark = pytest.mark.e2e
NAN, INF = float("nan"), float("inf")


def _unknown_id_frame() -> bytes:
    payload = b"\x01\x02\x03"
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 1, 42, 1, 50001 & 0xFFFF, 50001 >> 16)
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([0]))
    return hdr + payload + struct.pack("<H", crc.crc)


async def test_bad_input_is_counted_and_harmless() -> None:
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--api", f"udpout://127.0.0.1:{c.conn.link.local_port}", "--gcs", "none",
                              "--truth", "tcpin://127.0.0.1:0", "--speedup", "4") as emu:
        tr = await Truth.open(emu.truth_url)
        raw = c.conn.link  # raw bytes from the client's own socket (the emulator's udpout accepts only it)
        try:
            await c.wait("HEARTBEAT")
            await tr.wait(lambda s: s["t"] > 0.6)
            base = await tr.stats()
            # 1) garbage datagrams, 2) a bad CRC, 3) an unknown message id
            raw.send(b"\x00garbage\xff\x13" * 5)
            raw.send(bytes(range(256)))
            good = bytearray(c.conn.codec.encode(c.mav.heartbeat_encode(6, 8, 0, 0, 4)))
            good[-2] ^= 0x55
            raw.send(bytes(good))
            raw.send(_unknown_id_frame())
            # 4) another target system / component
            c.send(c.mav.set_attitude_target_encode(0, 42, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.9))
            c.send(c.mav.command_long_encode(42, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            c.send(c.mav.set_attitude_target_encode(0, 1, 77, 128, [1, 0, 0, 0], 0, 0, 0, 0.9))
            # 5) NaN / Inf / out-of-range setpoints
            txt = c.expect("STATUSTEXT")
            c.send(c.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], NAN, 0, 0, 0.5))
            assert "NaN" in (await txt).text
            c.send(c.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, INF, 0, 0.5))
            c.send(c.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 7.0))
            c.send(c.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 99.0, 0, 0, 0.5))
            c.send(c.mav.set_attitude_target_encode(0, 1, 1, 0, [NAN, 0, 0, 0], 0, 0, 0, 0.5))
            # 6) bad commands: NaN where a value is needed, Inf, arm with param1 = 3, unknown command
            assert await c.command(400, NAN) == 2
            assert await c.command(MAV_CMD_DO_SET_MODE, 1, INF, 0) == 2
            assert await c.command(400, 3) == 2
            assert await c.command(42424) == 3
            assert await c.command(511, 9999, 1000) == 3  # a message we cannot stream
            # 7) parameters: unknown, NaN, out of range, wrong type -> refused, value unchanged
            pv = c.expect(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T")
            c.send(c.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
            c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", NAN, 9))
            assert (await pv).param_value == pytest.approx(1.0)
            c.send(c.mav.param_set_encode(1, 1, b"COM_OF_LOSS_T", 1e6, 9))
            st = None
            for _ in range(20):
                st = await tr.stats()
                if st["params_refused"] - base["params_refused"] >= 3 and st["commands_unsupported"] >= 2:
                    break
            d = {k: st[k] - base[k] for k in st}
            assert d["garbage"] >= 2 and d["bad_crc"] >= 1 and d["unknown_id"] >= 1
            assert d["other_target"] >= 2 and d["other_component"] >= 1
            assert d["setpoints_rejected"] >= 5 and d["setpoints_accepted"] == 0
            assert d["bad_command_params"] >= 3 and d["commands_unsupported"] >= 2
            assert d["params_refused"] >= 3
            # still alive, state finite, never armed by the other-target command
            t_now = tr.now()["t"]
            s = await tr.wait(lambda s: s["t"] > t_now + 0.5)
            assert all(math.isfinite(s[k]) for k in ("x", "y", "z", "vx", "vy", "vz", "qw", "p", "q", "r"))
            assert s["armed"] == 0.0
            assert emu.proc.returncode is None
        finally:
            tr.close()
            c.close()
