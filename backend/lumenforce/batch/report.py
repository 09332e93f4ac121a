"""The study report of `lumenforce batch`: the paper's Table I/II metrics by target artery and
by guidewire (mean, STD with ddof = 1, n over the done trials) as CSV, JSON, PNG and one HTML
page in DIR/study/. Every file is written whole to a temporary name, then renamed into place,
so an interrupted run leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lumenforce.errors import LumenForceError
from lumenforce.io.trial_files import WITH_FORCES, OutputError, format_cell
from lumenforce.service.config import TARGETS
from lumenforce.service.messages import contact_sum
from lumenforce.service.storage.metrics import (
    SUMMARY_METRICS,
    consistency_metrics,
    resultant_metrics,
    target_report,
)
from lumenforce.values import plain

from .state import write_atomic

STATUSES = ("done", "failed")
UNKNOWN = "unknown"
PLOT_METRICS = ("max_cf_N", "mean_cf_N", "cf_time_integral_Ns")
"""The contact-force metrics plotted by group (plus resultant_max_N where a trial has it)."""
HTML_METRICS = ("max_cf_N", "mean_cf_N", "cf_time_integral_Ns", "resultant_max_N",
                "shape_rmse_mm", "consistency_mean_N")
"""The main metrics of the HTML tables."""
TRIAL_COLUMNS = ("name", "target", "guidewire", "status", "error", *SUMMARY_METRICS)
UNITS = {"N": "N", "Ns": "N·s", "mm": "mm", "s": "s"}


class ReportError(LumenForceError):
    """A trial's outputs that the report cannot read; the message names the file."""


@dataclass(frozen=True)
class TrialOutcome:
    """One trial of a study as the report sees it."""

    name: str
    target: str
    guidewire: str
    status: str
    error: str | None = None
    metrics: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ReportError(f"trial {self.name}: status {self.status!r} is not one of "
                              f"{', '.join(STATUSES)}")


# -- one trial's metrics ------------------------------------------------------------------
def _read_csv(path: Path, columns: Sequence[str]) -> list[dict[str, str]]:
    """The rows of a CSV file that must have `columns`; ReportError naming file and column."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in columns if c not in (reader.fieldnames or [])]
            if missing:
                raise ReportError(f"{path}: missing column(s) {', '.join(missing)}")
            return list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise ReportError(f"{path}: cannot be read ({reason})") from None


def _number(path: Path, line: int, column: str, text: str | None) -> float | None:
    """A CSV cell as a float, None when empty; ReportError naming file, line and column."""
    if text is None or not text.strip():
        return None
    try:
        return float(text)
    except ValueError:
        raise ReportError(f"{path}, line {line}: {column} = {text!r} is not a number") from None


def _columns(path: Path, numbers: Sequence[str], texts: Sequence[str] = ()) -> dict[str, list]:
    """A CSV file's columns: `numbers` as floats (None when empty), `texts` as read."""
    rows = _read_csv(path, (*numbers, *texts))
    out = {c: [_number(path, k, c, r[c]) for k, r in enumerate(rows, start=2)] for c in numbers}
    return out | {c: [r[c] for r in rows] for c in texts}


def _force_sums(trial_dir: Path) -> tuple[list[Any], list[tuple[Any, Any]]]:
    """Frame times and each frame's estimated (fx, fy) on the phantom (`contact_sum`, as the
    recorder stores it): 0 for a frame with forces but no contacts, None without forces."""
    frames = _columns(trial_dir / "frames.csv", ("frame", "t_s"), ("status",))
    contacts = _columns(trial_dir / "contacts.csv", ("frame", "fx_N", "fy_N"))
    by_frame: dict[float | None, list[dict[str, float]]] = defaultdict(list)
    for line, (frame, fx, fy) in enumerate(zip(*contacts.values(), strict=True), start=2):
        if fx is None or fy is None:
            raise ReportError(f"{trial_dir / 'contacts.csv'}, line {line}: no fx_N or fy_N")
        by_frame[frame].append({"fx_N": fx, "fy_N": fy})
    return frames["t_s"], [contact_sum(by_frame[f]) if s in WITH_FORCES else (None, None)
                           for f, s in zip(frames["frame"], frames["status"], strict=True)]


