"""The slide of bench/realworld.py on the realistic world, per seed, with the truth's pitch and x speed in contact.

Each flight against its own emulator in lockstep (``python -m sim --autopilot AP --seed S`` with the ceiling
world), the app in-process (tests/e2e/harness.py ``fly_slide``, the flight of test_slide) so that its phases are
at hand: one line per flight with the outcome, the true pitch, yaw and x-speed ranges and y span from push to release
(or the hold of an abort) and the true length slid from the slide phase on. Usage:
``python bench/slide_seeds.py [--autopilots px4,ardupilot] [--seeds 1,2,3,4,5] [-- extra fly arguments]``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.e2e.harness import fly_slide  # noqa: E402


async def one(ap: str, seed: int, extra: list[str]) -> str:
    d = Path(tempfile.mkdtemp(prefix=f"slide_{ap}{seed}_"))
    app, _, truth = await fly_slide(d, "tests/e2e/worlds/ceiling.toml", ap, seed, extra)
    ph: dict[str, float] = {}
    for t, p in app.stats.extra["phases"]:
        ph.setdefault(p, t)
    end = ph.get("release", ph.get("hold", truth.samples[-1].t))
    out = f"{ap} seed {seed}: {app.stats.exit_reason}"
    if "push" in ph:
        contact = [s for s in truth.samples if ph["push"] <= s.t < end]
        pitch = [truth.euler(s)[1] for s in contact]
        vx = [s.velocity[0] for s in contact]
        yaw = [truth.euler(s)[2] for s in contact]
        y = [s.position[1] for s in contact]
        out += (f" | pitch in contact {min(pitch):+.3f}..{max(pitch):+.3f} rad, yaw {min(yaw):+.3f}..{max(yaw):+.3f} "
                f"rad, true vx {min(vx):+.3f}..{max(vx):+.3f} m/s, true y span {max(y) - min(y):.3f} m")
        during = [s for s in contact if s.t >= ph.get("slide", end)]
        if during:
            out += f", slid {during[-1].position[0] - during[0].position[0]:.3f} m"
    return out


async def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/slide_seeds.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--autopilots", default="px4,ardupilot")
    p.add_argument("--seeds", default="1,2,3,4,5")
    p.add_argument("extra", nargs="*", help="more `offboard fly` arguments (after --)")
    a = p.parse_args(argv)
    for ap in a.autopilots.split(","):
        for seed in (int(x) for x in a.seeds.split(",")):
            print(await one(ap, seed, a.extra), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(asyncio.run(main()))
