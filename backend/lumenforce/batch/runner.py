"""`lumenforce batch`: run a study's trials on Dask distributed and write the study report.

The client plans each trial (its chunks and fingerprint), skips what an earlier run of the
same study finished, submits the missing chunks and one finishing task per trial, follows
the workers' progress and writes DIR/study/ from every trial's outcome. A worker that dies
mid-chunk has its task retried by the scheduler; a trial that fails is reported with its
error and the others go on.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..analysis.video import open_frames
from ..errors import LumenForceError
from .chunks import PROGRESS_TOPIC, Chunk, plan_chunks
from .report import TrialOutcome, write_study_report
from .state import (
    fingerprint,
    output_lock,
    read_json,
    trial_state_dir,
    write_json,
)
from .study import (
    REPORT_FOLDER,
    Study,
    StudyTrial,
    load_study,
    resolve_trial_config,
    target_label,
)
from .tasks import DONE_FILE, PLAN_FILE, chunk_file, chunk_note, finish_trial, run_chunk


class BatchError(LumenForceError):
    """The batch cannot run (no cluster, an unusable output folder)."""


@dataclass
class TrialPlan:
    """A trial to run: its chunks, the ones still missing and its fingerprint."""

    trial: StudyTrial
    chunks: list[Chunk]
    missing: list[Chunk]
    fingerprint: str
    frames: int | None


@dataclass
class StudyRun:
    """What a batch run did: every trial's outcome, how many chunks it computed and how many
    an earlier run had kept, the trials it found finished, and the report it wrote."""

    outcomes: list[TrialOutcome]
    computed_chunks: int = 0
    kept_chunks: int = 0
    finished_before: list[str] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)
    dashboard_link: str | None = None

    @property
    def failed(self) -> list[TrialOutcome]:
        return [o for o in self.outcomes if o.status != "done"]


def _outcome(data: dict[str, Any]) -> TrialOutcome:
    return TrialOutcome(data["name"], data["target"], data["guidewire"], data["status"],
                        data.get("error"), data.get("metrics") or {})


def plan_trial(study: Study, k: int, out_dir: Path) -> TrialPlan | dict[str, Any]:
    """Trial k's plan, or its kept outcome when an earlier run finished it with the same
    inputs and settings (raises LumenForceError where the trial cannot be used)."""
    trial, config = resolve_trial_config(study, k)
    frames = open_frames(trial.input, trial.fps)
    chunks = plan_chunks(frames.frame_count, study.batch.chunk_frames,
                         study.batch.warmup_frames)
    key = fingerprint(trial, config, [(c.start, c.stop) for c in chunks],
                      study.batch.warmup_frames)
    state = trial_state_dir(out_dir, trial.name)
    plan = read_json(state / PLAN_FILE)
    if plan is None or plan.get("fingerprint") != key:
        if state.exists():  # another input or setting: what was kept is not its result
            shutil.rmtree(state)
        write_json(state / PLAN_FILE, {"fingerprint": key,
                                       "chunks": [[c.start, c.stop] for c in chunks]})
    done = read_json(state / DONE_FILE)
    if (done is not None and done.get("fingerprint") == key and done.get("status") == "done"
            and (out_dir / trial.name / "summary.json").is_file()):
        return done
    missing = [c for c in chunks if not _kept(state, c)]
    return TrialPlan(trial, chunks, missing, key, frames.frame_count)


def _kept(state: Path, chunk: Chunk) -> bool:
    """Whether an earlier run kept this chunk whole and without a failure (a failed chunk is
    tried again: its cause may have been mended)."""
    note = read_json(chunk_note(state, chunk.index))
    return (isinstance(note, dict) and note.get("failure") is None
            and chunk_file(state, chunk.index).is_file())


def _failed(name: str, target: str | None, guidewire: str | None, error: str) -> TrialOutcome:
    return TrialOutcome(name, target_label(target), guidewire or "unknown", "failed", error)


def check_workers(client: Any) -> None:
    """Every worker runs this LumenForce version: results depend on it (BatchError naming the
    workers that do not, or a cluster without workers)."""
    from .. import __version__

    def version() -> str | None:  # a nested function: pickled by value, runs without us
        try:
            import lumenforce
        except ImportError:
            return None
        return str(lumenforce.__version__)

    versions = client.run(version)
    if not versions:
        raise BatchError(f"the cluster at {client.scheduler.address} has no workers")
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        shown = ", ".join(f"{w} ({'no lumenforce' if v is None else v})"
                          for w, v in sorted(other.items()))
        raise BatchError(f"workers not running LumenForce {__version__}: {shown}; install "
                         "the same version on every worker")


WORKER_DASK_CONFIG = {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}
"""Dask's default MALLOC_TRIM_THRESHOLD_ (64 kB) turns off glibc's adaptive mmap threshold,
so every frame-sized array is mapped and zeroed afresh: a worker analysed 20-25 % slower
with it (a trial of 868 frames: 33 s against 26.5 s without, and 25 s in a plain process).
Unset (null) for our workers; a cluster started elsewhere can say the same in its config."""


def local_cluster(workers: int | None = None, dashboard_address: str = ":8787") -> Any:
    """A Dask LocalCluster for batch: `workers` processes (default one per core) of one
    thread each, with WORKER_DASK_CONFIG."""
    import dask
    from distributed import LocalCluster

    with dask.config.set(WORKER_DASK_CONFIG):
        return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                            processes=True, dashboard_address=dashboard_address)


def _client(scheduler: str | None, workers: int | None, stack: ExitStack) -> Any:
    """A Dask client of the scheduler, or of a new local cluster."""
    from distributed import Client

    try:
        if scheduler is not None:
            return stack.enter_context(Client(scheduler, timeout="30s"))
        cluster = stack.enter_context(local_cluster(workers))
        return stack.enter_context(Client(cluster))
    except (OSError, TimeoutError) as exc:
        where = scheduler or "a local cluster"
        raise BatchError(f"cannot connect to {where}: {exc}") from None


def run_study(study_path: str | Path, out_dir: str | Path, scheduler: str | None = None,
              workers: int | None = None, echo: Callable[[str], None] = print,
              show_progress: bool = True) -> StudyRun:
    """Run the study (see the module docstring); StudyError for an unusable STUDY.toml."""
    study = load_study(study_path)
    out = Path(out_dir).resolve()
    if workers is not None and workers < 1:
        raise BatchError(f"--workers must be >= 1, got {workers}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BatchError(f"--out {out}: cannot be created ({exc.strerror or exc})") from None
    with output_lock(out):
        return _run_locked(study, out, scheduler, workers, echo, show_progress)


def _run_locked(study: Study, out: Path, scheduler: str | None, workers: int | None,
                echo: Callable[[str], None], show_progress: bool) -> StudyRun:
    run = StudyRun([])
    outcomes: dict[int, TrialOutcome] = {}
    plans: dict[int, TrialPlan] = {}
    for k in range(len(study.entries)):
        try:
            planned = plan_trial(study, k, out)
        except LumenForceError as exc:
            entry = study.entries[k]
            outcomes[k] = _failed(study.names[k], entry.target, entry.guidewire, str(exc))
            echo(f"{study.names[k]}: failed: {exc}")
            continue
        if isinstance(planned, dict):
            outcomes[k] = _outcome(planned)
            run.finished_before.append(study.names[k])
        else:
            plans[k] = planned
            run.kept_chunks += len(planned.chunks) - len(planned.missing)
    if plans:
        with ExitStack() as stack:
            client = _client(scheduler, workers, stack)
            check_workers(client)
            run.dashboard_link = client.dashboard_link
            echo(f"Dask dashboard: {client.dashboard_link}")
            outcomes.update(_run_plans(client, plans, out, run, echo, show_progress))
    run.outcomes = [outcomes[k] for k in range(len(study.entries))]
    run.report = write_study_report(run.outcomes, out / REPORT_FOLDER, study.title)
    return run


def _run_plans(client: Any, plans: dict[int, TrialPlan], out: Path, run: StudyRun,
               echo: Callable[[str], None], show_progress: bool) -> dict[int, TrialOutcome]:
    from distributed import as_completed

    from .progress import BatchProgress

    token = uuid.uuid4().hex[:8]
    finishing: dict[Any, int] = {}
    counts = [p.frames for p in plans.values()]
    frames_total = None if None in counts else sum(c for c in counts if c is not None)
    kept = sum(c.frames or 0 for p in plans.values() for c in p.chunks if c not in p.missing)
    outcomes: dict[int, TrialOutcome] = {}
    with BatchProgress(len(plans), frames_total, kept, show_progress) as bar:
        client.subscribe_topic(PROGRESS_TOPIC, lambda event: bar.chunk_frames(
            (event[1]["trial"], event[1]["chunk"]), event[1]["frames"]))
        for k, plan in plans.items():
            name = plan.trial.name
            done = [client.submit(run_chunk, plan.trial, c, str(out),
                                  key=f"chunk-{name}-{c.index}-{token}") for c in plan.missing]
            run.computed_chunks += len(done)
            future = client.submit(finish_trial, plan.trial, plan.chunks, plan.fingerprint,
                                   str(out), *done, key=f"finish-{name}-{token}")
            finishing[future] = k
        for future in as_completed(list(finishing)):
            k = finishing[future]
            trial = plans[k].trial
            name = trial.name
            try:
                data = future.result()
            except Exception as exc:  # noqa: BLE001 - a task's crash fails only its trial
                outcomes[k] = _failed(name, trial.target, trial.guidewire,
                                      f"{type(exc).__name__}: {exc}")
            else:
                outcomes[k] = _outcome(data)
                for warning in data.get("warnings", []):
                    echo(f"{name}: warning: {warning}")
            bar.trial_done()
            if outcomes[k].status != "done":
                echo(f"{name}: failed: {outcomes[k].error}")
        client.unsubscribe_topic(PROGRESS_TOPIC)
    return outcomes
