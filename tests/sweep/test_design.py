"""Sweep designs (offboard.sweep.design): specs, grids, seeded random designs, and their errors."""

from __future__ import annotations

import math

import pytest

from offboard.sweep.design import DesignError, grid, parse_axis, random_design


def test_specs_give_lists_ranges_logs_and_integers():
    assert parse_axis("desired.mass=0.5,1,2").values == (0.5, 1, 2)
    assert parse_axis("desired.inertia=[1, 1, 1],2.0").values == ([1, 1, 1], 2.0)
    assert parse_axis("known_wrench=true,false").values == (True, False)
    assert parse_axis("contact.ceiling.kind=flat,rough").values == ("flat", "rough")
    fault = parse_axis('emulator.fault=loss=0.1,"loss=0.2,latency=0.01"')  # several items of one value: quoted
    assert fault.path == "emulator.fault" and fault.values == ("loss=0.1", "loss=0.2,latency=0.01")
    lin = parse_axis("desired.damping_thrust=lin:2:50:25")
    assert lin.kind == "lin" and len(lin.values) == 25 and lin.values[0] == 2 and lin.values[-1] == 50
    assert lin.values[1] == pytest.approx(4.0)
    log = parse_axis("desired.mass=log:0.3:3:40")
    assert log.log and log.values[0] == 0.3 and log.values[-1] == 3.0
    assert log.values[20] / log.values[19] == pytest.approx(10 ** (1 / 39))
    assert parse_axis("seed=int:3:6").values == (3, 4, 5, 6)
    assert parse_axis("desired.damping_rot[2]=1,2").path == "desired.damping_rot[2]"


@pytest.mark.parametrize(("spec", "words"), [
    ("desired.mass", "NAME=SPEC"),
    ("desired..mass=1", "dotted path"),
    ("desired.mass=log:-1:2:3", "A > 0"),
    ("desired.mass=lin:0:1:2.5", "integer >= 1"),
    ("desired.mass=lin:0:x:3", "not a number"),
    ("desired.mass=1,,2", "empty value"),
    ("desired.mass=int:5:2", "A <= B"),
    ("desired.mass=1 2", "cannot read"),
])
def test_bad_specs_say_what_to_write(spec, words):
    with pytest.raises(DesignError, match=words):
        parse_axis(spec)


def test_a_grid_is_every_combination_first_axis_slowest():
    g = grid([parse_axis("a=1,2"), parse_axis("b=lin:0:1:3")])
    assert [(c["a"], c["b"]) for c in g] == [(1, 0.0), (1, 0.5), (1, 1.0), (2, 0.0), (2, 0.5), (2, 1.0)]
    with pytest.raises(DesignError, match="number of points"):
        grid([parse_axis("a=lin:0:1")])
    with pytest.raises(DesignError, match="twice"):
        grid([parse_axis("a=1"), parse_axis("a=2")])


def test_a_random_design_is_seeded_and_within_its_ranges():
    axes = [parse_axis("m=log:0.1:10"), parse_axis("k=lin:2:4:9"), parse_axis("s=int:1:3"), parse_axis("w=x,y")]
    a, b, c = random_design(axes, 200, 7), random_design(axes, 200, 7), random_design(axes, 200, 8)
    assert a == b and a != c
    assert all(0.1 <= r["m"] <= 10 and 2 <= r["k"] <= 4 and r["s"] in (1, 2, 3) and r["w"] in ("x", "y") for r in a)
    logs = sorted(math.log10(r["m"]) for r in a)
    assert -0.4 < logs[100] < 0.4  # log-uniform: the median near 10^0
    assert {r["s"] for r in a} == {1, 2, 3}
    with pytest.raises(DesignError, match="N >= 1"):
        random_design(axes, 0, 1)
