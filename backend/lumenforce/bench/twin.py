"""`lumenforce bench twin`: force fidelity of the whole image-to-force chain on the digital twin.

Each trial is what a user does: `lumenforce simulate` a scripted cannulation (H.264 video,
roadmap, trial.toml, the simulator's true contacts), then `lumenforce analyze` its video. Each
true contact of at least MIN_TRUTH_N is matched to the nearest estimate of the same frame within
MATCH_MM (one to one) and the normal forces compared. Printed per trial and pooled: the median
|error| by force band, the signed median (the bias), the recall (matched / true), each trial's
maximal CF against the truth and how far apart the two are, the frame-to-frame jitter of the
maximal CF (|change of the estimate - change of the truth| between neighbouring frames, p95),
and the frames whose model missed the measured wire (flagged, kept out of the maxima).
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.compare import Matches, match_contacts, read_contacts

MIN_TRUTH_N = 0.005
MATCH_MM = 3.0
BANDS_N = ((0.005, 0.030), (0.030, 0.100), (0.100, math.inf))
SCENARIOS = ("rcca", "rsa", "lcca", "lsa")
PHANTOMS = ("aortic-arch", "bovine-arch")
ALL_TRIALS = tuple((p, s) for p in PHANTOMS for s in SCENARIOS)
# about 10 minutes on 2 cores: both phantoms, the arteries whose paths have the hardest
# contacts (the right carotid's end-on tip against the brachiocephalic wall, the subclavians)
DEFAULT_TRIALS = (("aortic-arch", "rcca"), ("aortic-arch", "lsa"), ("bovine-arch", "rsa"),
                  ("bovine-arch", "lsa"))
TARGETS = {"median": 0.05, "signed": 0.02, "strong": 0.07, "recall": 0.95, "max_cf": 0.10,
           "max_cf_mm": 5.0}
COVERAGE_RANGE = (0.85, 0.95)  # issue 17: of true forces inside their 90 % interval, per band


def interval_figures(matches: Matches) -> dict[str, Any]:
    """The 90 % intervals' coverage of the true |F| and their median width relative to the
    estimate: over all matched contacts with an interval and per force band."""
    return {"all": matches.coverage(BANDS_N[0][0]),
            "bands": [matches.coverage(lo, hi) for lo, hi in BANDS_N]}


def _read_frames(path: Path) -> list[dict[str, Any]]:
    with path.open(newline="") as f:
        return [{"frame": int(r["frame"]), "status": r["status"],
                 "max_f_N": float(r["max_f_N"]) if r["max_f_N"] not in ("", None) else math.nan}
                for r in csv.DictReader(f)]


def _band(matches: Matches, lo: float, hi: float) -> dict[str, float]:
    inside = (matches.truth_fn_N >= lo) & (matches.truth_fn_N < hi)
    err = matches.rel_error[inside]
    return {"n": int(inside.sum()),
            "median": float(np.median(np.abs(err))) if len(err) else math.nan}


def score_trial(truth_rows: Sequence[dict[str, float]], estimate_rows: Sequence[dict[str, float]],
                frame_rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The fidelity figures of one trial from its truth, its estimated contacts and its
    frames.csv rows (pure: rows in, numbers out)."""
    counted = {r["frame"] for r in frame_rows if r["status"] == "ok"}
    matches = match_contacts(truth_rows, estimate_rows, MATCH_MM, MIN_TRUTH_N)
    err = matches.rel_error
    strong = matches.truth_fn_N >= 0.030
    truth_top = max(truth_rows, key=lambda r: r["f_N"], default=None)
    shown = [r for r in estimate_rows if r["frame"] in counted]
    est_top = max(shown, key=lambda r: r["f_N"], default=None)
    # the maximal CF frame by frame (0 where there is no contact), for the jitter
    frames = sorted(r["frame"] for r in frame_rows)
    true_max = dict.fromkeys(frames, 0.0)
    for r in truth_rows:
        if r["frame"] in true_max:
            true_max[r["frame"]] = max(true_max[r["frame"]], r["f_N"])
    est_max = {r["frame"]: r["max_f_N"] for r in frame_rows
               if r["frame"] in counted and math.isfinite(r["max_f_N"])}
    jumps = [abs((est_max[b] - est_max[a]) - (true_max[b] - true_max[a]))
             for a, b in zip(frames[:-1], frames[1:], strict=True)
             if a in est_max and b in est_max]
    return {
        "truth": matches.truth, "matched": len(err),
        "recall": len(err) / matches.truth if matches.truth else math.nan,
        "median": float(np.median(np.abs(err))) if len(err) else math.nan,
        "signed": float(np.median(err)) if len(err) else math.nan,
        "strong": float(np.median(np.abs(err[strong]))) if strong.any() else math.nan,
        "bands": [_band(matches, lo, hi) for lo, hi in BANDS_N],
        "true_max_N": truth_top["f_N"] if truth_top else math.nan,
        "est_max_N": est_top["f_N"] if est_top else math.nan,
        "max_cf_error": ((est_top["f_N"] - truth_top["f_N"]) / truth_top["f_N"]
                         if truth_top and est_top else math.nan),
        "max_cf_mm": (math.hypot(est_top["x_mm"] - truth_top["x_mm"],
                                 est_top["y_mm"] - truth_top["y_mm"])
                      if truth_top and est_top else math.nan),
        "jitter_p95_N": float(np.percentile(jumps, 95)) if jumps else math.nan,
        "flagged_frames": sum(r["status"] == "suspect" for r in frame_rows),
        "frames": len(frame_rows),
        "negative_fn": sum(r["fn_N"] < 0 for r in estimate_rows),
        "_matches": matches,
        # the intervals of the frames shown as ok (a suspect frame says its forces may be off)
        "_ok_matches": (ok := match_contacts(truth_rows, shown, MATCH_MM, MIN_TRUTH_N)),
        "intervals": interval_figures(ok),
    }


