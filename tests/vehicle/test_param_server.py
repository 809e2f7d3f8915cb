"""The parameter protocol of the app's component (offboard/param_server.py), against real pymavlink frames.

A "ground station" codec (255, 190) encodes each request; the app's codec (1, 191) decodes it as the app would
receive it; the replies are encoded by the app's codec and decoded by the ground station's, so every field is
checked as it crosses the wire.
"""

from __future__ import annotations

import math
import struct

import pytest

from offboard.flight.reconfigure import PARAM_NAMES, DesiredParamTable, FlightParams
from offboard.link.mavlink import MavlinkCodec
from offboard.physics import DesiredPhysics, VehicleParams
from offboard.physics.params import ParameterError
from offboard.vehicle.param_server import (
    MAV_PARAM_TYPE_REAL32,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MAX_TEXT,
    ParamServer,
    statustext_messages,
)

VP = VehicleParams(1.0, (0.025, 0.025, 0.03))
D0 = DesiredPhysics(1.0, (1, 1, 1), (16, 16, 4), 2.0, (8, 8, 4), (0.0, 0.0, 0.0))
APP, GCS = (1, 191), (255, 190)


class Bench:
    """A ParamServer with a FlightParams table whose apply / heading hooks record what the app would do."""

    def __init__(self, refuse_apply: str = "") -> None:
        self.applied: list[DesiredPhysics] = []
        self.heading = 0.3
        self.refuse_apply = refuse_apply
        self.params = FlightParams(DesiredParamTable(VP, D0), self._apply, lambda: (0.01, -0.02, 0.3),
                                   lambda: self.heading, self._set_heading)
        self.app = MavlinkCodec(*APP)
        self.gcs = MavlinkCodec(*GCS)
        self.server = ParamServer(self.params, self.app.mav, *APP)

    def _apply(self, d: DesiredPhysics) -> None:
        if self.refuse_apply:
            raise ParameterError(self.refuse_apply)
        self.applied.append(d)

    def _set_heading(self, yaw: float) -> str:
        self.heading = yaw
        return ""

    def ask(self, msg):
        """Send ``msg`` from the GCS; returns (reply, the replies as the GCS decodes them)."""
        (received,) = self.app.decode(self.gcs.encode(msg))
        reply = self.server.handle(received)
        if reply is None:
            return None, []
        out = []
        for m in reply.messages:
            out += self.gcs.decode(self.app.encode(m))
        return reply, out

    def set(self, name: str, value: float, ptype: int = MAV_PARAM_TYPE_REAL32, target=APP):
        return self.ask(self.gcs.mav.param_set_encode(*target, name.encode(), value, ptype))


def _values(msgs):
    return [m for m in msgs if m.get_type() == "PARAM_VALUE"]


def _texts(msgs):
    return [m for m in msgs if m.get_type() == "STATUSTEXT"]


def test_request_list_sends_every_parameter_with_count_and_index():
    b = Bench()
    _, out = b.ask(b.gcs.mav.param_request_list_encode(*APP))
    vals = _values(out)
    assert [m.param_id for m in vals] == list(PARAM_NAMES)
    assert [m.param_index for m in vals] == list(range(len(PARAM_NAMES)))
    assert all(m.param_count == len(PARAM_NAMES) == 14 for m in vals)
    assert all(m.param_type == MAV_PARAM_TYPE_REAL32 for m in vals)
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 191 for m in vals)
    got = {m.param_id: m.param_value for m in vals}
    assert got["IDA_MASS"] == 1.0 and got["IDA_KP_Y"] == 4.0 and got["IDA_KT"] == 2.0
    assert got["IDA_ATT_R"] == pytest.approx(0.01) and got["IDA_ATT_P"] == pytest.approx(-0.02)
    assert got["IDA_ATT_Y"] == pytest.approx(0.3)  # the heading the task holds


