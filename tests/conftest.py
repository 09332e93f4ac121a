"""Session-wide fixtures: long simulations that some tests need, started in the background at
the session's first test when one of the collected tests asks for them, so that they run
while the rest of the suite does (tests/support/background.py); the tests that need them wait
for them on the processes themselves."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .sim.background_runs import ScriptedRuns, TwinTrial, twin_trial

SCRIPTED_RUNS_FIXTURE = "scripted_runs"
TWIN_TRIAL_FIXTURE = "twin_trial_run"
BACKGROUND = (TWIN_TRIAL_FIXTURE, SCRIPTED_RUNS_FIXTURE)


@pytest.fixture(scope="session")
def twin_trial_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TwinTrial]:
    """`lumenforce simulate` of a twin trial, then `lumenforce analyze` of its two videos
    (tests/sim/test_trial.py)."""
    run = twin_trial(tmp_path_factory.mktemp("twin"))
    try:
        yield run
    finally:
        run.stop()


@pytest.fixture(scope="session")
def scripted_runs() -> Iterator[ScriptedRuns]:
    """Every scripted cannulation in every phantom (tests/sim/test_scenarios.py)."""
    from lumenforce.sim.phantom_library import PHANTOMS
    from lumenforce.sim.scenarios import SCENARIOS

    runs = ScriptedRuns([(name, phantom) for name in sorted(SCENARIOS)
                         for phantom in sorted(PHANTOMS)])
    try:
        yield runs
    finally:
        runs.stop()


@pytest.fixture(scope="session", autouse=True)
def _background_work(request: pytest.FixtureRequest) -> None:
    """Start, before the first test, the background work that a collected test will wait for
    (only that: a run of other tests starts nothing)."""
    wanted = {name for item in request.session.items
              for name in getattr(item, "fixturenames", ())}
    for name in BACKGROUND:
        if name in wanted:
            request.getfixturevalue(name)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules with a test that waits on background work run last (whole, in their
    order): by then that work is done or nearly, so the suite does not sit waiting on it
    while other tests could run."""
    waiting = {item.module for item in items  # type: ignore[attr-defined]
               if BACKGROUND_FIXTURES & set(getattr(item, "fixturenames", ()))}
    items.sort(key=lambda item: getattr(item, "module", None) in waiting)


BACKGROUND_FIXTURES = set(BACKGROUND)
