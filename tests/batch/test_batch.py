"""`lumenforce batch` on a local Dask cluster of 2 worker processes: the same results as
`lumenforce analyze` run trial by trial, resuming what a run left, failed trials reported
without stopping the others, and a worker killed mid-chunk retried by the scheduler."""

from __future__ import annotations

import json
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from lumenforce.analysis.config import load_trial_config
from lumenforce.analysis.run import analyze_video
from lumenforce.batch.chunks import PROGRESS_TOPIC
from lumenforce.batch.runner import StudyRun, local_cluster, run_study
from lumenforce.batch.state import STATE_FOLDER
from lumenforce.batch.study import StudyError, load_study

from .trials import read_rows, render_trial, same_outputs, write_study

distributed = pytest.importorskip("distributed")

# trial -> (scene, frames, target); "long" has more frames than a chunk: it runs in 3 chunks
TRIALS = {"rcca-a": (0, 6, "RCCA"), "rsa-a": (1, 5, "RSA"), "rcca-b": (2, 4, "RCCA"),
          "long": (0, 14, "LCCA")}
CHUNK = {"chunk_frames": 6, "warmup_frames": 2}
OVERRIDES = {"guidewire": {"profile": "standard-035"}}


@pytest.fixture(scope="module")
def cluster() -> Iterator[object]:
    """A local cluster of 2 worker processes with one thread each, as batch starts by
    default (shared by the tests of this module)."""
    with local_cluster(2, dashboard_address=":0") as local:
        yield local


def _study(root: Path, trials: dict[str, tuple[int, int, str]] = TRIALS, **kwargs) -> Path:
    entries = []
    for seed, (name, (scene, frames, target)) in enumerate(trials.items()):
        render_trial(root / name, scene, frames, seed=seed)
        entries.append({"name": name, "input": f"{name}/frames", "config": f"{name}/trial.toml",
                        "fps": 30.0, "target": target})
    return write_study(root / "STUDY.toml", entries, **kwargs)


def _run(study: Path, out: Path, cluster: object) -> StudyRun:
    return run_study(study, out, scheduler=cluster.scheduler_address,  # type: ignore[attr-defined]
                     echo=lambda _m: None, show_progress=False)


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory, cluster: object
              ) -> tuple[Path, Path, StudyRun]:
    root = tmp_path_factory.mktemp("study")
    study = _study(root, batch=CHUNK, overrides=OVERRIDES)
    out = root / "out"
    return study, out, _run(study, out, cluster)


def _analyze_with_overrides(root: Path, name: str, out: Path) -> Path:
    """`analyze` of one trial, its trial.toml edited as the study's overrides say."""
    config = root / name / "trial.toml"
    edited = root / name / "trial_overridden.toml"
    edited.write_text(config.read_text().replace('profile = "stiff-035"',
                                                 'profile = "standard-035"'))
    assert load_trial_config(edited).guidewire.profile == "standard-035"
    analyze_video(root / name / "frames", edited, out, fps=30.0, warn=lambda _m: None)
    return out


def test_each_trial_has_the_outputs_analyze_writes_for_it(first_run, tmp_path):
    study, out, run = first_run
    assert [o.status for o in run.outcomes] == ["done"] * len(TRIALS)
    assert run.computed_chunks == 3 + 3 and run.kept_chunks == 0
    for name in ("rcca-a", "rsa-a", "rcca-b"):  # one chunk each: exactly analyze's results
        same_outputs(_analyze_with_overrides(study.parent, name, tmp_path / name), out / name)


