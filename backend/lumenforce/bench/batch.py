"""`lumenforce bench batch`: how `lumenforce batch` scales, and what chunking costs.

On copies of a recorded twin trial (`lumenforce simulate`, RCCA in the aortic arch, cached):
1. one process: `analyze` of each trial, one after the other (the reference rate);
2. the same trials as a study on a local Dask cluster of 1..N worker processes (one thread
   each, split by trial): frames/s, speed-up over the one process and efficiency = speed-up /
   workers, timed from submission (the cluster is started before);
3. chunking: the trial in chunks of C frames, warm-started from W frames before each border
   (and from none), against its one-pass analysis: contacts matched per frame by arc length,
   how many keep the one-pass id, and the force differences.
"""

from __future__ import annotations

import csv
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

MATCH_S_MM = 1.0  # a contact of the two runs is the same one within this arc length


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def chunk_agreement(one_pass: list[dict[str, str]], chunked: list[dict[str, str]]
                    ) -> dict[str, Any]:
    """Contacts of a chunked run against one pass over the same frames: matched per frame by
    arc length (within MATCH_S_MM, nearest first), the share of matched contacts with the
    one-pass id, |dF| [N] (median, max) and |dF| / F, and the contacts found by only one."""
    def by_frame(rows: list[dict[str, str]]) -> dict[int, list[dict[str, str]]]:
        out: dict[int, list[dict[str, str]]] = {}
        for row in rows:
            out.setdefault(int(row["frame"]), []).append(row)
        return out

    a, b = by_frame(one_pass), by_frame(chunked)
    same_id, diffs, rel, unmatched = 0, [], [], 0
    for frame in sorted(set(a) | set(b)):
        left, right = list(a.get(frame, [])), list(b.get(frame, []))
        for row in left:
            gaps = [abs(float(row["s_mm"]) - float(r["s_mm"])) for r in right]
            if not gaps or min(gaps) > MATCH_S_MM:
                unmatched += 1
                continue
            match = right.pop(int(np.argmin(gaps)))
            same_id += row["contact_id"] == match["contact_id"]
            f_a, f_b = float(row["f_N"]), float(match["f_N"])
            diffs.append(abs(f_a - f_b))
            rel.append(abs(f_a - f_b) / f_a if f_a > 0 else 0.0)
        unmatched += len(right)
    n = len(diffs)
    return {"matched": n, "unmatched": unmatched,
            "same_id": same_id / n if n else math.nan,
            "median_df_N": float(np.median(diffs)) if n else math.nan,
            "max_df_N": float(np.max(diffs)) if n else math.nan,
            "max_rel_df": float(np.max(rel)) if n else math.nan}


def _twin_trial(folder: Path, echo: Callable[[str], None]) -> Path:
    """The recorded twin trial in folder (simulated once)."""
    from ..sim.trial import simulate_trial

    trial = folder / "twin-rcca"
    if not (trial / "video.mp4").is_file():
        echo(f"simulating the RCCA cannulation into {trial} (once) ...")
        simulate_trial("aortic-arch", "rcca", trial)
    return trial


def _study(folder: Path, trial: Path, names: list[str], chunk_frames: int, warmup: int
           ) -> Path:
    lines = ['title = "bench batch"', "[batch]", f"chunk_frames = {chunk_frames}",
             f"warmup_frames = {warmup}"]
    for name in names:
        lines += ["[[trial]]", f'name = "{name}"', f'input = "{trial / "video.mp4"}"',
                  f'config = "{trial / "trial.toml"}"', 'target = "RCCA"']
    path = folder / f"study-{len(names)}-{chunk_frames}-{warmup}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _batch(study: Path, out: Path, workers: int) -> float:
    """Seconds of `batch` of the study on a started local cluster of `workers`."""
    from ..batch.runner import local_cluster, run_study

    with local_cluster(workers, dashboard_address=":0") as cluster:
        t0 = time.perf_counter()
        run = run_study(study, out, scheduler=cluster.scheduler_address,
                        echo=lambda _m: None, show_progress=False)
        seconds = time.perf_counter() - t0
    failed = [f"{o.name}: {o.error}" for o in run.failed]
    if failed:
        raise RuntimeError("bench batch: trials failed: " + "; ".join(failed))
    return seconds


def run_batch_bench(workers: int | None = None, trials: int = 4, chunk_frames: int = 100,
                    warmup_frames: int = 30, folder: Path | None = None,
                    echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the three parts (module docstring); prints tables, returns the figures."""
    from ..analysis.run import analyze_video

    most = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="lumenforce-bench-batch-") as tmp:
        work = Path(tmp)
        trial = _twin_trial(folder or work, echo)
        frames = 0
        rates, cores = [], []
        for k in range(trials):
            t0, cpu0 = time.perf_counter(), time.process_time()
            analyze_video(trial / "video.mp4", trial / "trial.toml", work / f"one-{k}",
                          warn=lambda _m: None)
            seconds = time.perf_counter() - t0
            cores.append((time.process_time() - cpu0) / seconds)
            frames = len(_rows(work / f"one-{k}" / "frames.csv"))
            rates.append(frames / seconds)
        one = statistics.median(rates)
        # analyze's process is not one core: FFmpeg decodes and OpenCV filters in threads
        echo(f"{trials} trials of {frames} frames; one process (analyze, one after the other): "
             f"median {one:.1f} frames/s, using {statistics.median(cores):.2f} cores")
        echo(f"{'workers':>7} {'frames/s':>9} {'speed-up':>9} {'efficiency':>10} "
             f"{'vs 1 worker':>11}")
        scaling: list[dict[str, Any]] = []
        names = [f"t{k}" for k in range(trials)]
        for n in sorted({1, most}) if most > 1 else [1]:
            seconds = _batch(_study(work, trial, names, 0, 0), work / f"batch-{n}", n)
            rate = trials * frames / seconds
            single = scaling[0]["frames_per_s"] if scaling else rate
            scaling.append({"workers": n, "frames_per_s": rate, "speedup": rate / one,
                            "efficiency": rate / one / n,
                            "efficiency_vs_1_worker": rate / single / n})
            echo(f"{n:7d} {rate:9.1f} {rate / one:8.2f}x {rate / one / n:10.2f} "
                 f"{rate / single / n:11.2f}")
        reference = _rows(work / "one-0" / "contacts.csv")
        chunking = []
        echo(f"chunks of {chunk_frames} frames against one pass ({len(reference)} contacts):")
        echo(f"{'warm-up':>7} {'same id':>8} {'median |dF|':>12} {'max |dF|':>10} "
             f"{'max |dF|/F':>10} {'unmatched':>9}")
        for warm in (warmup_frames, 0):
            out = work / f"chunked-{warm}"
            _batch(_study(work, trial, ["twin"], chunk_frames, warm), out, most)
            figures = chunk_agreement(reference, _rows(out / "twin" / "contacts.csv"))
            figures["warmup_frames"] = warm
            chunking.append(figures)
            echo(f"{warm:7d} {100 * figures['same_id']:7.1f}% "
                 f"{1e3 * figures['median_df_N']:9.3f} mN {1e3 * figures['max_df_N']:7.3f} mN "
                 f"{100 * figures['max_rel_df']:9.2f}% {figures['unmatched']:9d}")
    return {"one_process_frames_per_s": one, "frames": frames, "trials": trials,
            "scaling": scaling, "chunking": chunking, "chunk_frames": chunk_frames}
