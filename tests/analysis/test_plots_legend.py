"""Figures behind cf_tracks.png / cf_map.png: track legend, axis units, wall colour, colorbar."""

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import to_rgb

from lumenforce.analysis.plots import (
    MAX_LEGEND_TRACKS,
    cf_map_figure,
    cf_tracks_figure,
    plot_cf_map,
    plot_cf_tracks,
    wall_colour,
)


def _rows(ids, n_frames=20, gap=None):
    """Contact ``cid`` has a force of about 0.01 * cid N; ``gap``: (cid, first, stop) skipped."""
    rows = []
    for frame in range(n_frames):
        for cid in ids:
            if gap and cid == gap[0] and gap[1] <= frame < gap[2]:
                continue
            rows.append({"frame": frame, "t_s": frame / 30, "contact_id": cid,
                         "x_mm": 10 + 0.3 * frame, "y_mm": 5.0 + cid,
                         "f_N": 0.01 * cid + 0.002 * np.sin(frame / 4 + cid)})
    return rows


def _legend(fig):
    legend = fig.axes[0].get_legend()
    assert legend is not None
    return legend, [t.get_text() for t in legend.get_texts()]


def _track_lines(fig):
    """contact id -> Line2D of the labelled tracks."""
    return {int(line.get_label().split()[1]): line for line in fig.axes[0].get_lines()
            if line.get_label().startswith("contact ")}


def test_tracks_legend_one_entry_per_contact_id():
    fig = cf_tracks_figure(_rows((3, 7, 12), gap=(7, 5, 9)))
    _, labels = _legend(fig)
    assert labels == ["maximal CF", "contact 3", "contact 7", "contact 12"]
    lines = _track_lines(fig)
    assert sorted(lines) == [3, 7, 12]
    legend, _ = _legend(fig)
    # each legend handle has the colour of its track, and the tracks' colours all differ
    for handle, text in zip(legend.legend_handles[1:], labels[1:], strict=True):
        assert to_rgb(handle.get_color()) == to_rgb(lines[int(text.split()[1])].get_color())
    assert len({to_rgb(line.get_color()) for line in lines.values()}) == 3
    ax = fig.axes[0]
    assert "[s]" in ax.get_xlabel() and "[N]" in ax.get_ylabel()


def test_tracks_legend_from_csv_strings():
    rows = [{k: str(v) for k, v in r.items()} for r in _rows((1, 2))]
    _, labels = _legend(cf_tracks_figure(rows))
    assert labels == ["maximal CF", "contact 1", "contact 2"]


@pytest.mark.parametrize("n", [MAX_LEGEND_TRACKS - 1, MAX_LEGEND_TRACKS])
def test_tracks_up_to_max_all_listed_with_distinct_colours(n):
    ids = tuple(range(1, n + 1))
    fig = cf_tracks_figure(_rows(ids))
    _, labels = _legend(fig)
    assert labels == ["maximal CF"] + [f"contact {k}" for k in ids]
    colours = {to_rgb(line.get_color()) for line in _track_lines(fig).values()}
    assert len(colours) == n  # no colour reused (tab10 alone would repeat C0 at 11 tracks)


def test_tracks_many_contacts_summarised():
    n = MAX_LEGEND_TRACKS + 6
    fig = cf_tracks_figure(_rows(tuple(range(1, n + 1))))
    legend, labels = _legend(fig)
    # the strongest MAX_LEGEND_TRACKS (largest ids here) listed, the rest summarised
    strongest = list(range(n - MAX_LEGEND_TRACKS + 1, n + 1))
    assert labels == ["maximal CF"] + [f"contact {k}" for k in strongest] + ["+6 more"]
    lines = _track_lines(fig)
    assert sorted(lines) == strongest
    assert len({to_rgb(line.get_color()) for line in lines.values()}) == MAX_LEGEND_TRACKS
    # the unlisted tracks are still drawn, in a colour none of the listed tracks has
    others = [line for line in fig.axes[0].get_lines() if line not in lines.values()]
    assert len(others) == n - MAX_LEGEND_TRACKS
    other_colours = {to_rgb(line.get_color()) for line in others}
    assert len(other_colours) == 1
    assert other_colours.isdisjoint(to_rgb(line.get_color()) for line in lines.values())
    assert to_rgb(legend.legend_handles[-1].get_color()) in other_colours


def test_tracks_legend_outside_axes_and_inside_figure(tmp_path):
    fig = cf_tracks_figure(_rows(tuple(range(1, 20))))
    legend, _ = _legend(fig)
    fig.draw_without_rendering()
    box, ax_box = legend.get_window_extent(), fig.axes[0].get_window_extent()
    assert box.x0 >= ax_box.x1  # right of the plot, covering no track
    assert box.x1 <= fig.bbox.x1 + 1 and box.y0 >= -1  # not clipped off the PNG
    plot_cf_tracks(tmp_path / "t.png", _rows(tuple(range(1, 20))))
    assert (tmp_path / "t.png").stat().st_size > 5000


def test_tracks_empty_has_no_legend():
    fig = cf_tracks_figure([])
    assert fig.axes[0].get_legend() is None


def _min_cmap_distance(colour, cmap):
    samples = colormaps[cmap](np.linspace(0.0, 1.0, 1024))[:, :3]
    return float(np.min(np.linalg.norm(samples - np.array(to_rgb(colour)), axis=1)))


def _wall():
    x = np.linspace(0, 30, 400)
    return np.r_[np.c_[x, np.full_like(x, 4.5)], np.c_[x, np.full_like(x, 21.0)]]


@pytest.mark.parametrize("cmap", ["jet", "viridis", "turbo", "gray"])
def test_map_wall_colour_not_in_colormap(cmap):
    fig = cf_map_figure(_rows((1, 2)), _wall(), cmap=cmap)
    ax = fig.axes[0]
    wall = next(col for col in ax.collections if col.get_label() == "vessel boundary")
    assert len(wall.get_offsets()) == len(_wall())
    (rgba,) = {tuple(c) for c in wall.get_facecolors()}
    assert rgba[3] == 1.0  # opaque: not lightened towards the colormap by the white background
    assert _min_cmap_distance(rgba[:3], cmap) > 0.4
    assert to_rgb(rgba) == to_rgb(wall_colour(cmap))


def test_map_default_wall_is_neutral_and_not_blue():
    r, g, b = to_rgb(wall_colour("jet"))
    assert max(r, g, b) - min(r, g, b) < 0.05  # grey / black
    assert _min_cmap_distance((r, g, b), "jet") > 0.4
    assert _min_cmap_distance("tab:blue", "jet") < 0.4  # the old wall colour is near jet's blues


def test_map_colorbar_states_force_and_unit(tmp_path):
    fig = cf_map_figure(_rows((1, 2)), _wall())
    contacts = next(col for col in fig.axes[0].collections if col.get_label() == "contacts")
    assert contacts.colorbar is not None
    label = contacts.colorbar.ax.get_ylabel()
    assert "force" in label.lower() and "[N]" in label
    plot_cf_map(tmp_path / "m.png", _rows((1, 2)), _wall())
    assert (tmp_path / "m.png").stat().st_size > 5000
