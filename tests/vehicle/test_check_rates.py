"""Achieved against requested stream rates on the vehicle clock, and the tap that says a shortfall once in flight."""

from __future__ import annotations

import pytest

from offboard.physics.params import ParameterError
from offboard.telemetry.state import Attitude
from offboard.vehicle.check_rates import RateTap, StreamRates


def _feed(rates: StreamRates, key: str, hz: float, t0: float, t1: float) -> None:
    n = int((t1 - t0) * hz)
    for k in range(n + 1):
        rates.sample(key, t0 + k / hz)


def test_a_periodic_stream_measures_its_rate_whatever_its_phase():
    rates = StreamRates(window=2.0, settle=0.5)
    rates.expect([("attitude", 250.0), ("position", 50.0)], 10.0)
    _feed(rates, "attitude", 250.0, 9.0, 13.0)  # samples before the request + settle do not count
    _feed(rates, "position", 50.0, 10.513, 13.0)
    s = rates.summary()
    assert s["attitude"]["achieved_hz"] == pytest.approx(250.0, rel=1e-6)
    assert s["position"]["achieved_hz"] == pytest.approx(50.0, rel=1e-6)
    assert s["attitude"]["samples"] == 501 and s["attitude"]["shortfall"] is None
    assert rates.due(13.0) == []


def test_a_shortfall_is_named_once_and_a_missing_stream_in_the_summary():
    rates = StreamRates(window=2.0, settle=0.0, tolerance=0.8)
    rates.expect([("attitude", 250.0), ("home", 1.0), ("ft_sensor", 100.0)], 0.0)
    _feed(rates, "attitude", 100.0, 0.0, 3.0)
    _feed(rates, "home", 1.0, 0.2, 4.0)
    assert rates.tallies["home"].window == 3.0  # a slow stream's window holds three of its periods
    assert rates.due(1.0) == []  # the window has not passed yet
    said = rates.due(3.5)
    assert said == ["ATTITUDE: requested 250 Hz, the vehicle sends 100.0 Hz (40 %)"]
    assert rates.due(5.0) == []  # said once; home is on time; the sensor never came: judged at the end
    s = rates.summary()
    assert s["home"]["achieved_hz"] == pytest.approx(1.0) and s["home"]["shortfall"] is None
    assert s["ft_sensor"]["samples"] == 0 and "none received" in s["ft_sensor"]["shortfall"]


def test_bad_parameters_are_refused():
    for kw in ({"window": 0.0}, {"settle": -1.0}, {"tolerance": 1.5}):
        with pytest.raises(ParameterError):
            StreamRates(**kw)


class _Sink:
    def __init__(self) -> None:
        self.said: list[str] = []
        self.attitudes: list[Attitude] = []
        self.state = "the sink's state"

    def say(self, text: str) -> None:
        self.said.append(text)

    def on_attitude(self, att: Attitude, local: float, arrival: float) -> None:
        self.attitudes.append(att)


def test_the_tap_forwards_every_sample_and_says_a_shortfall_once():
    sink, rates = _Sink(), StreamRates(window=1.0, settle=0.0)
    rates.expect([("attitude", 250.0)], 0.0)
    tap = RateTap(sink, rates, lambda: 0.0)
    for k in range(300):
        tap.on_attitude(Attitude(k / 125.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 0.0, 0.0)
    assert len(sink.attitudes) == 300 and tap.state == "the sink's state"
    assert len(sink.said) == 1
    assert sink.said[0].startswith("warning: stream shortfall: ATTITUDE: requested 250 Hz, the vehicle sends 125.0")
