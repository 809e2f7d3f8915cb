"""The telemetry built from field values (Telemetry.contents, sim/emulator/mavlink/frames.py) gives the frames the
message builders (Telemetry.build) give, through pymavlink's codec."""

from __future__ import annotations

import pytest

from offboard.link.mavlink import ARDUCOPTER_MODES, MavlinkCodec
from sim.autopilot.core import Result
from sim.emulator.mavlink.frames import FrameEncoder
from sim.emulator.mavlink.telemetry import _FRAMED
from tests.sim.inproc import make, rates_sp, run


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
