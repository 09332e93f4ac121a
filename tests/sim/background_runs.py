"""The long simulations of tests/sim, run in the background from the session's start
(tests/conftest.py, tests/support/background.py): the recorded twin trial of test_trial.py
and its two analyses, and the scripted cannulations of test_scenarios.py. What they check is
in those tests; here only what runs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..support.background import Commands, Pool, python

# the twin trial: `lumenforce simulate`, then `lumenforce analyze` of both its videos side by
# side (one per core); out folder -> video
ANALYSES = {"analysis": "video.mp4", "analysis_lossless": "video_lossless.mkv"}


class TwinTrial(Commands):
    """The trial's commands ("first": the simulation, then one per ANALYSES key) and its
    folder `out`."""

    def __init__(self, out: Path, *args, **kwargs) -> None:
        self.out = out
        super().__init__(*args, **kwargs)


def twin_trial(out: Path) -> TwinTrial:
    """`lumenforce simulate` of the RCCA cannulation in the aortic arch into out (with the
    lossless video), then both analyses; stderr in out/<name>.stderr."""
    simulate = python("-m", "lumenforce", "simulate", "--phantom", "aortic-arch",
                      "--scenario", "rcca", "--out", str(out), "--lossless")
    analyses = {name: (python("-m", "lumenforce", "analyze", str(out / video), "--config",
                              str(out / "trial.toml"), "--out", str(out / name)),
                       out / f"{name}.stderr")
                for name, video in ANALYSES.items()}
    return TwinTrial(out, simulate, out / "simulate.stderr", then=analyses)


@dataclass(frozen=True)
class ScriptedRun:
    """What a scripted cannulation left: its result, whether the wire's shape was finite
    after every step (in order), the tip's position at the end (mm) and the simulator's
    final (insertion mm, rotation deg)."""

    result: object  # a ScenarioResult
    finite: list[bool]
    tip_xy_mm: np.ndarray
    final: tuple[float, float]


def run_scripted(name: str, phantom_name: str) -> ScriptedRun:
    """Script `name` in phantom `phantom_name` on the physics with the stiff wire (the
    picklable work of a pool process)."""
    from lumenforce.core.profiles import get_profile
    from lumenforce.sim.navigation import GuidewireSimulator, NavigationSettings
    from lumenforce.sim.phantom_library import get_phantom
    from lumenforce.sim.scenarios import get_scenario, run_scenario

    scenario = get_scenario(name)
    sim = GuidewireSimulator(get_phantom(phantom_name), get_profile("stiff-035").case_fields(),
                             NavigationSettings(mu=0.05))
    finite: list[bool] = []
    result = run_scenario(scenario, sim,
                          on_step=lambda s: finite.append(bool(np.isfinite(
                              sim.shape_world(s)).all())))
    return ScriptedRun(result, finite, np.array(sim.shape_world()[-1, 1:3]),
                       (sim.state.insertion_mm, sim.state.rotation_deg))


class ScriptedRuns:
    """Every (script, phantom) of `pairs` run in a pool of background processes."""

    def __init__(self, pairs: list[tuple[str, str]], workers: int = 2) -> None:
        self._pool = Pool(workers)
        self._futures = {pair: self._pool.submit(run_scripted, *pair) for pair in pairs}

    def get(self, name: str, phantom_name: str, timeout_s: float = 1200.0) -> ScriptedRun:
        result: ScriptedRun = self._pool.result(self._futures[(name, phantom_name)],
                                                timeout_s)
        return result

    def stop(self) -> None:
        self._pool.stop()
