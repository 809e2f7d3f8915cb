"""Fault injection: the pure injector (seeded, simulated time) and each fault end to end on a real link."""

from __future__ import annotations

import itertools
import random
import statistics

import pytest

from sim.faults import FaultInjector, FaultSpec, parse_fault_spec
from tests.e2e.harness import Client, Truth, start_emulator


def inj(**kw) -> FaultInjector:
    return FaultInjector(FaultSpec(**kw), random.Random(1))


def test_parse_and_validate() -> None:
    s = parse_fault_spec("loss=0.1,latency=0.05,jitter=0.02,dup=0.05,reorder=0.1,cut=10-12,cut=30-31")
    assert (s.loss, s.latency, s.jitter, s.duplicate, s.reorder) == (0.1, 0.05, 0.02, 0.05, 0.1)
    assert s.cuts == ((10.0, 12.0), (30.0, 31.0))
    assert parse_fault_spec({"loss": 0.2, "cut": ["1-2"]}).cuts == ((1.0, 2.0),)
    for bad in ("loss=2", "latency=-1", "cut=5-3", "nope=1", "loss", "cut=a-b", "jitter=nan"):
        with pytest.raises(ValueError):
            parse_fault_spec(bad)


def test_loss_rate_is_seeded_and_close_to_the_spec() -> None:
    a, b = inj(loss=0.3), inj(loss=0.3)
    ra = [bool(a.process(i * 0.01)) for i in range(5000)]
    rb = [bool(b.process(i * 0.01)) for i in range(5000)]
    assert ra == rb  # same seed, same faults
    assert 1 - sum(ra) / len(ra) == pytest.approx(0.3, abs=0.03)
    assert a.stats.lost == ra.count(False)


def test_latency_jitter_duplicate_reorder_and_cuts() -> None:
    f = inj(latency=0.1, jitter=0.05)
    delays = [f.process(1.0)[0] - 1.0 for _ in range(2000)]
    assert min(delays) >= 0.1 and max(delays) <= 0.15 and statistics.mean(delays) == pytest.approx(0.125, abs=0.005)
    d = inj(duplicate=1.0)
    assert len(d.process(0.0)) == 2 and d.stats.duplicated == 1
    r = inj(reorder=1.0, reorder_gap=0.02)
    assert r.process(0.0) == [pytest.approx(0.02)]
    c = inj(cuts=((1.0, 2.0),))
    assert c.process(0.5) and not c.process(1.5) and c.process(2.0)
    c.cut(3.0, 3.5)
    assert not c.process(3.2) and c.stats.cut == 2
    with pytest.raises(ValueError):
        c.cut(4.0, 4.0)


async def _collect(fault: str, seconds: float = 3.0) -> tuple[list, Truth, dict]:
    """Run an emulator with ``--fault api:<fault>``; return the ATTITUDE messages received (with arrival truth)."""
    c = await Client.open("udpin://127.0.0.1:0")
    got: list = []
    async with start_emulator("--api", f"udpout://127.0.0.1:{c.conn.link.local_port}", "--gcs", "none",
                              "--truth", "tcpin://127.0.0.1:0", "--speedup", "4", "--fault", f"api:{fault}",
                              "--rate", "api:ATTITUDE=100", "--seed", "3") as emu:
        tr = await Truth.open(emu.truth_url)

        def on(m) -> None:
            if m.get_type() == "ATTITUDE":
                got.append((m.time_boot_ms / 1000.0, m.get_seq(), tr.now()["t"]))
        c.on_message = on
        await tr.wait(lambda s: s["t"] > seconds)
        stats = await tr.stats()
        tr.close()
        c.close()
    return got, tr, stats




@pytest.mark.e2e
async def test_loss_on_a_real_link() -> None:
    got, _, st = await _collect("loss=0.5")
    t = [g[0] for g in got if 1.0 <= g[0] < 3.0]
    assert 70 <= len(t) <= 130  # 200 sent in [1, 3) s at 100 Hz, half lost
    assert st["fault_out_lost"] > 50


@pytest.mark.e2e
async def test_latency_on_a_real_link() -> None:
    got, _, _ = await _collect("latency=0.3")
    lags = [arrival - sent for sent, _, arrival in got if sent > 0.5]
    assert statistics.median(lags) == pytest.approx(0.3, abs=0.06)  # arrival judged by the truth clock


@pytest.mark.e2e
async def test_duplication_and_reordering_on_a_real_link() -> None:
    got, _, st = await _collect("dup=0.3,reorder=0.3")
    stamps = [g[0] for g in got]
    assert len(stamps) - len(set(stamps)) > 20 and st["fault_out_duplicated"] > 20
    backwards = sum(1 for a, b in itertools.pairwise(stamps) if b < a)
    assert backwards > 10 and st["fault_out_reordered"] > 20


@pytest.mark.e2e
async def test_scheduled_cut_on_a_real_link() -> None:
    got, _, st = await _collect("cut=1-2")
    t = [g[0] for g in got]
    assert not [x for x in t if 1.0 <= x < 2.0]
    assert [x for x in t if x < 1.0] and [x for x in t if x >= 2.0]
    assert st["fault_out_cut"] >= 99


@pytest.mark.e2e
async def test_inbound_loss_drops_setpoints() -> None:
    c = await Client.open("udpin://127.0.0.1:0")
    async with start_emulator("--api", f"udpout://127.0.0.1:{c.conn.link.local_port}", "--gcs", "none",
                              "--truth", "tcpin://127.0.0.1:0", "--speedup", "4", "--fault", "api:loss=0.5") as emu:
        tr = await Truth.open(emu.truth_url)
        sent = 0

        def on(m) -> None:
            nonlocal sent
            if m.get_type() == "ATTITUDE":
                sent += 1
                c.send(c.mav.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.0))
        c.on_message = on
        await tr.wait(lambda s: s["t"] > 3.0)
        c.on_message = None
        st = await tr.stats()
        tr.close()
        c.close()
    # the client answers each ATTITUDE that arrived; the inbound direction then loses about half of those
    assert 0.3 < st["setpoints_accepted"] / sent < 0.7 and st["fault_in_lost"] > 20


def test_inorder_jitter_delays_without_reordering():
    spec = parse_fault_spec("jitter=0.02,inorder=1")
    assert spec.in_order and spec.jitter == 0.02
    fi = FaultInjector(spec, random.Random(3))
    releases = [fi.process(k * 0.004)[0] for k in range(2000)]
    assert releases == sorted(releases)  # never overtaken
    assert max(r - k * 0.004 for k, r in enumerate(releases)) > 0.015  # but delayed by up to the jitter
    assert fi.stats.delayed > 1900
    free = FaultInjector(parse_fault_spec("jitter=0.02"), random.Random(3))
    plain = [free.process(k * 0.004)[0] for k in range(2000)]
    assert plain != sorted(plain)  # without inorder, jitter reorders
    with pytest.raises(ValueError, match="inorder"):
        parse_fault_spec("inorder=2")
