"""CSV export of a trial's recorded rows, streamed from the database in chunks.

The columns are those of `lumenforce analyze`'s files (frames.csv gains the force sum on the
phantom and the latency, robot.csv the robot's state); cells are formatted with
`analysis.outputs.format_cell`, so a recorded trial and an analysed video read the same.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator, Sequence
from typing import Any

from sqlalchemy import Engine, Table, select, tuple_

from lumenforce.io.trial_files import (
    CONTACT_COLUMNS,
    FRAME_COLUMNS,
    RESULTANT_COLUMNS,
    ROBOT_COLUMNS,
    format_cell,
)

from .models import Base, ContactRecord, FrameRecord, ResultantRecord, RobotRecord

FRAME_CSV_COLUMNS = (*FRAME_COLUMNS, "sum_fx_N", "sum_fy_N", "latency_ms")
ROBOT_CSV_COLUMNS = (*ROBOT_COLUMNS, "state")
CSV_TABLES: dict[str, tuple[type[Base], tuple[str, ...], str]] = {
    "contacts": (ContactRecord, tuple(CONTACT_COLUMNS), "frame"),
    "frames": (FrameRecord, FRAME_CSV_COLUMNS, "frame"),
    "resultant": (ResultantRecord, tuple(RESULTANT_COLUMNS), "t_s"),
    "robot": (RobotRecord, ROBOT_CSV_COLUMNS, "t_s"),
}
"""table name -> (model, CSV columns, ordering key); rows go out by (key, insertion order)."""


def csv_line(cells: Sequence[Any]) -> str:
    """One CSV line ("\\n" terminated) of already formatted cells, quoted where needed."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(cells)
    return buffer.getvalue()


def iter_csv_lines(engine: Engine, trial_id: int, table: str, chunk_rows: int = 2000
                   ) -> Iterator[str]:
    """Header, then one line per row of ``table`` for the trial. Each chunk of ``chunk_rows``
    rows is read in its own short transaction (keyset pagination on (key, id)), so a slow
    download never holds the database open."""
    model, columns, key_name = CSV_TABLES[table]
    yield csv_line(columns)
    tbl = model.__table__
    assert isinstance(tbl, Table)
    key, row_id, trial_col = tbl.c[key_name], tbl.c.id, tbl.c.trial_id
    last: tuple[Any, int] | None = None
    while True:
        query = select(key, row_id, *(tbl.c[c] for c in columns)).where(trial_col == trial_id)
        if last is not None:
            query = query.where(tuple_(key, row_id) > tuple_(*last))
        query = query.order_by(key, row_id).limit(chunk_rows)
        with engine.connect() as connection:
            rows = connection.execute(query).all()
        if not rows:
            return
        for row in rows:
            yield csv_line([format_cell(v) for v in row[2:]])
        last = (rows[-1][0], rows[-1][1])
        if len(rows) < chunk_rows:
            return