def test_a_chunked_trial_continues_its_contact_ids_across_chunk_borders(first_run, tmp_path):
    study, out, _run_ = first_run
    reference = _analyze_with_overrides(study.parent, "long", tmp_path / "long")
    one_pass = read_rows(reference / "contacts.csv")
    chunked = read_rows(out / "long" / "contacts.csv")
    assert [(r["frame"], r["contact_id"]) for r in chunked] == [
        (r["frame"], r["contact_id"]) for r in one_pass]
    for a, b in zip(one_pass, chunked, strict=True):  # the warm start is the one-pass state
        assert float(b["f_N"]) == pytest.approx(float(a["f_N"]), rel=1e-6, abs=1e-9)
    assert len(read_rows(out / "long" / "frames.csv")) == 14


def test_the_study_report_groups_the_trials_by_target_and_guidewire(first_run):
    _study_, out, run = first_run
    report = json.loads((out / "study" / "study.json").read_text())
    assert report["trials"] == {"total": 4, "done": 4, "failed": 0}
    by_target = {g["target"]: g for g in report["by_target"]}
    assert by_target["RCCA"]["n_trials"] == 2 and sorted(by_target["RCCA"]["trials"]) == [
        "rcca-a", "rcca-b"]
    peaks = [json.loads((out / n / "summary.json").read_text())["max_cf_N"]
             for n in ("rcca-a", "rcca-b")]
    assert by_target["RCCA"]["metrics"]["max_cf_N"]["mean"] == pytest.approx(sum(peaks) / 2)
    assert [g["guidewire"] for g in report["by_guidewire"]] == ["standard-035"]
    assert report == run.report
    for name in ("index.html", "by_target.csv", "by_guidewire.csv", "trials.csv",
                 "by_target.png", "by_guidewire.png"):
        assert (out / "study" / name).stat().st_size > 0


def _mtimes(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")
            if p.is_file() and STATE_FOLDER not in p.parts and "study" not in p.parts}


def test_a_rerun_does_only_what_is_missing(first_run, tmp_path, cluster):
    study, first_out, _first = first_run
    out = tmp_path / "out"
    shutil.copytree(first_out, out)  # copy2: the files keep their times
    before = _mtimes(out)
    again = _run(study, out, cluster)
    assert again.computed_chunks == 0 and sorted(again.finished_before) == sorted(TRIALS)
    assert _mtimes(out) == before  # nothing rewritten

    # an interrupted run: "long" lost its middle chunk and was never finished, and the
    # finished "rsa-a" lost its output folder
    state = out / STATE_FOLDER
    (state / "long" / "chunk_00001.pkl").unlink()
    (state / "long" / "done.json").unlink()
    shutil.rmtree(out / "long")
    shutil.rmtree(out / "rsa-a")
    resumed = _run(study, out, cluster)
    assert resumed.computed_chunks == 1 and resumed.kept_chunks == 2 + 1  # long, rsa-a
    assert sorted(resumed.finished_before) == ["rcca-a", "rcca-b"]
    for name in TRIALS:
        same_outputs(first_out / name, out / name)

    # another setting is another result: everything is analysed again
    write_study(study.with_name("STUDY2.toml"), [
        {"name": "rcca-a", "input": "rcca-a/frames", "config": "rcca-a/trial.toml",
         "fps": 30.0}], batch=CHUNK, overrides={"guidewire": {"profile": "stiff-035"}})
    changed = _run(study.with_name("STUDY2.toml"), out, cluster)
    assert changed.computed_chunks == 1 and changed.finished_before == []


