"""The recorded PX4 Zenoh capture (tests/data/px4-zenoh/README.md): tokens, counts and raw samples."""

from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

CAPTURE = Path(__file__).resolve().parent.parent / "data" / "px4-zenoh" / "px4-zenoh-capture.json.gz"


@dataclass(frozen=True)
class RecordedSample:
    key: str
    t: float  # capture wall time [s]
    payload: bytes
    attachment: bytes


@cache
def capture() -> dict:
    with gzip.open(CAPTURE, "rt") as f:
        return json.load(f)


def token_keys() -> list[str]:
    return [t["key"] for t in capture()["tokens"]]


def samples(name: str) -> list[RecordedSample]:
    """The recorded samples of output ``/fmu/out/<name>``, in arrival order."""
    keys = [k for k in capture()["samples"] if k.split("/")[3] == name and k.split("/")[2] == "out"]
    assert len(keys) == 1, f"{name}: {keys}"
    return [
        RecordedSample(keys[0], s["t"], bytes.fromhex(s["payload_hex"]), bytes.fromhex(s["attachment_hex"]))
        for s in capture()["samples"][keys[0]]
    ]