def pooled(scores: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """The figures over all trials' matched contacts together (maxima: the worst trial)."""
    scores = list(scores)
    matches = Matches.joined([s["_matches"] for s in scores])
    intervals = interval_figures(Matches.joined([s["_ok_matches"] for s in scores]))
    err = matches.rel_error
    strong = matches.truth_fn_N >= 0.030
    return {
        "truth": matches.truth, "matched": len(err),
        "recall": len(err) / matches.truth if matches.truth else math.nan,
        "median": float(np.median(np.abs(err))) if len(err) else math.nan,
        "signed": float(np.median(err)) if len(err) else math.nan,
        "strong": float(np.median(np.abs(err[strong]))) if strong.any() else math.nan,
        "bands": [_band(matches, lo, hi) for lo, hi in BANDS_N],
        "max_cf_error": max((abs(s["max_cf_error"]) for s in scores), default=math.nan),
        "max_cf_mm": max((s["max_cf_mm"] for s in scores), default=math.nan),
        "jitter_p95_N": max((s["jitter_p95_N"] for s in scores), default=math.nan),
        "flagged_frames": sum(s["flagged_frames"] for s in scores),
        "frames": sum(s["frames"] for s in scores),
        "negative_fn": sum(s["negative_fn"] for s in scores),
        "intervals": intervals,
    }


def run_twin_trial(phantom: str, scenario: str, mu: float, seed: int, folder: str
                   ) -> dict[str, Any]:
    """Simulate and analyse one trial in folder; its score and timings (a worker's job)."""
    from ..analysis.run import analyze_video
    from ..sim.trial import simulate_trial

    out = Path(folder) / f"{phantom}-{scenario}"
    t0 = time.perf_counter()
    summary = simulate_trial(phantom, scenario, out, mu=mu, seed=seed)
    t1 = time.perf_counter()
    warnings: list[str] = []
    analyze_video(out / "video.mp4", out / "trial.toml", out / "analysis", warn=warnings.append)
    t2 = time.perf_counter()
    score = score_trial(read_contacts(out / "truth_contacts.csv"),
                        read_contacts(out / "analysis" / "contacts.csv"),
                        _read_frames(out / "analysis" / "frames.csv"))
    score.update(phantom=phantom, scenario=scenario, reached=summary["reached"],
                 simulate_s=t1 - t0, analyze_s=t2 - t1, warnings=warnings)
    return score


def _pct(x: float) -> str:
    return "   -  " if not math.isfinite(x) else f"{100 * x:5.1f}%"


def _row(name: str, s: dict[str, Any]) -> str:
    bands = " ".join(f"{_pct(b['median'])} ({b['n']:4d})" for b in s["bands"])
    return (f"{name:26s} {_pct(s['median'])} {_pct(s['signed'])} {_pct(s['strong'])}  {bands}"
            f"  {s['matched']:5d}/{s['truth']:<5d} {s['recall']:5.3f}")


def report(scores: list[dict[str, Any]], echo: Callable[[str], None]) -> dict[str, Any]:
    """Print the per-trial and pooled tables; the pooled figures with a verdict per target."""
    echo("normal-force error of matched contacts (true >= 5 mN, within 3 mm, same frame)")
    echo(f"{'trial':26s} median signed >=30mN   5-30 mN (n)    30-100 mN (n)  >100 mN (n)"
         "     matched recall")
    for s in scores:
        echo(_row(f"{s['phantom']} {s['scenario']}", s))
    total = pooled(scores)
    echo(_row("pooled", total))
    echo("")
    echo(f"{'trial':26s} max CF est / true (N)  error   apart   jitter p95  flagged  fn<0"
         "   simulate analyse")
    for s in scores:
        echo(f"{s['phantom'] + ' ' + s['scenario']:26s} {s['est_max_N']:7.4f} / "
             f"{s['true_max_N']:7.4f}   {_pct(s['max_cf_error'])} {s['max_cf_mm']:5.1f} mm "
             f"{1e3 * s['jitter_p95_N']:7.1f} mN  {s['flagged_frames']:4d}/{s['frames']:<4d}"
             f" {s['negative_fn']:4d}  {s['simulate_s']:6.0f} s {s['analyze_s']:6.0f} s"
             + ("" if s["reached"] else "  (target not reached)"))
    echo("")
    echo(f"90 % intervals (ok frames): true |F| inside / median width relative to the estimate"
         f"\n{'trial':26s} all              5-30 mN          30-100 mN        >100 mN")
    for name, figures in [*((f"{s['phantom']} {s['scenario']}", s["intervals"])
                            for s in scores), ("pooled", total["intervals"])]:
        cells = [figures["all"], *figures["bands"]]
        echo(f"{name:26s} " + " ".join(f"{_pct(c['coverage'])} {c['width']:4.2f} ({c['n']:4d})"
                                       for c in cells))
    lo_cov, hi_cov = COVERAGE_RANGE
    checks = {
        "median |error| <= 5 %": total["median"] <= TARGETS["median"],
        "signed median within +-2 %": abs(total["signed"]) <= TARGETS["signed"],
        ">= 30 mN median <= 7 %": total["strong"] <= TARGETS["strong"],
        "recall >= 0.95": total["recall"] >= TARGETS["recall"],
        "each max CF within 10 %": total["max_cf_error"] <= TARGETS["max_cf"],
        "each max CF within 5 mm": total["max_cf_mm"] <= TARGETS["max_cf_mm"],
        "90 % intervals hold 85-95 % of true forces in every band": all(
            lo_cov <= b["coverage"] <= hi_cov for b in total["intervals"]["bands"] if b["n"]),
    }
    echo("")
    for name, ok in checks.items():
        echo(f"  {'met    ' if ok else 'NOT met'}  {name}")
    total["targets"] = checks
    return total


def run_twin_bench(trials: Sequence[tuple[str, str]] = DEFAULT_TRIALS, mu: float = 0.05,
                   seed: int = 0, jobs: int | None = None, keep: Path | None = None,
                   echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Simulate and analyse the trials (jobs at a time, each in its own process), print the
    tables; returns the pooled figures with the per-trial scores under "trials"."""
    jobs = jobs or min(len(trials), os.cpu_count() or 1)
    echo(f"bench twin: {len(trials)} trials at mu {mu:g}, seed {seed}, {jobs} at a time "
         "(simulate -> H.264 video -> analyze -> compare with the truth)")
    with tempfile.TemporaryDirectory(prefix="lumenforce-twin-") as tmp:
        folder = str(keep or tmp)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(run_twin_trial, p, s, mu, seed, folder) for p, s in trials]
            scores = []
            for future in futures:
                score = future.result()
                echo(f"  done: {score['phantom']} {score['scenario']} "
                     f"({score['simulate_s']:.0f} s simulate, {score['analyze_s']:.0f} s "
                     "analyse)")
                scores.append(score)
        wall_s = time.perf_counter() - t0
    total = report(scores, echo)
    echo(f"wall time {wall_s:.0f} s" + (f"; trials kept in {keep}" if keep else ""))
    total["trials"] = [{k: v for k, v in s.items() if k != "_matches"} for s in scores]
    total["wall_s"] = wall_s
    return total
