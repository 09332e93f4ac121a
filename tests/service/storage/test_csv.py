"""CSV downloads: analyze's columns, every row back, numbers as format_cell writes them, in
chunks smaller than the table."""

from __future__ import annotations

import csv
import io
import math

import pytest
from sqlalchemy import Engine

from lumenforce.io.trial_files import (
    CONTACT_COLUMNS,
    FRAME_COLUMNS,
    RESULTANT_COLUMNS,
    ROBOT_COLUMNS,
)
from lumenforce.service.storage import Recorder, TrialStore, TrialValueError


def _parse(lines: list[str]) -> tuple[list[str], list[dict[str, str]]]:
    reader = csv.DictReader(io.StringIO("".join(lines)))
    rows = list(reader)
    return list(reader.fieldnames or []), rows


@pytest.fixture
def recorded(engine: Engine) -> tuple[TrialStore, int, int]:
    store = TrialStore(engine)
    trial = store.create_trial("RCCA")
    other = store.create_trial("RSA")  # rows of another trial must not leak in
    with Recorder(engine) as recorder:
        for i in range(7):
            recorder.add_frame(trial.id, {
                "frame": i, "t_s": i / 30, "status": "ok" if i != 3 else "no_wire",
                "length_mm": 100.0 + i, "tip_x_mm": 0.1 * i, "tip_y_mm": -2.5,
                "n_contacts": 2 if i != 3 else None, "max_f_N": float("nan") if i == 3
                else 0.01 * i, "max_stress_MPa": 1e-5, "shape_rmse_mm": 0.25,
                "shape_maxe_mm": 0.5, "seconds": 0.004, "sum_fx_N": 0.5, "sum_fy_N": -0.5,
                "latency_ms": 12.5, "deflection_mm": 3.0},
                [] if i == 3 else [
                    {"contact_id": k, "s_mm": 10.0 * k, "x_mm": 1.0, "y_mm": 2.0,
                     "fx_N": 0.1, "fy_N": -0.2, "f_N": 0.2236067977, "fn_N": 0.2,
                     "ft_N": 0.1, "point_px": (3, 4)} for k in range(2)])
            recorder.add_frame(other.id, {"frame": i, "t_s": i / 30, "status": "ok"})
        for i in range(11):
            recorder.add_resultant(trial.id, {"t_s": i / 60, "fx_N": 0.1, "fy_N": 0.2,
                                              "fz_N": -0.3, "tx_Nmm": 1.5, "ty_Nmm": 0.0,
                                              "tz_Nmm": -2.0})
            recorder.add_robot(trial.id, {"t_s": i / 60, "insertion_mm": 2.0 * i,
                                          "rotation_deg": 90.0, "insertion_mm_s": 5.0,
                                          "rotation_deg_s": 0.0, "state": "moving",
                                          "message": "ignored"})
    return store, trial.id, other.id


def test_columns_are_analyzes(recorded: tuple[TrialStore, int, int]) -> None:
    store, trial_id, _ = recorded
    expected = {"contacts": list(CONTACT_COLUMNS),
                "frames": [*FRAME_COLUMNS, "sum_fx_N", "sum_fy_N", "latency_ms"],
                "resultant": list(RESULTANT_COLUMNS), "robot": [*ROBOT_COLUMNS, "state"]}
    for table, columns in expected.items():
        header, _ = _parse(list(store.csv_lines(trial_id, table)))
        assert header == columns, table


def test_round_trip_in_small_chunks(recorded: tuple[TrialStore, int, int]) -> None:
    store, trial_id, _ = recorded
    _, frames = _parse(list(store.csv_lines(trial_id, "frames", chunk_rows=3)))
    assert [int(r["frame"]) for r in frames] == list(range(7))
    assert [float(r["t_s"]) for r in frames] == pytest.approx([i / 30 for i in range(7)],
                                                         rel=1e-9)  # 10 digits
    assert frames[3]["status"] == "no_wire"
    assert frames[3]["max_f_N"] == "" and frames[3]["n_contacts"] == ""  # NaN, None: empty
    assert frames[2]["max_f_N"] == "0.02" and frames[2]["max_stress_MPa"] == "1e-05"
    assert frames[5]["length_mm"] == "105.0" and frames[5]["latency_ms"] == "12.5"
    _, contacts = _parse(list(store.csv_lines(trial_id, "contacts", chunk_rows=4)))
    assert [(int(r["frame"]), int(r["contact_id"])) for r in contacts] == [
        (i, k) for i in range(7) if i != 3 for k in range(2)]
    assert [float(r["t_s"]) for r in contacts] == pytest.approx(
        [int(r["frame"]) / 30 for r in contacts], rel=1e-9)
    assert {r["f_N"] for r in contacts} == {"0.2236067977"}
    _, res = _parse(list(store.csv_lines(trial_id, "resultant", chunk_rows=5)))
    assert [float(r["t_s"]) for r in res] == pytest.approx([i / 60 for i in range(11)], rel=1e-9)
    assert {(r["fz_N"], r["tx_Nmm"], r["tz_Nmm"]) for r in res} == {("-0.3", "1.5", "-2.0")}
    _, robot = _parse(list(store.csv_lines(trial_id, "robot", chunk_rows=11)))
    assert [float(r["insertion_mm"]) for r in robot] == [2.0 * i for i in range(11)]
    assert {r["state"] for r in robot} == {"moving"}


def test_other_trial_and_empty_tables(recorded: tuple[TrialStore, int, int]) -> None:
    store, _, other_id = recorded
    _, frames = _parse(list(store.csv_lines(other_id, "frames", chunk_rows=2)))
    assert len(frames) == 7 and all(math.isnan(float(r["max_f_N"] or "nan")) for r in frames)
    assert list(store.csv_lines(other_id, "robot")) == [",".join([*ROBOT_COLUMNS, "state"])
                                                        + "\n"]


def test_unknown_table_is_named(recorded: tuple[TrialStore, int, int]) -> None:
    store, trial_id, _ = recorded
    with pytest.raises(TrialValueError, match=f"trial {trial_id}: no table 'poses'"):
        store.csv_lines(trial_id, "poses")