def test_param_id_is_nul_padded_to_16_bytes_on_the_wire():
    b = Bench()
    frame = b.app.encode(b.server.handle(b.app.decode(b.gcs.encode(
        b.gcs.mav.param_request_read_encode(*APP, b"IDA_KT", -1)))[0]).messages[0])
    payload = frame[10:10 + frame[1]]
    value, count, index = struct.unpack("<fHH", payload[:8])
    assert payload[8:24] == b"IDA_KT".ljust(16, b"\x00") and payload[24] == MAV_PARAM_TYPE_REAL32
    assert (value, count, index) == (2.0, 14, PARAM_NAMES.index("IDA_KT"))


def test_request_read_by_id_and_by_index():
    b = Bench()
    _, out = b.ask(b.gcs.mav.param_request_read_encode(*APP, b"IDA_N_YY", -1))
    (v,) = out
    assert (v.param_id, v.param_value, v.param_index) == ("IDA_N_YY", 1.0, PARAM_NAMES.index("IDA_N_YY"))
    # index >= 0: the id is ignored (common.xml)
    _, out = b.ask(b.gcs.mav.param_request_read_encode(*APP, b"IDA_MASS", PARAM_NAMES.index("IDA_KR_P")))
    (v,) = out
    assert (v.param_id, v.param_value) == ("IDA_KR_P", 8.0)


@pytest.mark.parametrize(("pid", "index", "needle"), [(b"NOPE", -1, "unknown param: NOPE"),
                                                      (b"", 14, "unknown param index 14")])
def test_unknown_read_gets_only_a_statustext(pid, index, needle):
    b = Bench()
    _, out = b.ask(b.gcs.mav.param_request_read_encode(*APP, pid, index))
    assert not _values(out)
    (t,) = _texts(out)
    assert needle in t.text and t.severity == MAV_SEVERITY_INFO


@pytest.mark.parametrize("target", [(1, 1), (2, 191), (0, 0), (1, 192)])
def test_requests_for_someone_else_are_ignored(target):
    b = Bench()
    for msg in (b.gcs.mav.param_request_list_encode(*target),
                b.gcs.mav.param_request_read_encode(*target, b"IDA_MASS", -1),
                b.gcs.mav.param_set_encode(*target, b"IDA_MASS", 0.5, MAV_PARAM_TYPE_REAL32)):
        reply, out = b.ask(msg)
        assert reply is None and out == []
    assert b.server.ignored == 3 and b.params.value("IDA_MASS") == 1.0 and not b.applied


def test_broadcast_component_is_answered():
    b = Bench()
    _, out = b.ask(b.gcs.mav.param_request_list_encode(1, 0))
    assert len(_values(out)) == 14
    reply, out = b.set("IDA_MASS", 0.5, target=(1, 0))
    assert reply.result.accepted and _values(out)[0].param_value == 0.5


def test_other_messages_are_not_parameter_requests():
    b = Bench()
    (hb,) = b.app.decode(b.gcs.encode(b.gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)))
    assert b.server.handle(hb) is None and not ParamServer.wants(hb)


def test_accepted_set_is_applied_and_echoed():
    b = Bench()
    reply, out = b.set("IDA_MASS", 0.5)
    (v,) = out
    assert (v.param_id, v.param_value, v.param_count, v.param_index) == ("IDA_MASS", 0.5, 14, 0)
    assert reply.result.accepted and b.applied[-1].mass == 0.5 and b.params.desired.mass == 0.5
    for name, value in (("IDA_KR_R", 13.856406), ("IDA_N_XX", 3.0)):
        reply, out = b.set(name, value)
        assert reply.result.accepted and _values(out)[0].param_value == pytest.approx(value, rel=1e-7)
    assert b.applied[-1].inertia[0][0] == 3.0 and b.applied[-1].damping_rot[0][0] == pytest.approx(13.856406)
    assert b.applied[-1].inertia[1][1] == 1.0 and not _texts(out)


