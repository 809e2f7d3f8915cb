"""The sweep runner of the paper's scenarios: each case one scenario case, run batched (:mod:`sim.batch`).

``offboard sweep SCENARIO ...`` (:mod:`offboard.cli.sweep`) builds a :class:`ScenarioRunner` for a scenario name
(``fig6``) or file. Its inputs document is the scenario file with one case: the chosen ``[[case]]`` (``--case``,
default the first) merged into ``[desired]`` (and its ``known_wrench`` into the top level), optionally a
desired-physics file (``config/desired/*.toml``) over ``[desired]``. Every value of it is a sweep path:
``desired.mass``, ``desired.inertia``, ``desired.damping_rot[2]``, ``contact.stiffness``,
``contact.ceiling.height``, ``initial.euler[1]``, ``vehicle.k_d``, ``known_wrench``, ``duration`` ...

Validation is the scenario file's own (:func:`sim.scenarios.load_scenario`: every key and type, the desired body's
rules, K̄_R − k_d N ≻ 0 of eq. 36). Cases run batched (:func:`sim.batch.run_batch`, vectorised over the cases of
a task); a scenario the batch does not cover (``continuous = true``, scripted wrenches other than pulses) runs
case by case through :func:`sim.scenarios.run_case`. Metrics are the scenario runner's
(:data:`sim.scenarios.METRIC_DOCS`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from offboard.physics.params import ParameterError
from offboard.sweep.case import CaseOutcome, ProgressFn, SweepCase
from offboard.sweep.document import read_toml
from sim import scenarios as _scn
from sim.batch import run_batch, unbatchable
from sim.closed_loop import ClosedLoopDivergedError
from sim.scenarios import METRIC_DOCS, SCENARIO_DIR, SCENARIO_NAMES, load_scenario, run_case

__all__ = ["BATCH_CASES", "ScenarioRunner"]

BATCH_CASES = 512
"""Most cases in one task: a fig6 task of 512 cases keeps 4 series of 10 001 samples per case (164 MB)."""

_UNITS = {
    "desired.mass": "kg", "desired.inertia": "kg m^2", "desired.stiffness": "N m/rad",
    "desired.damping_thrust": "N s/m", "desired.damping_rot": "N m s/rad", "desired.attitude": "rad",
    "contact.stiffness": "N/m", "contact.friction": "N s/m", "contact.ceiling.height": "m",
    "vehicle.mass": "kg", "vehicle.k_d": "1/s", "duration": "s", "control_dt": "s",
}



class ScenarioRunner:
    """Sweep cases of one scenario (see the module docstring).

    Parameters
    ----------
    scenario : str or Path
        ``fig3``, ``fig4``, ``fig6``, ``fig7`` or a scenario TOML file.
    case : int
        The ``[[case]]`` the sweep starts from, counted from 1 as ``offboard scenario`` counts them (``[[case]] #N``)
        and as the sweep numbers its own cases.
    desired_file : str or Path, optional
        A desired-physics TOML (``[desired]`` table) written over the scenario's ``[desired]``.
    batch : bool
        Run batched where the scenario allows it (False: every case through the single-case runner).

    Raises
    ------
    ParameterError
        For an unknown scenario, a bad file, a case index out of range.
    """

    chunk_size = BATCH_CASES
    metric_docs = METRIC_DOCS
    units = _UNITS

    def __init__(self, scenario: str | Path, case: int = 1, desired_file: str | Path | None = None,
                 batch: bool = True) -> None:
        p = Path(scenario)
        if str(scenario) in SCENARIO_NAMES or (p.suffix == "" and not p.exists()):
            p = SCENARIO_DIR / f"{scenario}.toml"
        raw = read_toml(p, "scenario file")
        load_scenario(p)  # the file itself must be valid
        cases = raw.get("case", [])
        if not (isinstance(case, int) and 1 <= case <= len(cases)):
            raise ParameterError(f"scenario {p.name}: --case {case} not in 1..{len(cases)} (its [[case]] tables, "
                                 "counted from 1)")
        doc = {k: copy.deepcopy(v) for k, v in raw.items() if k != "case"}
        chosen = dict(cases[case - 1])
        label = str(chosen.pop("label", f"case {case}"))
        if "known_wrench" in chosen:
            doc["known_wrench"] = chosen.pop("known_wrench")
        doc["desired"] = {**doc.get("desired", {}), **chosen}
        if desired_file is not None:
            dfile = read_toml(Path(desired_file), "desired-physics file")
            table = dfile.get("desired")
            if not isinstance(table, dict):
                raise ParameterError(f"desired-physics file {desired_file}: needs a [desired] table")
            doc["desired"].update(table)
        veh = doc.setdefault("vehicle", {})
        vfile = (p.parent / veh.get("file", "../vehicles/quad_x.toml")).resolve()
        # Relative to the shipped scenarios where it lies there (the same on every machine of a cluster).
        try:
            veh["file"] = str(Path("..") / vfile.relative_to(SCENARIO_DIR.resolve().parent))
        except ValueError:
            veh["file"] = str(vfile)
        doc["case"] = [{"label": f"swept from [[case]] #{case} ({label})"}]
        self.name = str(doc.get("name", p.stem))
        doc["name"] = self.name
        self.kind = f"scenario:{self.name}"
        self.source = str(p)
        self._base = doc
        self.batch = batch
        ceiling = set().union(*_scn._CEILING_KEYS.values())
        self.known_keys = {"": _scn._TOP_KEYS - {"case"}, "vehicle": _scn._VEHICLE_KEYS,
                           "initial": _scn._INITIAL_KEYS, "desired": _scn._DESIRED_KEYS,
                           "contact": _scn._CONTACT_KEYS, "contact.ceiling": ceiling}

    def base(self) -> dict[str, Any]:
        return copy.deepcopy(self._base)

    def validate(self, doc: dict[str, Any]) -> None:
        """Raise ParameterError (a ValueError) unless the resolved scenario is valid (its file's rules, eq. 36)."""
        load_scenario(doc)

    def run(self, cases: Sequence[SweepCase], progress: ProgressFn) -> list[CaseOutcome]:
        t0 = time.perf_counter()
        items = []
        for c in cases:
            scn = load_scenario(c.doc)
            items.append((scn, scn.cases[0]))
        batched = [i for i, (s, _) in enumerate(items) if self.batch and unbatchable(s) is None]
        single = [i for i in range(len(items)) if i not in set(batched)]
        out: list[CaseOutcome | None] = [None] * len(cases)
        share = len(batched) / max(1, len(items))
        if batched:
            results = run_batch([items[i] for i in batched], progress=lambda f: progress(f * share))
            wall = (time.perf_counter() - t0) / len(batched)
            for i, r in zip(batched, results, strict=True):
                out[i] = (CaseOutcome(cases[i].key, "ok", r.metrics, notes=r.notes, wall_s=wall) if r.error is None
                          else CaseOutcome(cases[i].key, "error", error=r.error, wall_s=wall))
        for n, i in enumerate(single):
            t1 = time.perf_counter()
            scn, _ = items[i]
            try:
                r = run_case(scn, 0)
                out[i] = CaseOutcome(cases[i].key, "ok", r.metrics, notes=r.notes, wall_s=time.perf_counter() - t1)
            except (ClosedLoopDivergedError, ParameterError) as exc:
                out[i] = CaseOutcome(cases[i].key, "error", error=str(exc), wall_s=time.perf_counter() - t1)
            progress(share + (1.0 - share) * (n + 1) / len(single))
        return out  # type: ignore[return-value]
