"""The cells of the fault matrix and where their measured outcomes go.

A cell is a fault, a task (hover or slide) and its expected outcome: **same** (the app's setpoints are bit for
bit those of the recording without the fault: a replay cell), **complete** (the flight completes within its
bounds), **abort** (the slide task aborted to its hold at a bound of its own and says which; exit code 3),
**failsafe** (the app stops commanding with a named reason, exit code 3), **yield** (the autopilot's
own offboard-loss failsafe takes the vehicle and the app yields, exit code 4, never re-engaging), or a set of
those when the fault's random draws decide between two safe outcomes (stated per cell, with why).

Every test of a cell calls :func:`record` with what it measured; when ``FAULTS_OUT`` names a folder (``make
faults``) each cell writes ``<cell id>.json`` there, and :mod:`tests.faults.report` turns them into
docs/faults.md. With pytest-xdist each worker writes its own cells' files: nothing is shared but the folder.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["FLIGHT_CELLS", "REPLAY_CELLS", "Cell", "record"]


@dataclass(frozen=True)
class Cell:
    """One cell: ``name`` of the fault, ``task``, ``kind`` (flight, replay, cycle), the fault in words, what
    must happen (``expect``: outcome names) and why."""

    name: str
    task: str
    kind: str
    fault: str
    expect: tuple[str, ...]
    why: str = ""
    spec: str = ""  # flight cells: the emulator's --fault api:SPEC

    @property
    def cut_s(self) -> float:
        """Seconds of link cut at run time (the cut cell), else 0."""
        return 2.0 if self.name == "cut2s" else 0.0

    @property
    def id(self) -> str:
        return f"{self.kind}-{self.name}-{self.task}"


_LOSS_WHY = ("the app's staleness limit is 3 periods of LOCAL_POSITION_NED (50 Hz: 60 ms), so 3 position frames "
             "lost in a row fail safe; at 10 % loss that happens in some flights and not in others (it depends on "
             "which frames the seeded draws hit, and the draws follow the order of frames, which the app's "
             "commands before lockstep engages shift)")


def _flight(name: str, spec: str, fault: str, expect: tuple[str, ...], why: str = "",
            slide_expect: tuple[str, ...] | None = None, slide_why: str = "") -> list[Cell]:
    return [Cell(name, "hover", "flight", fault, expect, why, spec),
            Cell(name, "slide", "flight", fault, slide_expect or expect, slide_why or why, spec)]


SLIDE_BOUNCES = (
    "the added delay (40 ms round trip at 20 ms each way) comes into the thrust-axis damping of the stiff contact "
    "(2000 N/m on the 1 kg body: ~44 rad/s, damping ratio ~0.1) past its phase margin: the tip bounces on the "
    "ceiling, the contact torque pitches the compliant body nose down under the push thrust and it runs off in x; "
    "the task aborts to its hold at the x-speed bound (0.5 m/s, filtered 0.3 s), which it applies in every phase "
    "in contact")


FLIGHT_CELLS: list[Cell] = [
    *_flight("baseline", "", "none (the reference flight)", ("complete",)),
    *_flight("loss10", "loss=0.1", "10 % of datagrams lost, both directions", ("complete", "failsafe"), _LOSS_WHY),
    *_flight("loss30", "loss=0.3", "30 % of datagrams lost, both directions", ("failsafe", "refused"),
             "3 lost position frames in a row come within a second; refused: the engagement commands got no "
             "answer in time (exit 2 before anything was commanded)"),
    *_flight("loss50", "loss=0.5", "50 % of datagrams lost, both directions", ("failsafe", "refused"),
             "as 30 %, sooner"),
    *_flight("latency20", "latency=0.02", "20 ms added each way", ("complete",), slide_expect=("abort",),
             slide_why=SLIDE_BOUNCES),
    *_flight("latency50", "latency=0.05", "50 ms added each way", ("complete",), slide_expect=("abort",),
             slide_why=SLIDE_BOUNCES),
    *_flight("latency100", "latency=0.1", "100 ms added each way", ("complete",),
             slide_expect=("abort", "failsafe"),
             slide_why="200 ms round trip while pushing on the ceiling: as at 20 ms, sooner; the tilt guard "
                       "(1.5 x --max-tilt) may fail safe before the x-speed bound aborts"),
    *_flight("jitter", "jitter=0.02,inorder=1", "0..20 ms uniform extra delay each way, order kept",
             ("complete",), slide_expect=("abort",), slide_why=SLIDE_BOUNCES),
    *_flight("duplication", "dup=0.2", "20 % of datagrams delivered twice", ("complete",)),
    *_flight("reordering", "reorder=0.1", "10 % of datagrams held back 20 ms (overtaken by later ones)",
             ("complete",), "an overtaken ATTITUDE gets no cycle (no control on old data) and, in lockstep, the app's "
             "no-op answer; overtaken position and sensor samples are dropped (counted in telemetry_reordered)"),
    *_flight("cut2s", "", "the link cut both ways for 2 s once the hover holds / the slide slides (the truth "
                          "link's cut command)", ("yield", "failsafe"),
             "nothing stale is ever commanded: the app fails safe at the first sample after the cut (its position "
             "is then 2 s old; in lockstep the emulator runs through the cut faster than the app's 0.5 s lost-link "
             "limit of local time, which on a real link fires first), or PX4's offboard-loss failsafe (1 s) has "
             "switched to Hold and the app yields; it never re-engages"),
]

_SAME = ("same",)
REPLAY_CELLS: list[Cell] = [
    Cell(n, task, "replay", f, e, w) for task in ("hover", "slide") for n, f, e, w in (
        ("garbage", "a datagram of random bytes (with 0xFD start markers) after every 7th frame", _SAME, ""),
        ("bad-crc", "a copy of every 5th frame with one payload byte changed (CRC mismatch)", _SAME, ""),
        ("foreign-telemetry", "system 2 (another vehicle, through the router) sends ATTITUDE, LOCAL_POSITION_NED, "
         "EXTENDED_SYS_STATE, HOME_POSITION and the motor outputs, ahead in time, after every 3rd frame", _SAME, ""),
        ("same-ids-other-peer", "a second autopilot with the same system 1 / component 1 on another host sends "
         "the same telemetry after every 3rd frame", _SAME, ""),
        ("foreign-heartbeats", "heartbeats in another mode: system 2 armed in POSCTL, system 1 / component 1 "
         "from another host in Hold, system 1 / component 2", _SAME, ""),
        ("foreign-sensor", "FT_SENSOR readings of 30 N from (1, 159), (3, 158) and from (1, 158) on another host",
         _SAME, ""),
        ("foreign-commands", "a rogue ground station (system 7) sends the app PARAM_SETs, DO_SET_MODE, "
         "SET_ATTITUDE_TARGET and TIMESYNC requests", _SAME, ""),
        ("signed", "signing on both sides, nothing injected (the reference of the signing cells)", _SAME, ""),
        ("unsigned", "signing on: unsigned telemetry and heartbeats with the vehicle's ids", _SAME, ""),
        ("bad-signature", "signing on: telemetry with the vehicle's ids signed with another key", _SAME, ""),
        ("replayed", "signing on: genuine signed frames from the first seconds sent again later", _SAME, ""),
        ("future-timestamp", "signing on: a copy of a genuine frame with its timestamp 11.6 days ahead (so its "
         "signature fails) before every 50th frame; pymavlink's own check would lock the app out", _SAME, ""),
        ("reboot", "the vehicle's time_boot_ms goes back to 0.5 s in the hold (a reboot)", ("failsafe",),
         "a vehicle that rebooted in flight is not trusted again: fail safe, no re-engagement"),
    )
]


def record(cell: Cell, outcome: str, ok: bool, **measured: Any) -> None:
    """Keep the measured outcome of ``cell`` (see the module docstring); figures rounded for the table."""
    out = os.environ.get("FAULTS_OUT")
    if not out:
        return
    doc = {**asdict(cell), "id": cell.id, "outcome": outcome, "ok": ok,
           "measured": {k: _round(v) for k, v in measured.items()}}
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    (path / f"{cell.id}.json").write_text(json.dumps(doc, indent=1, default=str) + "\n")


def _round(v: Any) -> Any:
    if isinstance(v, float) and math.isfinite(v):
        return round(v, 4)
    if isinstance(v, dict):
        return {k: _round(x) for k, x in v.items()}
    return v
