"""PNG plots of a run: per-contact CF tracks over time and the CF map on the vessel wall.

Both take contact rows as written to contacts.csv (mappings with CONTACT_COLUMNS keys; values
numbers or the CSV's strings, '' = missing). Figures are exactly ``size_px`` (W, H) pixels.
``cf_tracks_figure`` / ``cf_map_figure`` build the figures; ``plot_cf_tracks`` / ``plot_cf_map``
write them as PNG.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib import colormaps  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from lumenforce.io.trial_files import OutputError

MAX_LEGEND_TRACKS = 12
"""At most this many contacts get their own colour and legend entry; above it the strongest
(largest peak CF) ones do, the rest are drawn thin in grey and summarised as "+N more"."""

TRACK_COLOURS: tuple[str, ...] = tuple(f"C{k}" for k in range(10)) + tuple(
    f"#{round(255 * r):02x}{round(255 * g):02x}{round(255 * b):02x}"
    for r, g, b in colormaps["tab20"].colors[1::2])  # type: ignore[attr-defined]
"""20 distinct track colours: matplotlib's C0..C9, then tab20's light variants."""

OTHER_TRACKS_COLOUR = "0.35"
"""Colour of the contacts without a legend entry of their own."""

WALL_COLOURS: tuple[str, ...] = ("0.3", "black", "0.55", "white", "magenta", "lime")
"""Vessel-wall colour candidates for the CF map, first one far enough from the colormap wins."""

MIN_WALL_CMAP_DISTANCE = 0.4
"""Minimal RGB distance (0..1 per channel) between the wall colour and any force colour."""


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


def _band(c: dict[str, np.ndarray],
          frame_rows: Iterable[Mapping[str, Any]] | None) -> tuple[np.ndarray, np.ndarray]:
    if frame_rows is not None:
        fr = _columns(frame_rows, ("frame", "t_s", "max_f_N"))
        order = np.argsort(fr["frame"], kind="stable")
        return fr["t_s"][order], fr["max_f_N"][order]
    frames = np.unique(c["frame"][np.isfinite(c["frame"])])
    band_t = np.array([np.nanmin(c["t_s"][c["frame"] == k]) for k in frames])
    band_f = np.array([np.nanmax(c["f_N"][c["frame"] == k], initial=0.0) for k in frames])
    return band_t, band_f


def _labelled_tracks(c: dict[str, np.ndarray], ids: np.ndarray) -> set[float]:
    """The ids getting a colour and legend entry: all, or the MAX_LEGEND_TRACKS strongest."""
    if len(ids) <= MAX_LEGEND_TRACKS:
        return set(ids.tolist())
    peak = np.array([np.nanmax(c["f_N"][c["contact_id"] == cid], initial=-np.inf) for cid in ids])
    order = np.lexsort((ids, -peak))  # strongest first, ties by id
    return set(ids[order[:MAX_LEGEND_TRACKS]].tolist())


def cf_tracks_figure(contact_rows: Iterable[Mapping[str, Any]],
                     frame_rows: Iterable[Mapping[str, Any]] | None = None,
                     size_px: tuple[int, int] = (960, 540), dpi: int = 120,
                     title: str | None = None) -> Figure:
    """The figure of ``plot_cf_tracks``: one axes, legend outside it on the right."""
    c = _columns(contact_rows, ("frame", "t_s", "contact_id", "f_N"))
    band_t, band_f = _band(c, frame_rows)
    fig = _figure(size_px, dpi)
    ax = fig.add_subplot()
    ok = np.isfinite(band_f)
    if band_t.size:
        ax.fill_between(band_t, 0.0, np.where(ok, band_f, 0.0), where=ok, color="0.6",
                        alpha=0.45, linewidth=0, label="maximal CF")
    ids = np.unique(c["contact_id"][np.isfinite(c["contact_id"])])
    labelled = _labelled_tracks(c, ids)
    for cid in ids:  # the unlabelled ones first, underneath
        if cid not in labelled:
            sel = c["contact_id"] == cid
            t, f = _track(c["frame"][sel], c["t_s"][sel], c["f_N"][sel])
            ax.plot(t, f, "-", linewidth=0.7, color=OTHER_TRACKS_COLOUR, alpha=0.6)
    for k, cid in enumerate(cid for cid in ids if cid in labelled):
        sel = c["contact_id"] == cid
        t, f = _track(c["frame"][sel], c["t_s"][sel], c["f_N"][sel])
        ax.plot(t, f, "-o", markersize=2.5, linewidth=1.2, color=TRACK_COLOURS[k],
                label=f"contact {int(cid)}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("contact force [N]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title or "Contact forces")
    ax.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if len(ids) > len(labelled):
        handles.append(Line2D([], [], linewidth=0.7, color=OTHER_TRACKS_COLOUR, alpha=0.6))
        labels.append(f"+{len(ids) - len(labelled)} more")
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  borderaxespad=0.0, fontsize="small")
    if not ids.size:
        ax.text(0.5, 0.5, "no contacts", transform=ax.transAxes, ha="center", va="center")
    fig.tight_layout()
    return fig


def plot_cf_tracks(path: str | Path, contact_rows: Iterable[Mapping[str, Any]],
                   frame_rows: Iterable[Mapping[str, Any]] | None = None,
                   size_px: tuple[int, int] = (960, 540), dpi: int = 120,
                   title: str | None = None) -> None:
    """CF [N] vs time [s] of each contact_id, over the shaded band under the maximal CF.

    The band is frames.csv's ``max_f_N`` when ``frame_rows`` is given (gaps at failed frames),
    else the per-frame maximum of the contact rows. Each contact has its own colour, named in
    the legend ("contact <id>"); beyond MAX_LEGEND_TRACKS contacts see there.
    """
    fig = cf_tracks_figure(contact_rows, frame_rows, size_px=size_px, dpi=dpi, title=title)
    _save(fig, path, dpi)


def wall_colour(cmap: str = "jet") -> str:
    """A colour for the vessel wall that the force colormap ``cmap`` does not produce."""
    samples = colormaps[cmap](np.linspace(0.0, 1.0, 256))[:, :3]
    best, best_d = WALL_COLOURS[0], -1.0
    for colour in WALL_COLOURS:
        d = float(np.min(np.linalg.norm(samples - np.array(to_rgb(colour)), axis=1)))
        if d >= MIN_WALL_CMAP_DISTANCE:
            return colour
        if d > best_d:
            best, best_d = colour, d
    return best


def cf_map_figure(contact_rows: Iterable[Mapping[str, Any]],
                  boundary_points_mm: np.ndarray | Sequence[Sequence[float]],
                  size_px: tuple[int, int] = (800, 800), dpi: int = 120, y_down: bool = True,
                  cmap: str = "jet", title: str | None = None) -> Figure:
    """The figure of ``plot_cf_map``: the map axes (first) and, with contacts, a colorbar."""
    c = _columns(contact_rows, ("x_mm", "y_mm", "f_N"))
    wall = np.asarray(boundary_points_mm, dtype=float).reshape(-1, 2)
    fig = _figure(size_px, dpi)
    ax = fig.add_subplot()
    if wall.size:
        ax.scatter(wall[:, 0], wall[:, 1], s=0.3, color=wall_colour(cmap),
                   linewidths=0, label="vessel boundary", rasterized=True)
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
    return fig


def plot_cf_map(path: str | Path, contact_rows: Iterable[Mapping[str, Any]],
                boundary_points_mm: np.ndarray | Sequence[Sequence[float]],
                size_px: tuple[int, int] = (800, 800), dpi: int = 120, y_down: bool = True,
                cmap: str = "jet", title: str | None = None) -> None:
    """Contact force magnitudes [N] colour-coded at their (x_mm, y_mm) over the vessel wall.

    ``boundary_points_mm``: (n, 2) [x, y] wall points [mm], drawn in a neutral colour outside
    the colormap (``wall_colour``). ``y_down``: y axis pointing down as in the image (a plain
    mm_per_px calibration). Strongest contacts are drawn on top.
    """
    fig = cf_map_figure(contact_rows, boundary_points_mm, size_px=size_px, dpi=dpi,
                        y_down=y_down, cmap=cmap, title=title)
    _save(fig, path, dpi)