def test_a_failed_trial_is_reported_and_the_others_finish(tmp_path, cluster):
    study = _study(tmp_path, {"good": (0, 4, "RCCA"), "broken": (1, 5, "RSA")}, batch=CHUNK)
    frame = tmp_path / "broken" / "frames" / "frame_0003.png"
    intact = frame.read_bytes()
    frame.write_bytes(b"not a png")
    text = study.read_text() + ('[[trial]]\nname = "no-config"\ninput = "good/frames"\n'
                                'config = "missing/trial.toml"\n')
    study.write_text(text)
    out = tmp_path / "out"
    run = _run(study, out, cluster)
    status = {o.name: o for o in run.outcomes}
    assert status["good"].status == "done"
    assert status["broken"].status == "failed" and "frame 3" in status["broken"].error
    assert "frame_0003.png" in status["broken"].error
    assert status["no-config"].status == "failed" and "trial.toml" in status["no-config"].error
    # the failed trial keeps the frames before its bad one, as analyze does
    assert len(read_rows(out / "broken" / "frames.csv")) == 3
    report = json.loads((out / "study" / "study.json").read_text())
    assert report["trials"] == {"total": 3, "done": 1, "failed": 2}
    assert {f["name"] for f in report["failures"]} == {"broken", "no-config"}

    frame.write_bytes(intact)  # mended: the rerun does the broken trial, and only it
    study.write_text(text.split('[[trial]]\nname = "no-config"')[0])
    mended = _run(study, out, cluster)
    assert [o.status for o in mended.outcomes] == ["done", "done"]
    assert mended.finished_before == ["good"] and mended.computed_chunks == 1
    assert len(read_rows(out / "broken" / "frames.csv")) == 5


def _events(client: object) -> list[dict]:
    return [msg for _t, msg in client.get_events(PROGRESS_TOPIC)]  # type: ignore[attr-defined]


def test_a_worker_killed_mid_chunk_is_retried_and_the_results_are_whole(tmp_path, cluster):
    study = _study(tmp_path, {"slow": (1, 60, "RSA")}, batch={"chunk_frames": 0})
    out = tmp_path / "out"
    result: dict[str, StudyRun] = {}
    runner = threading.Thread(target=lambda: result.update(run=_run(study, out, cluster)))
    with distributed.Client(cluster.scheduler_address) as client:  # type: ignore[attr-defined]
        client.get_events(PROGRESS_TOPIC)  # the topic exists before the batch runs
        seen_before = len(_events(client))
        runner.start()
        deadline = time.monotonic() + 300
        victim = None
        while victim is None:  # polling with a deadline: the chunk has done 20 frames
            assert time.monotonic() < deadline, "the chunk never reported 20 frames"
            mine = [e for e in _events(client)[seen_before:] if e["trial"] == "slow"]
            if mine and mine[-1]["frames"] >= 20:
                busy = {w: keys for w, keys in client.processing().items()
                        if any(str(k).startswith("chunk-slow") for k in keys)}
                if busy:
                    victim = next(iter(busy))
            time.sleep(0.1)  # polling cadence
        pid = client.run(os.getpid, workers=[victim])[victim]
        os.kill(pid, signal.SIGKILL)
        runner.join(timeout=600)
        assert not runner.is_alive()
        counts = [e["frames"] for e in _events(client)[seen_before:] if e["trial"] == "slow"]
    run = result["run"]
    assert run.outcomes[0].status == "done"
    # the chunk started again from its first frame on another worker, and finished
    assert any(b < a for a, b in zip(counts, counts[1:], strict=False)), counts
    assert counts[-1] == 60
    reference = tmp_path / "reference"
    analyze_video(tmp_path / "slow" / "frames", tmp_path / "slow" / "trial.toml", reference,
                  fps=30.0, warn=lambda _m: None)
    same_outputs(reference, out / "slow")


