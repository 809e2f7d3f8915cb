"""Where a sweep's tasks run: in this process (``local``) or on Ray (a local Ray on this machine's cores, or an
existing cluster by ``--address``).

A task is a list of cases handed to :meth:`Runner.run <offboard.sweep.case.Runner.run>` in one process (the
scenario runner batches them). A task that raises (a crashed worker, a bug) is recorded as an error of each of
its cases; it never ends the sweep.

Ray is the optional extra ``sweep`` (``pip install 'idapbc-offboard[sweep]'``). A local Ray is started for the
sweep and stopped after it (``address="local"``: never another user's Ray on a shared machine, whatever
``RAY_ADDRESS`` says): ``num_cpus`` = the workers asked for, no dashboard, a small object store (the tasks
exchange a few kB), its session files in a fresh temporary directory, usage statistics off. A Ray this process
already runs (a notebook) is used as it is and left running. On a cluster (``--address``, or one this process
is connected to) each node's package version and source fingerprint (:mod:`offboard.sweep.provenance`) must
equal this machine's, or the sweep is refused: their results would not be this code's.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from offboard.sweep.case import CaseOutcome, Runner, SweepCase
from offboard.sweep.provenance import package_version, source_fingerprint
from offboard.sweep.table import SweepError

__all__ = ["RAY_OBJECT_STORE_BYTES", "Executor", "chunks_of", "compare_identities", "local_ray", "ray_available"]

RAY_OBJECT_STORE_BYTES = 100 * 1024 * 1024
"""Object store of a local Ray [bytes]: its minimum is about 75 MB; the tasks' arguments and results are small."""

DoneFn = Callable[[int, list[CaseOutcome]], None]
"""``done(task_index, outcomes)`` as each task finishes."""
ProgressFn = Callable[[float], None]
"""``progress(cases_done)``: cases done so far, fractional within running tasks."""


def ray_available() -> bool:
    """True when Ray can be imported (the ``sweep`` extra is installed)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def chunks_of(cases: Sequence[SweepCase], workers: int, chunk_size: int) -> list[list[SweepCase]]:
    """Split the cases into tasks: at most ``chunk_size`` each, at least one per worker, sizes within one."""
    n = len(cases)
    if n == 0:
        return []
    count = max(math.ceil(n / max(1, chunk_size)), min(n, max(1, workers)))
    base, extra = divmod(n, count)
    out, start = [], 0
    for i in range(count):
        size = base + (1 if i < extra else 0)
        out.append(list(cases[start:start + size]))
        start += size
    return out


def _failed(cases: Sequence[SweepCase], why: str) -> list[CaseOutcome]:
    return [CaseOutcome(c.key, "error", error=why) for c in cases]


def _run_task(runner: Runner, cases: Sequence[SweepCase], progress: Callable[[float], None]) -> list[CaseOutcome]:
    """The task in this process; an exception becomes an error of each case."""
    try:
        out = runner.run(cases, progress)
        if len(out) != len(cases):
            raise RuntimeError(f"the runner returned {len(out)} outcomes for {len(cases)} cases")
        return out
    except Exception as exc:  # a task must never end the sweep: record it
        tb = traceback.format_exc(limit=3).strip().splitlines()
        return _failed(cases, f"the task failed: {type(exc).__name__}: {exc} ({tb[-1] if tb else ''})")


@contextlib.contextmanager
def local_ray(workers: int) -> Iterator[Any]:
    """A local Ray of our own for the block (see the module docstring), stopped and its files removed after.

    ``address="local"``: a new instance even if another user's ``ray start`` or ``RAY_ADDRESS`` is there on a
    shared machine; ``num_cpus`` = ``workers``; no dashboard; a small object store; session files in a fresh
    temporary directory; usage statistics off; workers' logs not forwarded.
    """
    import ray  # the optional extra

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    temp = tempfile.mkdtemp(prefix="ray-sweep-", dir="/tmp" if os.path.isdir("/tmp") else None)
    try:
        ray.init(address="local", num_cpus=workers, include_dashboard=False,
                 object_store_memory=RAY_OBJECT_STORE_BYTES, _temp_dir=temp, log_to_driver=False,
                 configure_logging=False)
        try:
            yield ray
        finally:
            ray.shutdown()
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def _worker_identity() -> tuple[str, str]:
    return package_version(), source_fingerprint()


def compare_identities(theirs: set[tuple[str, str]], ours: tuple[str, str], address: str) -> None:
    """Raise SweepError unless every (version, source fingerprint) the cluster's workers reported is ours."""
    if theirs != {ours}:
        other = ", ".join(f"version {v} (sources {f})" for v, f in sorted(theirs - {ours}))
        raise SweepError(f"the Ray cluster at {address} runs {other}; this is version {ours[0]} (sources "
                         f"{ours[1]}): install this version on the cluster (or sweep with a local Ray)")


