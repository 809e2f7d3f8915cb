# REFERENCE ONLY -- runs only against commit 2baab2451a7e4bb74718d841bd9fb246e0a55eb8 (the pre-refactor module layout: offboard.app.FlyApp,
# offboard.mavsdk_backend.MavsdkFlyApp, tests/app/emulator_harness.py). Run it from the repository root of a
# checkout of that commit, with tests/golden/inputs/ copied into it:
#     git worktree add /tmp/old 2baab2451a7e4bb74718d841bd9fb246e0a55eb8 && cp -r tests/golden/inputs /tmp/old/tests/golden/ \
#     && cp tests/golden/tools_v0/*.py /tmp/old/golden_tools/ && cd /tmp/old && PYTHONPATH=$PWD python golden_tools/replay_old.py ...
# Not collected by pytest (tests/golden/conftest.py ignores tools_v0/).
"""Validate golden recordings by replaying them into TODAY's code (the pre-refactor module layout), no network.

For each ``*.jsonl.gz``: a fresh FlyApp / MavsdkFlyApp is built from the header's argv, what ``run()`` would set
up is set up by hand (tlog / CSV in a temporary directory, a socket-less MavlinkConnection for encoding, the
parameter server, the VehicleLink; for MAVSDK a fake Offboard plugin), the staleness deadline is replaced by a
stub (its firing is an input: "failsafe" events with source "timer" are re-applied), and then every event is
applied in order: marks to the supervisor fields, msg frames decoded with pymavlink's common dialect and passed
to ``_on_message``, MAVSDK callbacks to ``_on_*``. The local clock returns the event's recorded reads.
The setpoints are captured exactly as the recorder did and compared bit for bit.

Usage::

    cd /work/orig && PYTHONPATH=/work/orig /work/main/.venv/bin/python golden_tools/replay_old.py FILE_OR_DIR ...
        [--clock single]   # every clock read of an event returns its "local" (what a new-code replayer may do)
"""

from __future__ import annotations

import argparse
import gzip
import io
import json
import math
import struct
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path.cwd()  # the repository root of the code under test (see the note at the top)
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from offboard.setpoints import PiRateSetpoint, RateSetpointModel, ThrustModel  # noqa: E402
from record import Instrument, build_app  # noqa: E402  (also installs the ThrustModel.from_hover hook)

from offboard.tasks import HoverTask  # noqa: E402
from offboard.vehicle import ARDUPILOT, PX4  # noqa: E402


class _NoDeadline:
    """Stands in for the StalenessDeadline: a replay has no event loop timers (their firing is recorded)."""

    armed = False
    span = 0.0

    def arm(self, span: float) -> None:
        pass

    def cancel(self) -> None:
        pass


class _FakeOffboard:
    def __init__(self) -> None:
        self.calls: list[tuple[float, ...]] = []

    def set_attitude_rate(self, ar: Any) -> None:
        self.calls.append(tuple(ar))


def load(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any]]:
    with gzip.open(path, "rt", encoding="utf-8") as fh:
        evs = [json.loads(line) for line in fh]
    assert evs[0]["kind"] == "header" and evs[-1]["kind"] == "end"
    return evs[0], evs[1:-1], evs[-1]


def _tuples(x: Any) -> Any:
    return tuple(_tuples(v) for v in x) if isinstance(x, list) else x