@pytest.mark.parametrize(("text", "key", "reason"), [
    ("[[trial]]\ninput = 'a'\n", "trial[0]", "give config"),
    ("[[trial]]\ninput = 'a'\nconfig = 'a.toml'\nspeed = 3\n", "trial[0].speed",
     "Extra inputs"),
    ("[[trial]]\ninput = 'a/v.mp4'\nconfig = 'a.toml'\n[[trial]]\ninput = 'a/w.mp4'\n"
     "config = 'a.toml'\n", "trial[1].name", "also trial [0]'s name"),
    ("[[trial]]\ntrial_id = 3\ninput = 'v.mp4'\n", "trial[0].database", "needs a database"),
    ("[[trial]]\ninput = 'a'\nconfig = 'a.toml'\n[overrides.calibration]\nmm_per_px = 1\n",
     None, "overrides.calibration: not overridable"),
    ("[[trial]]\nname = 'study'\ninput = 'a'\nconfig = 'a.toml'\n", "trial[0].name",
     "cannot name an output folder"),
    ("trial = 3\n", "trial", "valid list"),
    ("[batch]\nchunk_frames = -1\n[[trial]]\ninput = 'a'\nconfig = 'a.toml'\n",
     "batch.chunk_frames", ">= 0"),
])
def test_an_unusable_study_file_names_the_key(tmp_path, text, key, reason):
    path = tmp_path / "STUDY.toml"
    path.write_text(text)
    with pytest.raises(StudyError) as caught:
        load_study(path)
    assert caught.value.path == str(path)
    if key is not None:
        assert caught.value.key == key
    assert reason in str(caught.value)


class _Cluster:
    """A client's stand-in that answers client.run with given per-worker versions."""

    def __init__(self, versions: dict[str, str | None]) -> None:
        self.versions = versions
        self.scheduler = type("Scheduler", (), {"address": "tcp://head:8786"})()

    def run(self, function):
        assert function() is not None  # it finds this LumenForce here
        return self.versions


def test_workers_of_another_lumenforce_are_refused_by_name():
    from lumenforce import __version__
    from lumenforce.batch.runner import BatchError, check_workers

    check_workers(_Cluster({"tcp://a:1": __version__, "tcp://b:1": __version__}))
    with pytest.raises(BatchError, match=r"tcp://b:1 \(no lumenforce\), tcp://c:1 \(0\.0\.1\)"):
        check_workers(_Cluster({"tcp://a:1": __version__, "tcp://b:1": None,
                                "tcp://c:1": "0.0.1"}))
    with pytest.raises(BatchError, match="tcp://head:8786 has no workers"):
        check_workers(_Cluster({}))


def test_known_targets_are_spelled_as_the_service_spells_them():
    from lumenforce.batch.study import target_label

    assert [target_label(t) for t in ("rcca", " Lsa ", "aorta", None, "")] == [
        "RCCA", "LSA", "aorta", "unknown", "unknown"]


def test_the_local_workers_keep_glibcs_adaptive_mmap_threshold(cluster):
    """Dask's MALLOC_TRIM_THRESHOLD_ is not set in batch's workers (runner.WORKER_DASK_CONFIG:
    with it, each frame-sized array is mapped and zeroed afresh, 20-25 % slower)."""
    def trim_threshold() -> str | None:
        return os.environ.get("MALLOC_TRIM_THRESHOLD_")

    with distributed.Client(cluster.scheduler_address) as client:  # type: ignore[attr-defined]
        assert set(client.run(trim_threshold).values()) == {None}


def test_a_second_run_into_the_same_folder_is_refused_while_one_runs(tmp_path):
    from lumenforce.batch.state import OutputInUse, output_lock

    with output_lock(tmp_path), pytest.raises(OutputInUse, match=f"pid {os.getpid()}"):
        with output_lock(tmp_path):
            pass
    with output_lock(tmp_path):  # released: the next run takes it
        pass


def test_a_damaged_kept_chunk_fails_its_trial_once_and_is_redone(first_run, tmp_path, cluster):
    study, first_out, _first = first_run
    out = tmp_path / "out"
    shutil.copytree(first_out, out)
    state = out / STATE_FOLDER / "long"
    (state / "done.json").unlink()
    (state / "chunk_00002.pkl").write_bytes(b"half a pickle")
    damaged = _run(study, out, cluster)
    long = next(o for o in damaged.outcomes if o.name == "long")
    assert long.status == "failed" and "chunk 2's result is missing or damaged" in long.error
    redone = _run(study, out, cluster)
    assert redone.computed_chunks == 1 and [o.status for o in redone.outcomes] == ["done"] * 4
    same_outputs(first_out / "long", out / "long")
