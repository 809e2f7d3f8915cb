"""The replay cells of the fault matrix (:data:`tests.faults.cells.REPLAY_CELLS`): hostile traffic injected into a
recorded hover and slide, through the app's real receive path (:mod:`tests.faults.replays`).

Each asserts: no crash; no non-finite setpoint; its expected outcome (bit for bit the recorded setpoints, or the
reboot failsafe with nothing sent after it); no CycleRecord input from an injected source; the summary counts
what was refused.
"""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import pytest

from offboard.link.mavlink import px4_custom_mode
from offboard.link.signing import SigningKey
from tests.faults.cells import REPLAY_CELLS, Cell, record
from tests.faults.replays import (
    OTHER_PEER,
    VEHICLE_PEER,
    Forger,
    Injector,
    bad_crc,
    every,
    garbage,
    last_setpoint_time,
    replay,
    signing_timestamp,
    with_timestamp,
)
from tests.golden.test_golden import mavlink_differs

KEY = SigningKey.from_passphrase("idapbc fault matrix")
OTHER_KEY = SigningKey.from_passphrase("not the vehicle's key")
VEHICLE = (1, 1)
BOUND = "system 1 component 1 at -"


def _ahead(msg: Any) -> int:
    t = getattr(msg, "time_boot_ms", None)
    return (int(t) if t is not None else 0) + 50


def _injector(name: str, task: str) -> tuple[Injector | None, SigningKey | None, set[tuple[int, int]]]:
    """The cell's injector, the signing key (None: no signing), and the (system, component)s it forges as."""
    rng = random.Random(13)
    f = Forger()
    if name == "garbage":
        return every(7, lambda m, fr: [(garbage(rng), VEHICLE_PEER)]), None, set()
    if name == "bad-crc":
        return every(5, lambda m, fr: [(bad_crc(fr, rng), VEHICLE_PEER)]), None, set()
    if name == "foreign-telemetry":
        return every(3, lambda m, fr: [(x, VEHICLE_PEER) for x in f.telemetry(2, 1, _ahead(m))]), None, {(2, 1)}
    if name == "same-ids-other-peer":
        return every(3, lambda m, fr: [(x, OTHER_PEER) for x in f.telemetry(*VEHICLE, _ahead(m))]), None, set()
    if name == "foreign-heartbeats":
        return every(20, lambda m, fr: [
            (f.heartbeat(2, 1, px4_custom_mode("POSCTL")), VEHICLE_PEER),
            (f.heartbeat(1, 1, px4_custom_mode("AUTO.LOITER")), OTHER_PEER),
            (f.heartbeat(1, 2, px4_custom_mode("AUTO.LOITER")), VEHICLE_PEER)]), None, {(2, 1), (1, 2)}
    if name == "foreign-sensor":
        return every(4, lambda m, fr: [
            (f.sensor(1, 159, 0), VEHICLE_PEER), (f.sensor(3, 158, 0), VEHICLE_PEER),
            (f.sensor(1, 158, 0), OTHER_PEER)]), None, {(1, 159), (3, 158)}
    if name == "foreign-commands":
        return every(10, lambda m, fr: [(x, VEHICLE_PEER) for x in f.commands(7, 190)]), None, {(7, 190)}
    if name == "signed":
        return None, KEY, set()
    if name == "unsigned":
        return every(3, lambda m, fr: [(x, VEHICLE_PEER) for x in [*f.telemetry(*VEHICLE, _ahead(m)),
                                                                   f.heartbeat(1, 1, 0)]]), KEY, set()
    if name == "bad-signature":
        g = Forger(OTHER_KEY)
        return every(3, lambda m, fr: [(x, VEHICLE_PEER) for x in [*g.telemetry(*VEHICLE, _ahead(m)),
                                                                   g.heartbeat(1, 1, 0)]]), KEY, set()
    if name == "replayed":
        early: list[bytes] = []

        def replayed(k: int, m: Any, fr: bytes, local: float) -> list[tuple[bytes, Any]]:
            if len(early) < 400 and m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"):
                early.append(fr)
                return []
            return [(early[k % len(early)], VEHICLE_PEER)] if k % 2 == 0 and early else []
        return replayed, KEY, set()
    if name == "future-timestamp":
        return every(50, lambda m, fr: [(with_timestamp(fr, signing_timestamp(fr) + 10 ** 11), VEHICLE_PEER)]), \
            KEY, set()
    if name == "reboot":  # 0.5 s before the recording's last setpoint: the task is flying
        at = last_setpoint_time(task) - 0.5
        done: list[bool] = []

        def reboot(k: int, m: Any, fr: bytes, local: float) -> list[tuple[bytes, Any]]:
            if done or m.get_type() != "ATTITUDE" or m.time_boot_ms * 1e-3 < at:
                return []
            done.append(True)
            c = f.codec(*VEHICLE)
            return [(c.encode(c.mav.attitude_encode(500, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)), VEHICLE_PEER)]
        return reboot, None, set()
    raise AssertionError(f"no injector for cell {name}")