def apply_mark(app: Any, backend: str, m: dict[str, Any]) -> None:
    """The supervisor's state at this point (the order matters: see README)."""
    o = app.opts
    assert m["dry_run"] == bool(o.dry_run)
    if m["personality"] is not None:
        app.personality = PX4 if m["personality"] == "px4" else ARDUPILOT
    if m["rate_model"] and app.rate_model is None:  # _fly step 1, right after the first heartbeat
        tr = app.cfg.airframe.rate_time_constants(app.personality.name)
        k = o.rate_integral_factor
        app.rate_model = PiRateSetpoint(RateSetpointModel(app.cfg.airframe.inertia, tr),
                                        tuple(k * x for x in tr) if k > 0 else None, 1.0 / o.rate_hz,
                                        o.rate_integral_limit)
    hover = m["thrust_model_hover"]
    if hover is not None and getattr(app, "_golden_hover", None) != hover:  # --thrust-source autopilot
        af = app.cfg.airframe
        app.thrust_model = ThrustModel.from_hover(af.mass, af.gravity, hover, af.thrust_model_factor)
        app.max_thrust = o.max_thrust_fraction * app.thrust_model.total_max
        app._golden_hover = hover
    app.home_z = m["home_z"]
    if m["task_created"] and app.task is None:
        app.task = app._make_task(app.home_z)
    if m["pre_task"] is not None and app.pre_task is None:
        p0 = _tuples(m["pre_task"]["p0"])
        app.pre_task = HoverTask(app._position_loop(), app.home_z, app.cfg.task.altitude, p0, m["pre_task"]["yaw"])
    app.phase = m["phase"]
    app.sending = m["sending"]
    app.task_started = m["task_started"]
    app.expected_mode = m["expected_mode"]
    if backend == "mavlink":
        app._armed_in_task = m["armed_in_task"]
    else:
        app._sysid = m["sysid"]


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def _same_out(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if a["type"] != b["type"] or a["sent"] != b["sent"] or len(a["values"]) != len(b["values"]):
        return False
    ta, tb = a["t"], b["t"]
    if _bits(float(ta)) != _bits(float(tb)) and not (math.isnan(ta) and math.isnan(tb)):
        return False
    for x, y in zip(a["values"], b["values"], strict=True):
        if math.isnan(x) or math.isnan(y):
            if not (math.isnan(x) and math.isnan(y)):
                return False
        elif _bits(x) != _bits(y):
            return False
    return True


def replay(path: Path, clock_mode: str = "exact") -> dict[str, Any]:
    header, events, end = load(path)
    backend = header["backend"]
    tmp = Path(tempfile.mkdtemp(prefix="golden-replay-"))
    for rel, text in header.get("files", {}).items():  # the golden inputs must be the recorded ones
        assert (ROOT / rel).read_text() == text, f"{rel} differs from the recorded input"
    inst = Instrument(backend)
    inst.check_mark = lambda: None  # marks come from the file
    reads: list[float] = []
    state = {"i": 0}

    def clock() -> float:
        i = state["i"]
        state["i"] = i + 1
        return reads[min(i, len(reads) - 1)]

    inst.replay_clock = clock
    app = build_app(backend, header["argv"], tmp, inst.clock, out=io.StringIO())
    inst.attach(app)
    app._att_deadline = _NoDeadline()
    if backend == "mavlink":
        from offboard.log import StepLog, TlogWriter
        from offboard.param_server import ParamServer
        from pymavlink.dialects.v20 import common

        from offboard.link.mavlink import MavlinkCodec, MavlinkConnection
        from offboard.vehicle import VehicleLink
        lk = app.cfg.link
        app.tlog = TlogWriter(tmp / "replay.tlog")
        app.csv = StepLog(tmp / "replay.csv")
        app.conn = MavlinkConnection(MavlinkCodec(lk.sysid, lk.compid), app._on_message)  # no socket: encode only
        app.param_server = ParamServer(app.params, app.conn.mav, lk.sysid, lk.compid)
        app.link = VehicleLink(app.conn, app.state.clock, lk.target_system, lk.target_component,
                               app._send_frame_hook, app._local)
        app.link.on_heartbeat = app._on_heartbeat
        parser = common.MAVLink(None)
        parser.robust_parsing = True
    else:
        from offboard.log import StepLog
        app.csv = StepLog(tmp / "replay.csv")
        app._offboard = _FakeOffboard()
        app._AttitudeRate = lambda *a: a
    want_outs = [e for e in events if e["kind"] == "out"]
    want_fs = [(e["reason"], e["source"]) for e in events if e["kind"] == "failsafe"]
    n_msg = n_cb = n_mark = 0
    for e in events:
        k = e["kind"]
        if k in ("msg", "cb"):
            reads[:] = e["locals"] if (clock_mode == "exact" and "locals" in e) else [e["local"]]
            state["i"] = 0
        if k == "mark":
            apply_mark(app, backend, e)
            n_mark += 1
        elif k == "msg":
            msgs = parser.parse_buffer(bytes.fromhex(e["buf"])) or []
            assert len(msgs) == 1 and msgs[0].get_type() != "BAD_DATA", f"undecodable frame {e['buf']}"
            app._on_message(msgs[0], None)
            n_msg += 1
        elif k == "cb":
            name, a = e["name"], e["args"]
            fn = getattr(app, f"_on_{name}")
            if name == "euler":
                fn(a[0], _tuples(a[1]), 0.0)
            else:
                fn(*[_tuples(x) for x in a])
            n_cb += 1
        elif k == "failsafe" and e["source"] == "timer":
            app._failsafe(e["reason"])  # the deadline fired between two events: an input of the replay
    got_outs = [e for e in inst.events if e["kind"] == "out"]
    got_fs = [(e["reason"], e["source"]) for e in inst.events if e["kind"] == "failsafe"]
    bad = [i for i, (a, b) in enumerate(zip(want_outs, got_outs, strict=False)) if not _same_out(a, b)]
    kinds: dict[str, int] = {}
    for o in want_outs:
        kinds[o["type"]] = kinds.get(o["type"], 0) + 1
    res = {"file": path.name, "events": len(events), "msg": n_msg, "cb": n_cb, "marks": n_mark,
           "outs": len(want_outs), "replayed_outs": len(got_outs), "mismatches": len(bad),
           "first_mismatch": bad[0] if bad else None, "out_kinds": kinds,
           "sent": sum(o["sent"] for o in want_outs), "failsafes": want_fs, "failsafes_ok": want_fs == got_fs,
           "nan_values": sum(1 for o in want_outs for v in o["values"] if math.isnan(v)),
           "exit": end["exit_kind"], "stop_reason": end["stop_reason"],
           "phases": app.stats.extra.get("phases", [])}
    res["ok"] = (not bad and len(want_outs) == len(got_outs) and want_fs == got_fs)
    if bad:
        i = bad[0]
        res["want"], res["got"] = want_outs[i], got_outs[i]
    if not res["ok"] and got_fs != want_fs:
        res["replayed_failsafes"] = got_fs
    return res


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--clock", choices=("exact", "single"), default="exact")
    a = ap.parse_args()
    files = sorted(p for x in a.paths for p in ([x] if x.is_file() else x.glob("*.jsonl.gz")))
    ok = True
    for f in files:
        r = replay(f, a.clock)
        ok &= r["ok"]
        print(json.dumps(r), flush=True)
    print("ALL BIT-IDENTICAL" if ok else "MISMATCH", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