@pytest.mark.parametrize(
    ("name", "value", "ptype", "needle", "old"),
    [
        ("IDA_MASS", -1.0, MAV_PARAM_TYPE_REAL32, "desired mass m_d", 1.0),
        ("IDA_N_XX", 20.0, MAV_PARAM_TYPE_REAL32, "eq. 36", 1.0),
        ("IDA_KT", math.nan, MAV_PARAM_TYPE_REAL32, "finite", 2.0),
        ("IDA_KP_R", math.inf, MAV_PARAM_TYPE_REAL32, "finite", 16.0),
        ("IDA_MASS", 2.0, 6, "param_type 6", 1.0),  # INT32
        ("IDA_ATT_R", 0.1, MAV_PARAM_TYPE_REAL32, "read-only", 0.01),
    ],
)
def test_refused_set_echoes_the_unchanged_value_and_says_why(name, value, ptype, needle, old):
    b = Bench()
    reply, out = b.set(name, value, ptype)
    (v,) = _values(out)
    assert v.param_id == name and v.param_value == pytest.approx(old) and math.isfinite(v.param_value)
    assert v.param_index == PARAM_NAMES.index(name) and v.param_count == 14
    texts = _texts(out)
    assert texts and all(t.severity == MAV_SEVERITY_WARNING for t in texts)
    assert needle in "".join(t.text for t in texts) and not reply.result.accepted
    assert b.params.desired == D0 and not b.applied
    assert out[0].get_type() == "PARAM_VALUE"  # the echo first, then the reason


def test_unknown_set_gets_only_a_statustext():
    b = Bench()
    reply, out = b.set("IDA_FOO", 1.0)
    assert not _values(out) and "unknown param: IDA_FOO" in _texts(out)[0].text and reply.result is None


def test_refusal_by_the_app_keeps_the_old_body():
    b = Bench(refuse_apply="vehicle not ready")
    reply, out = b.set("IDA_MASS", 0.5)
    assert not reply.result.accepted and _values(out)[0].param_value == 1.0
    assert "vehicle not ready" in "".join(t.text for t in _texts(out)) and b.params.desired == D0


def test_heading_set_wraps_and_is_echoed():
    b = Bench()
    reply, out = b.set("IDA_ATT_Y", 3.5)
    assert reply.result.accepted and b.heading == pytest.approx(3.5 - 2 * math.pi)
    assert _values(out)[0].param_value == pytest.approx(3.5 - 2 * math.pi, abs=1e-6) and not b.applied


def _reassemble(msgs) -> str:
    return "".join(m.text for m in sorted(msgs, key=lambda m: m.chunk_seq))


@pytest.mark.parametrize("n", [10, 50, 51, 100, 149, 250])
def test_statustext_chunks_reassemble(n):
    app, gcs = MavlinkCodec(*APP), MavlinkCodec(*GCS)
    text = "".join(chr(ord("a") + i % 26) for i in range(n))
    msgs = [gcs.decode(app.encode(m))[0] for m in statustext_messages(app.mav, MAV_SEVERITY_WARNING, text, 7)]
    assert _reassemble(msgs) == text
    if n <= 50:
        assert len(msgs) == 1 and msgs[0].id == 0
    else:
        assert {m.id for m in msgs} == {7} and [m.chunk_seq for m in msgs] == list(range(len(msgs)))
        assert len(msgs[-1].text) < 50  # the NUL that ends the sequence is in the last chunk
        assert len(msgs) == n // 50 + 1


def test_statustext_is_cut_to_max_text():
    app = MavlinkCodec(*APP)
    msgs = statustext_messages(app.mav, MAV_SEVERITY_WARNING, "x" * 1000, 65536)
    text = b"".join(m.text if isinstance(m.text, bytes) else m.text.encode() for m in msgs).rstrip(b"\x00")
    assert len(text) == MAX_TEXT and text.endswith(b"...") and msgs[0].id == 1
