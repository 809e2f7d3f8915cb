"""Shared test configuration: hypothesis profiles (CI has no deadline: the machines are shared and noisy) and
the pool's order (tests/durations.py: recorded CPU-s, dealt so that the workers finish together)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from tests import durations

settings.register_profile(
    "ci", deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("dev", deadline=None, max_examples=200)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


def pytest_configure(config: pytest.Config) -> None:
    """``IDAPBC_RECORD_DURATIONS=DIR``: every test's CPU-s recorded there (tests/durations.py)."""
    directory = os.environ.get(durations.ENV_RECORD)
    if directory:
        config.pluginmanager.register(durations.Recorder(Path(directory)), "idapbc-durations")


def _shared_fixture(item: pytest.Item) -> str | None:
    """The module of ``item`` if it uses a fixture of module (or wider, non-session) scope defined there: its tests
    stay together so that the fixture is set up once per worker."""
    info = getattr(item, "_fixtureinfo", None)
    module = item.nodeid.split("::")[0]
    if info is None:
        return None
    for defs in info.name2fixturedefs.values():
        for fd in defs:
            if fd.scope in ("module", "package", "class") and str(fd.baseid).split("::")[0] == module:
                return module
    return None


def _workers(config: pytest.Config) -> int:
    workerinput = getattr(config, "workerinput", None)
    return int(workerinput["workercount"]) if workerinput else 1


@pytest.hookimpl(trylast=True)  # after ``-m`` / ``-k`` deselected: the lanes are those of the tests that run
def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    """The pool's order (:func:`tests.durations.order`); every ``wall_time`` mark says why the test cannot run in
    lockstep (tests/suite.py runs those beside the lockstep pool)."""
    for item in items:
        for mark in item.iter_markers("wall_time"):
            if len(mark.args) != 1 or not isinstance(mark.args[0], str) or not mark.args[0].strip():
                raise pytest.UsageError(f"{item.nodeid}: pytest.mark.wall_time needs one reason, e.g. "
                                        f'pytest.mark.wall_time("MAVProxy runs in wall time"), got {mark.args!r}')
    recorded = durations.load()
    items[:] = durations.order(items, lambda it: recorded.get(it.nodeid, durations.DEFAULT_S), _shared_fixture,
                               _workers(config))
