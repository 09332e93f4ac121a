"""PNG plots of a run: per-contact CF tracks over time and the CF map on the vessel wall.

Both take contact rows as written to contacts.csv (mappings with CONTACT_COLUMNS keys; values
numbers or the CSV's strings, '' = missing). Figures are exactly ``size_px`` (W, H) pixels.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from lumenforce.io.trial_files import OutputError

MAX_LEGEND_TRACKS = 12
"""Above this many contacts the legend lists only the maximal-CF band."""


def _num(value: Any) -> float:
    if value is None or (isinstance(value, str) and not value.strip()):
        return float("nan")
    return float(value)


def _columns(rows: Iterable[Mapping[str, Any]], keys: Sequence[str]) -> dict[str, np.ndarray]:
    rows = list(rows)
    return {k: np.array([_num(r.get(k)) for r in rows], dtype=float) for k in keys}


def _figure(size_px: tuple[int, int], dpi: int) -> Figure:
    return Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)


def _save(fig: Figure, path: str | Path, dpi: int) -> None:
    try:
        fig.savefig(Path(path), dpi=dpi, format="png")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None


def _track(frames: np.ndarray, t: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time-ordered (t, f) of one contact with a NaN break wherever frames are skipped."""
    order = np.argsort(frames, kind="stable")
    frames, t, f = frames[order], t[order], f[order]
    gaps = np.flatnonzero(np.diff(frames) > 1) + 1
    return np.insert(t, gaps, np.nan), np.insert(f, gaps, np.nan)


def plot_cf_tracks(path: str | Path, contact_rows: Iterable[Mapping[str, Any]],
                   frame_rows: Iterable[Mapping[str, Any]] | None = None,
                   size_px: tuple[int, int] = (960, 540), dpi: int = 120,
                   title: str | None = None) -> None:
    """CF [N] vs time [s] of each contact_id, over the shaded band under the maximal CF.

    The band is frames.csv's ``max_f_N`` when ``frame_rows`` is given (gaps at failed frames),
    else the per-frame maximum of the contact rows.
    """
    c = _columns(contact_rows, ("frame", "t_s", "contact_id", "f_N"))
    if frame_rows is not None:
        fr = _columns(frame_rows, ("frame", "t_s", "max_f_N"))
        order = np.argsort(fr["frame"], kind="stable")
        band_t, band_f = fr["t_s"][order], fr["max_f_N"][order]
    else:
        frames = np.unique(c["frame"][np.isfinite(c["frame"])])
        band_t = np.array([np.nanmin(c["t_s"][c["frame"] == k]) for k in frames])
        band_f = np.array([np.nanmax(c["f_N"][c["frame"] == k], initial=0.0) for k in frames])
    fig = _figure(size_px, dpi)
    ax = fig.add_subplot()
    ok = np.isfinite(band_f)
    if band_t.size:
        ax.fill_between(band_t, 0.0, np.where(ok, band_f, 0.0), where=ok, color="0.6",
                        alpha=0.45, linewidth=0, label="maximal CF")
    ids = np.unique(c["contact_id"][np.isfinite(c["contact_id"])])
    for k, cid in enumerate(ids):
        sel = c["contact_id"] == cid
        t, f = _track(c["frame"][sel], c["t_s"][sel], c["f_N"][sel])
        label = f"contact {int(cid)}" if len(ids) <= MAX_LEGEND_TRACKS else None
        ax.plot(t, f, "-o", markersize=2.5, linewidth=1.2, color=f"C{k % 10}", label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("contact force [N]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title or "Contact forces")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize="small", ncol=2 if len(ids) > 4 else 1)
    if not ids.size:
        ax.text(0.5, 0.5, "no contacts", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    _save(fig, path, dpi)


def plot_cf_map(path: str | Path, contact_rows: Iterable[Mapping[str, Any]],
                boundary_points_mm: np.ndarray | Sequence[Sequence[float]],
                size_px: tuple[int, int] = (800, 800), dpi: int = 120, y_down: bool = True,
                cmap: str = "jet", title: str | None = None) -> None:
    """Contact force magnitudes [N] colour-coded at their (x_mm, y_mm) over the vessel wall.

    ``boundary_points_mm``: (n, 2) [x, y] wall points [mm]. ``y_down``: y axis pointing down
    as in the image (a plain mm_per_px calibration). Strongest contacts are drawn on top.
    """
    c = _columns(contact_rows, ("x_mm", "y_mm", "f_N"))
    wall = np.asarray(boundary_points_mm, dtype=float).reshape(-1, 2)
    fig = _figure(size_px, dpi)
    ax = fig.add_subplot()
    if wall.size:
        ax.scatter(wall[:, 0], wall[:, 1], s=0.5, color="tab:blue", alpha=0.6,
                   label="vessel boundary", rasterized=True)
    ok = np.isfinite(c["x_mm"]) & np.isfinite(c["y_mm"]) & np.isfinite(c["f_N"])
    x, y, f = c["x_mm"][ok], c["y_mm"][ok], c["f_N"][ok]
    if f.size:
        order = np.argsort(f, kind="stable")
        vmax = float(f.max()) if f.max() > 0 else 1.0
        sc = ax.scatter(x[order], y[order], c=f[order], cmap=cmap, vmin=0.0, vmax=vmax, s=18,
                        edgecolors="none", label="contacts")
        fig.colorbar(sc, ax=ax, label="contact force [N]", shrink=0.85)
    else:
        ax.text(0.5, 0.5, "no contacts", transform=ax.transAxes, ha="center", va="center")
    ax.set_aspect("equal", adjustable="datalim")
    if y_down:
        ax.invert_yaxis()
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title or "Contact force map on the vessel wall")
    fig.tight_layout()
    _save(fig, path, dpi)
