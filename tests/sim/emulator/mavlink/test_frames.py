"""The telemetry frames packed from field values (sim/emulator/mavlink/frames.py) are the codec's own bytes."""

from __future__ import annotations

import os

import pytest
from pymavlink.generator import mavcrc

from offboard.link.mavlink import ARDUCOPTER_MODES, MavlinkCodec
from offboard.link.signing import SigningClock, SigningKey
from sim.autopilot.core import Result
from sim.emulator.mavlink.frames import FrameEncoder, x25_crc
from sim.emulator.mavlink.telemetry import _FRAMED
from tests.sim.inproc import make, rates_sp, run


def test_the_crc_is_pymavlinks_x25_on_every_length_and_byte():
    datas = [b"", bytes(range(256)), b"\xff" * 7, *(os.urandom(n) for n in range(1, 300, 7))]
    for d in datas:
        assert x25_crc(d) == mavcrc.x25crc_slow(d).crc, d.hex()


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
@pytest.mark.parametrize("dialect", ["common", "ardupilotmega"])
def test_every_streamed_message_packs_to_the_codecs_frame_and_advances_it_alike(autopilot, dialect):
    emu = make(autopilot, ideal=False)  # the realistic world: noisy estimate, the F/T sensor's stream
    run(emu, 1.0)
    run(emu, 0.5, rates_sp(0.0))
    if autopilot == "px4":
        emu.ap.switch("OFFBOARD", emu.t)
    else:
        emu.ap.switch_number(ARDUCOPTER_MODES["GUIDED_NOGPS"], emu.t)
    assert emu.ap.arm(True, False, emu.t)[0] == Result.ACCEPTED
    run(emu, 1.5, rates_sp(0.62), period=0.004)  # flying: non-zero motors, rates and accelerations
    ref, fast = MavlinkCodec(1, 1, dialect), MavlinkCodec(1, 1, dialect)
    enc = FrameEncoder(fast.module)
    tel = emu.telemetry
    built = 0
    for _ in range(3):  # the sequence number moves on alike
        for name in sorted(_FRAMED):
            c = tel.contents(name)
            msg = tel.build(ref.mav, name)
            assert (c is None) == (msg is None), name
            if c is None:
                continue
            built += 1
            # contents() draws no random number (FT_SENSOR's noise is zero here), so both see the same values
            assert enc.frame(fast, *c) == ref.encode(msg), name
    assert built >= 3 * 14
    assert fast.mav.seq == ref.mav.seq
    assert fast.stats == ref.stats


def test_a_signing_codec_gets_pymavlinks_signed_frame():
    key = SigningKey.from_passphrase("frames")
    ref, fast = MavlinkCodec(1, 1), MavlinkCodec(1, 1)
    for c in (ref, fast):
        c.enable_signing(key, SigningClock(None, wall=lambda: 1.7e9), link_id=2)  # one fixed wall clock
    args = (1234, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)
    a = FrameEncoder(fast.module).frame(fast, "attitude", args)
    b = ref.encode(ref.mav.attitude_encode(*args))
    assert a == b
    assert a[2] & 0x01 and len(a) == 10 + 28 + 2 + 13  # signed: the 13-byte signature after the CRC
    assert fast.stats == ref.stats