def trial_metrics(trial_dir: Path, resultant_csv: Path | None) -> dict[str, Any]:
    """summary.json of an analysed trial folder plus, with an existing F/T file resultant_csv,
    resultant_metrics and consistency_metrics (estimate against sensor, as store.summary)."""
    path = Path(trial_dir) / "summary.json"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{path}: no summary.json (not an analysed trial folder)") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReportError(f"{path}: cannot be read ({exc})") from None
    if not isinstance(summary, dict):
        raise ReportError(f"{path}: is not a JSON object")
    if resultant_csv is None or not Path(resultant_csv).exists():
        return summary
    res = _columns(Path(resultant_csv), ("t_s", "fx_N", "fy_N", "fz_N"))
    t_s, sums = _force_sums(Path(trial_dir))
    summary.update(resultant_metrics(res["t_s"], res["fx_N"], res["fy_N"], res["fz_N"]))
    summary.update(consistency_metrics(t_s, [s[0] for s in sums], [s[1] for s in sums],
                                       res["t_s"], res["fx_N"], res["fy_N"]))
    return summary


# -- the study ------------------------------------------------------------------------------
def _write(path: Path, data: str | bytes) -> None:
    """Write path whole (state.write_atomic); OutputError naming it when it cannot be."""
    try:
        write_atomic(path, data.encode("utf-8") if isinstance(data, str) else data)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _order(label: str, by: str) -> tuple[int, int, str]:
    """Sort key: targets in TARGETS' order, then other labels sorted, "unknown" last."""
    known = TARGETS.index(label) if by == "target" and label in TARGETS else len(TARGETS)
    return (label == UNKNOWN, known, label)


def _groups(outcomes: Sequence[TrialOutcome], by: str) -> list[dict[str, Any]]:
    """Per group of `by` (target or guidewire): its trials and the metrics of the done ones."""
    members: dict[str, list[TrialOutcome]] = defaultdict(list)
    for o in outcomes:
        members[getattr(o, by) or UNKNOWN].append(o)
    out = []
    for label in sorted(members, key=lambda g: _order(g, by)):
        trials = members[label]
        done = [dict(o.metrics) for o in trials if o.status == "done"]
        out.append({by: label, "n_trials": len(trials), "done": len(done),
                    "failed": len(trials) - len(done), "trials": [o.name for o in trials],
                    "metrics": target_report(done, SUMMARY_METRICS)})
    return out


def _csv(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([format_cell(plain(v)) for v in row] for row in rows)
    return buf.getvalue()


def _label(key: str) -> str:
    """"max_cf_N" -> "max CF [N]": the unit at the end of a metric's name in brackets."""
    name, _, unit = key.rpartition("_")
    words = " ".join(w.upper() if w in ("cf", "rmse") else w for w in name.split("_"))
    return f"{words} [{UNITS[unit]}]" if name and unit in UNITS else key


def _plot(groups: Sequence[dict[str, Any]], by: str, keys: Sequence[str]) -> bytes:
    """PNG bar chart: per metric a panel, per group its mean with STD error bar and n."""
    fig = Figure(figsize=(4.2 * len(keys), 4.2), dpi=100)
    FigureCanvasAgg(fig)  # Agg, drawn off-screen; not in pyplot's registry, nothing to close
    labels = [str(g[by]) for g in groups]
    for k, key in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), k + 1)
        stats = [g["metrics"][key] for g in groups]
        bars = ax.bar(range(len(groups)), [s["mean"] or 0.0 for s in stats],
                      yerr=[math.nan if s["std"] is None else s["std"] for s in stats],
                      capsize=4, color="C0", alpha=0.8)  # NaN: no error bar (n < 2)
        ax.bar_label(bars, [f"n={s['n']}" for s in stats], padding=2, fontsize="small")
        if not any(s["n"] for s in stats):
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center")
        ax.set_xticks(range(len(groups)), labels, rotation=30, ha="right")
        ax.set_title(_label(key), fontsize="medium")
        ax.margins(y=0.12)  # room for the n labels above the error bars
        ax.set_ylim(bottom=0.0)
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _fmt(x: Any) -> str:
    return "–" if x is None else f"{x:.4g}" if isinstance(x, float) else html.escape(str(x))


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """An HTML table; head is escaped here, cells must be escaped HTML already."""
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{th}</tr>{body}</table>"