@dataclass
class Executor:
    """Runs a sweep's tasks.

    Parameters
    ----------
    kind : str
        ``"local"`` (this process, one task after another) or ``"ray"``.
    workers : int
        Parallel tasks (a local Ray's ``num_cpus``); with ``address`` the cases are split into at least as many
        tasks as the cluster has CPUs (or ``workers``, if more).
    address : str or None
        An existing Ray cluster (``ray://host:10001``, ``host:6379`` or ``auto``); None: a local Ray.
    """

    kind: str = "ray"
    workers: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("local", "ray"):
            raise SweepError(f"executor must be 'local' or 'ray', got {self.kind!r}")
        if self.workers < 1:
            raise SweepError(f"--workers must be >= 1, got {self.workers}")
        if self.address is not None and self.kind != "ray":
            raise SweepError("--address is a Ray cluster: use it with --executor ray")
        if self.kind == "ray" and not ray_available():
            raise SweepError("Ray is not installed: pip install 'idapbc-offboard[sweep]' (or run with --executor "
                             "local, in this process)")

    def run(self, runner: Runner, cases: Sequence[SweepCase], done: DoneFn,
            progress: ProgressFn | None = None) -> None:
        """Run the cases in tasks (:func:`chunks_of`: at most the runner's ``chunk_size`` each, at least one per
        worker, or per CPU of a cluster); ``done`` is called in this process as each task finishes (in any
        order)."""
        if not cases:
            return
        if self.kind == "local":
            tasks = chunks_of(cases, 1, runner.chunk_size)
            finished = 0
            for i, task in enumerate(tasks):
                def step(frac: float, base: int = finished, size: int = len(task)) -> None:
                    if progress is not None:
                        progress(base + frac * size)
                done(i, _run_task(runner, task, step))
                finished += len(task)
            return
        self._run_ray(runner, cases, done, progress)

    # ------------------------------------------------------------------ Ray
    def _run_ray(self, runner: Runner, cases: Sequence[SweepCase], done: DoneFn,
                 progress: ProgressFn | None) -> None:
        import ray  # the optional extra

        if ray.is_initialized():  # a Ray this process already runs (a notebook, a test): used, and left running
            self._on_ray(ray, runner, cases, done, progress, check=True)
        elif self.address is None:
            with local_ray(self.workers):
                self._on_ray(ray, runner, cases, done, progress, check=False)
        else:
            ray.init(address=self.address, log_to_driver=False, configure_logging=False)
            try:
                self._on_ray(ray, runner, cases, done, progress, check=True)
            finally:
                ray.shutdown()

    def _on_ray(self, ray: Any, runner: Runner, cases: Sequence[SweepCase], done: DoneFn,
                progress: ProgressFn | None, check: bool) -> None:
        workers = self.workers
        if check:
            self._check_cluster(ray)
            workers = max(workers, int(ray.cluster_resources().get("CPU", 1)))
        self._drive(ray, runner, chunks_of(cases, workers, runner.chunk_size), done, progress)

    def _check_cluster(self, ray: Any) -> None:
        """Refuse a cluster whose workers run another version (or other sources) of the package."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        ident = ray.remote(num_cpus=0)(_worker_identity)
        nodes = [n["NodeID"] for n in ray.nodes() if n.get("Alive")]
        refs = [ident.options(scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=n, soft=False)).remote()
                for n in nodes]  # one check on every node
        theirs = set(ray.get(refs, timeout=120))
        compare_identities(theirs, _worker_identity(), str(self.address))

    def _drive(self, ray: Any, runner: Runner, tasks: Sequence[Sequence[SweepCase]], done: DoneFn,
               progress: ProgressFn | None) -> None:
        board = ray.remote(num_cpus=0)(_Board).remote()
        remote = ray.remote(num_cpus=1, max_retries=0)(_remote_task)
        runner_ref = ray.put(runner)
        refs = {remote.remote(runner_ref, list(t), i, board): i for i, t in enumerate(tasks)}
        sizes = [len(t) for t in tasks]
        finished: set[int] = set()
        last_poll = 0.0
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
            for ref in ready:
                i = refs.pop(ref)
                try:
                    out = ray.get(ref)
                except Exception as exc:  # a worker died, a task could not be unpickled ...
                    out = _failed(tasks[i], f"the Ray task failed: {type(exc).__name__}: {str(exc)[:400]}")
                finished.add(i)
                done(i, out)
            now = time.monotonic()
            if progress is not None and now - last_poll > 0.5:
                last_poll = now
                fracs = ray.get(board.get.remote())
                progress(sum(sizes[i] * (1.0 if i in finished else fracs.get(i, 0.0)) for i in range(len(tasks))))


class _Board:
    """A Ray actor: the share of each running task done (for the progress bar)."""

    def __init__(self) -> None:
        self.fracs: dict[int, float] = {}

    def report(self, task: int, frac: float) -> None:
        self.fracs[task] = frac

    def get(self) -> dict[int, float]:
        return dict(self.fracs)


def _remote_task(runner: Runner, cases: list[SweepCase], task: int, board: Any) -> list[CaseOutcome]:
    """A task on a Ray worker: progress reported to the board at most twice a second."""
    last = [0.0]

    def progress(frac: float) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5 or frac >= 1.0:
            last[0] = now
            board.report.remote(task, frac)

    return _run_task(runner, cases, progress)