@pytest.mark.parametrize("cell", REPLAY_CELLS, ids=lambda c: c.id)
def test_replay_cell(cell: Cell, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    inject, key, forged = _injector(cell.name, cell.task)
    res = replay(tmp_path, cell.task, inject, key, monkeypatch)
    s = res.summary
    nonfinite = sum(not all(math.isfinite(v) for v in o.values) for o in res.outs)
    assert nonfinite == 0
    bind = s["binding"]
    assert bind["bound"] == BOUND
    used_forged = {(a, b) for a, b, _ in res.sources} & forged
    assert not used_forged, f"CycleRecords hold inputs from {used_forged}"
    assert {(a, b) for a, b, _ in res.sources} <= {(1, 1), (1, 158)}
    codec, signing = s["codec"], s.get("signing", {})
    measured = {"setpoints": len(res.outs), "mismatches": res.mismatches, "injected": res.injected,
                "refused": bind["refused_total"], "codec_garbage": codec["garbage"], "codec_bad_crc": codec["bad_crc"],
                "signing_dropped": signing.get("dropped", 0), "param_sets_refused": sum(s.get("param_sets_refused",
                                                                                            {}).values())}
    for k in ("unsigned", "bad_signature", "replayed", "stale_stream"):
        if signing.get(k):
            measured[f"signing_{k}"] = signing[k]
    if cell.name == "reboot":
        assert res.failsafes and "clock went back" in res.failsafes[0], res.failsafes
        n = len(res.outs)  # nothing is sent after the failsafe; every setpoint before it is the recorded one
        assert 0 < n < len(res.want_outs)
        assert not any(mavlink_differs(g, w) for g, w in zip(res.outs, res.want_outs[:n], strict=True))
        del measured["mismatches"]  # fewer setpoints by design: the ones before the failsafe are all the recording's
        measured["setpoints_not_sent"] = len(res.want_outs) - n
        record(cell, "failsafe", True, reason=res.failsafes[0], **measured)
        return
    assert res.failsafes == res.want_failsafes
    assert res.mismatches == 0, f"{res.mismatches} setpoints differ from the recording"
    if cell.name not in ("signed",):
        assert res.injected > 0
    expected_counter = {
        "garbage": codec["garbage"], "bad-crc": codec["bad_crc"], "foreign-telemetry": bind["refused"].get("2/1"),
        "same-ids-other-peer": bind["refused"].get("1/1"), "foreign-heartbeats": bind["refused"].get("2/1"),
        "foreign-sensor": bind["refused"].get("1/159"), "foreign-commands": bind["refused"].get("7/190"),
        "signed": 1, "unsigned": signing.get("unsigned"), "bad-signature": signing.get("bad_signature"),
        "replayed": signing.get("replayed"), "future-timestamp": signing.get("bad_signature"),
    }[cell.name]
    assert expected_counter, f"the summary does not count the refused traffic of {cell.name}: {s}"
    if cell.name == "foreign-commands":
        assert s["param_sets_refused"] == {"7/190": res.injected // 5 * 2}  # 2 PARAM_SETs in each 5 frames
    if key is not None:
        assert signing["signed_ok"] > 1000  # the genuine frames kept coming in: not locked out
    if cell.name == "signed":
        assert signing["dropped"] == 0
    record(cell, "same", True, **measured)