def _group_table(groups: Sequence[dict[str, Any]], by: str) -> str:
    def cell(m: Mapping[str, Any]) -> str:
        return _fmt(m["mean"]) + ("" if m["std"] is None else f" ± {_fmt(m['std'])}")
    rows = [[html.escape(g[by]), str(g["done"]), *(cell(g["metrics"][k]) for k in HTML_METRICS)]
            for g in groups]
    return _table([by, "n", *(f"{_label(k)} (mean ± STD)" for k in HTML_METRICS)], rows)


def _html(study: Mapping[str, Any], outcomes: Sequence[TrialOutcome]) -> str:
    """The one-page summary: counts, the group tables and plots, failures, all trials."""
    e, counts = html.escape, study["trials"]
    failures = "".join(f"<li><b>{e(f['name'])}</b>: <code>{e(f['error'] or '')}</code></li>"
                       for f in study["failures"]) or "<li>none</li>"
    trials = _table(["trial", "target", "guidewire", "status", *map(_label, HTML_METRICS)], [
        [f'<a href="../{e(quote(o.name))}/{"summary.json" if o.status == "done" else ""}">'
         f"{e(o.name)}</a>", e(o.target), e(o.guidewire), e(o.status),
         *(_fmt(plain(o.metrics.get(k))) for k in HTML_METRICS)] for o in outcomes])
    sections = "".join(
        f"<h2>By {by}</h2>{_group_table(study['by_' + by], by)}"
        f'<p><img src="by_{by}.png" alt="metrics by {by}"></p>' for by in ("target", "guidewire"))
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{e(study['title'])}</title><style>body{{font-family:sans-serif;margin:2em}}"
            "table{border-collapse:collapse}td,th{border:1px solid #999;padding:.2em .5em}"
            "img{max-width:100%}</style></head><body>"
            f"<h1>{e(study['title'])}</h1><p>{counts['total']} trials: {counts['done']} done, "
            f"{counts['failed']} failed.</p>{sections}<h2>Failures</h2><ul>{failures}</ul>"
            f"<h2>Trials</h2>{trials}</body></html>\n")


def write_study_report(outcomes: Sequence[TrialOutcome], out_dir: Path, title: str = "Study"
                       ) -> dict[str, Any]:
    """Write the report into out_dir (created if missing) and return what study.json holds."""
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create ({exc.strerror or exc})") from None
    done = sum(o.status == "done" for o in outcomes)
    study: dict[str, Any] = {
        "title": title,
        "trials": {"total": len(outcomes), "done": done, "failed": len(outcomes) - done},
        "failures": [{"name": o.name, "error": o.error} for o in outcomes
                     if o.status == "failed"],
        "by_target": _groups(outcomes, "target"), "by_guidewire": _groups(outcomes, "guidewire"),
        "metrics": list(SUMMARY_METRICS)}
    has_resultant = any(g["metrics"]["resultant_max_N"]["n"] for g in study["by_target"])
    keys = (*PLOT_METRICS, "resultant_max_N") if has_resultant else PLOT_METRICS
    _write(out_dir / "trials.csv", _csv(TRIAL_COLUMNS, [
        (o.name, o.target, o.guidewire, o.status, o.error,
         *(o.metrics.get(k) for k in SUMMARY_METRICS)) for o in outcomes]))
    for by in ("target", "guidewire"):
        _write(out_dir / f"by_{by}.csv", _csv((by, "metric", "n", "mean", "std"), [
            (g[by], key, m["n"], m["mean"], m["std"])
            for g in study[f"by_{by}"] for key, m in g["metrics"].items()]))
        _write(out_dir / f"by_{by}.png", _plot(study[f"by_{by}"], by, keys))
    _write(out_dir / "study.json", json.dumps(study, indent=1, allow_nan=False) + "\n")
    _write(out_dir / "index.html", _html(study, outcomes))
    return study
