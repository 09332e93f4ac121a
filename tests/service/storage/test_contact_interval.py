"""The contacts' 90 % force interval (f_lo_N, f_hi_N): migration 0006 keeps what was recorded
before it (NULL intervals, empty CSV cells), and the recorder and the CSV export carry an
interval through, NaN as NULL / an empty cell."""

from __future__ import annotations

import csv
import io
import math

from sqlalchemy import Engine, inspect, select, text

from lumenforce.io.trial_files import CONTACT_COLUMNS
from lumenforce.service.storage import Recorder, downgrade, make_engine, upgrade
from lumenforce.service.storage.export import iter_csv_lines
from lumenforce.service.storage.models import ContactRecord


def _contacts_csv(engine: Engine, trial_id: int) -> tuple[list[str], list[dict[str, str]]]:
    reader = csv.DictReader(io.StringIO("".join(iter_csv_lines(engine, trial_id, "contacts"))))
    rows = list(reader)
    return list(reader.fieldnames or []), rows


def _contact_columns(engine: Engine) -> set[str]:
    return {c["name"] for c in inspect(engine).get_columns("contacts")}


def test_0006_adds_the_interval_and_keeps_the_contacts_recorded_before(db_url: str) -> None:
    assert upgrade(db_url, "0005") == "0005"
    engine = make_engine(db_url)
    try:
        assert not {"f_lo_N", "f_hi_N"} & _contact_columns(engine)
        with engine.begin() as conn:
            conn.execute(text(
                "INSERT INTO trials (id, rig, target, guidewire, operator, notes, status, "
                "created_at) VALUES (1, 'bench-1', 'LSA', 'stiff-035', 'op', '', 'stopped', "
                "'2026-12-01 10:00:00+00')"))
            conn.execute(text(
                'INSERT INTO contacts (trial_id, frame, t_s, contact_id, s_mm, x_mm, y_mm, '
                '"fx_N", "fy_N", "f_N", "fn_N", "ft_N") VALUES (1, 7, 0.25, 2, 55.5, 1.5, '
                '-2.5, 0.3, -0.4, 0.5, 0.48, 0.14)'))
        assert upgrade(db_url) == "0006"
        assert {"f_lo_N", "f_hi_N"} <= _contact_columns(engine)
        with engine.connect() as conn:
            row = conn.execute(text("SELECT * FROM contacts")).mappings().one()
        header, rows = _contacts_csv(engine, 1)
        # down again: the columns go, the contact stays
        assert downgrade(db_url, "0005") == "0005"
        assert not {"f_lo_N", "f_hi_N"} & _contact_columns(engine)
        with engine.connect() as conn:
            kept = conn.execute(text('SELECT frame, contact_id, "f_N" FROM contacts')).one()
    finally:
        engine.dispose()
    assert (row["trial_id"], row["frame"], row["t_s"], row["contact_id"], row["s_mm"],
            row["x_mm"], row["y_mm"], row["fx_N"], row["fy_N"], row["f_N"], row["fn_N"],
            row["ft_N"]) == (1, 7, 0.25, 2, 55.5, 1.5, -2.5, 0.3, -0.4, 0.5, 0.48, 0.14)
    assert row["f_lo_N"] is None and row["f_hi_N"] is None
    # the old trial's contacts.csv: analyze's columns, its interval cells empty
    assert header == list(CONTACT_COLUMNS) and header[-2:] == ["f_lo_N", "f_hi_N"]
    assert rows == [{"frame": "7", "t_s": "0.25", "contact_id": "2", "s_mm": "55.5",
                     "x_mm": "1.5", "y_mm": "-2.5", "fx_N": "0.3", "fy_N": "-0.4",
                     "f_N": "0.5", "fn_N": "0.48", "ft_N": "0.14", "f_lo_N": "", "f_hi_N": ""}]
    assert tuple(kept) == (7, 2, 0.5)


def test_an_interval_and_nan_go_through_the_recorder_and_the_csv(engine: Engine) -> None:
    with engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO trials (id, rig, target, guidewire, operator, notes, status, "
            "created_at) VALUES (1, 'bench-1', 'RCCA', 'stiff-035', 'op', '', 'recording', "
            "'2026-12-01 10:00:00+00')"))
    base = {"s_mm": 10.0, "x_mm": 1.0, "y_mm": 2.0, "fx_N": 0.06, "fy_N": -0.08,
            "f_N": 0.1, "fn_N": 0.1, "ft_N": 0.0}
    with Recorder(engine, flush_s=10) as recorder:
        recorder.add_frame(1, {"frame": 0, "t_s": 0.0, "status": "ok"}, [
            {**base, "contact_id": 0, "f_lo_N": 0.0825, "f_hi_N": 0.1175},
            {**base, "contact_id": 1, "f_lo_N": math.nan, "f_hi_N": math.nan},
            {**base, "contact_id": 2}])  # no interval at all: NULL as well
    with engine.connect() as conn:
        stored = conn.execute(select(ContactRecord.contact_id, ContactRecord.f_lo_N,
                                     ContactRecord.f_hi_N)
                              .order_by(ContactRecord.contact_id)).all()
    assert [tuple(r) for r in stored] == [(0, 0.0825, 0.1175), (1, None, None),
                                          (2, None, None)]
    header, rows = _contacts_csv(engine, 1)
    assert header == list(CONTACT_COLUMNS)
    assert [(r["contact_id"], r["f_N"], r["f_lo_N"], r["f_hi_N"]) for r in rows] == [
        ("0", "0.1", "0.0825", "0.1175"), ("1", "0.1", "", ""), ("2", "0.1", "", "")]
