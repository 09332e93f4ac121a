"""TrialStore: the trials of the database, their state machine, summaries and CSV downloads.

A trial goes created -> recording -> stopped; it belongs to the rig whose service created it,
and only one trial records at a time per rig (the database enforces it with a partial unique
index, so two processes of a rig cannot both start one; other rigs on the same database record
on). A trial of this rig still recording when its service starts was left by a crash:
`mark_interrupted` marks it interrupted and keeps its data. Every error names the trial id and
the problem.
"""

from __future__ import annotations

import base64
import json
import math
import threading
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import IO, Any

import numpy as np
from sqlalchemy import Engine, delete, func, select, update
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session

from lumenforce.core.cf_map import WallForceMap
from lumenforce.service.config import TARGETS
from lumenforce.service.messages import cf_map_message

from .errors import StorageError, TrialNotFound, TrialStateError, TrialValueError
from .export import CSV_TABLES, iter_csv_lines
from .metrics import (
    SUMMARY_METRICS,
    consistency_metrics,
    frame_metrics,
    resultant_metrics,
    target_report,
)
from .models import ContactRecord, FrameRecord, ImageRecord, ResultantRecord, Trial

TEXT_LIMITS = {"guidewire": 200, "operator": 200, "notes": 10_000}
REPORTED_STATUSES = ("stopped", "interrupted")
REPLAY_PAGE_MAX = 2000
"""The most frames one page of a replay holds (~4.3 kB a frame with its overlay on the twin)."""


def _json_safe(value: Any) -> Any:
    """JSON has no NaN: a metric without data is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _trial_cf_map(walls_mm: Sequence[Any], contacts: Sequence[Any], bin_mm: float
                  ) -> dict[str, Any]:
    """The "cf_map" message of a whole trial: each contact's force into its wall bin (the
    walls it was recorded with; without them, bins over the contact points themselves)."""
    xyf = np.array([[x, y, f] for x, y, f in contacts
                    if x is not None and y is not None and f is not None], dtype=float)
    xyf = xyf.reshape(-1, 3)
    if walls_mm:
        wall_map = WallForceMap([np.asarray(w, dtype=float) for w in walls_mm], bin_mm)
    elif len(xyf):
        wall_map = WallForceMap.from_points(xyf[:, :2], bin_mm)
    else:
        return cf_map_message(np.zeros((0, 2)), np.zeros(0), None)
    if len(xyf):
        wall_map.add(xyf[:, 0], xyf[:, 1], xyf[:, 2])
    points, forces = wall_map.snapshot()
    return cf_map_message(points, forces, wall_map.maximum())


def _check_page(trial_id: int, offset: Any, limit: Any) -> None:
    """A replay page's bounds: offset an integer >= 0, limit None (to the end) or an integer
    in 1..REPLAY_PAGE_MAX; TrialValueError naming the one that is not."""
    if isinstance(offset, bool) or not isinstance(offset, int) or offset < 0:
        raise TrialValueError(f"trial {trial_id}: replay offset must be an integer >= 0 "
                              f"(frames to skip), got {offset!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int)
                              or not 1 <= limit <= REPLAY_PAGE_MAX):
        raise TrialValueError(f"trial {trial_id}: replay limit must be an integer in "
                              f"1..{REPLAY_PAGE_MAX} (frames a page), got {limit!r}")


def _now() -> datetime:
    return datetime.now(UTC)


def _iso(value: datetime | None) -> str | None:
    """ISO-8601 UTC; SQLite gives naive datetimes back, and they were stored as UTC."""
    if value is None:
        return None
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    return value.astimezone(UTC).isoformat()


@dataclass(frozen=True)
class TrialInfo:
    """A trial as the API shows it: times ISO-8601 UTC (None: not yet), frames recorded."""

    id: int
    rig: str
    target: str
    guidewire: str
    operator: str
    notes: str
    status: str
    created_at: str
    started_at: str | None
    stopped_at: str | None
    frames: int

    @classmethod
    def of(cls, trial: Trial, frames: int) -> TrialInfo:
        created = _iso(trial.created_at)
        assert created is not None
        return cls(trial.id, trial.rig, trial.target, trial.guidewire, trial.operator, trial.notes,
                   trial.status, created, _iso(trial.started_at), _iso(trial.stopped_at),
                   int(frames))


def _text(name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise TrialValueError(f"{name}: expected text, got {type(value).__name__}")
    if len(value) > TEXT_LIMITS[name]:
        raise TrialValueError(f"{name}: {len(value)} characters, at most {TEXT_LIMITS[name]}")
    return value


def _target(value: Any) -> str:
    if isinstance(value, str):
        for target in TARGETS:
            if value.strip().lower() == target.lower():
                return target
    raise TrialValueError(f"target: {value!r} is not one of {', '.join(TARGETS)}")


class TrialStore:
    """Trials in the database behind ``engine`` (migrated to head: see `db.upgrade`), as the
    service of rig ``rig`` sees them: it creates, starts and stops its own; it lists, reports
    and deletes any rig's."""

    def __init__(self, engine: Engine, rig: str = "rig") -> None:
        self.engine = engine
        self.rig = rig
        self._lock = threading.Lock()  # state transitions of this process, one at a time

    # -- helpers -------------------------------------------------------------------------
    def _frames(self, session: Session, trial_id: int) -> int:
        count = session.scalar(select(func.count()).select_from(FrameRecord)
                               .where(FrameRecord.trial_id == trial_id))
        return int(count or 0)

    def _get(self, session: Session, trial_id: int) -> Trial:
        trial = session.get(Trial, trial_id)
        if trial is None:
            raise TrialNotFound(f"trial {trial_id}: no such trial")
        return trial

    def _own(self, trial: Trial, action: str) -> None:
        """Only the rig that created a trial records it."""
        if trial.rig != self.rig:
            raise TrialStateError(f"trial {trial.id} belongs to rig {trial.rig!r}; this service "
                                  f"is rig {self.rig!r} and cannot {action} it")

    def _session(self) -> Session:
        return Session(self.engine, expire_on_commit=False)

    # -- queries -------------------------------------------------------------------------
    def list_trials(self, rig: str | None = None) -> list[TrialInfo]:
        """All trials (of one rig), oldest first, with their frame counts."""
        counts = (select(FrameRecord.trial_id, func.count().label("n"))
                  .group_by(FrameRecord.trial_id).subquery())
        query = (select(Trial, func.coalesce(counts.c.n, 0))
                 .outerjoin(counts, counts.c.trial_id == Trial.id).order_by(Trial.id))
        if rig is not None:
            query = query.where(Trial.rig == rig)
        with self._guard("list trials"), self._session() as session:
            return [TrialInfo.of(trial, n) for trial, n in session.execute(query).all()]

    def get_trial(self, trial_id: int) -> TrialInfo:
        """One trial; TrialNotFound if there is none with that id."""
        with self._guard(f"trial {trial_id}"), self._session() as session:
            return TrialInfo.of(self._get(session, trial_id), self._frames(session, trial_id))

    def rigs(self) -> list[str]:
        """The rigs that have trials, sorted."""
        with self._guard("list rigs"), self._session() as session:
            return list(session.scalars(select(Trial.rig).distinct().order_by(Trial.rig)))

    def recording_trial(self) -> TrialInfo | None:
        """This rig's trial recording now, if any."""
        with self._guard("recording trial"), self._session() as session:
            trial = session.scalars(select(Trial).where(Trial.status == "recording",
                                                        Trial.rig == self.rig)).first()
            return None if trial is None else TrialInfo.of(trial,
                                                           self._frames(session, trial.id))

    # -- state machine -------------------------------------------------------------------
    def create_trial(self, target: str, guidewire: str = "", operator: str = "",
                     notes: str = "") -> TrialInfo:
        """A new trial in state created; TrialValueError for an unknown target (one of
        config.TARGETS, any case) or over-long text."""
        trial = Trial(rig=self.rig, target=_target(target),
                      guidewire=_text("guidewire", guidewire),
                      operator=_text("operator", operator), notes=_text("notes", notes),
                      status="created", created_at=_now())
        with self._guard("create trial"), self._session() as session, session.begin():
            session.add(trial)
            session.flush()
            return TrialInfo.of(trial, 0)

    def start_trial(self, trial_id: int, config: dict[str, Any] | None = None) -> TrialInfo:
        """created -> recording, keeping `config` (the settings it is recorded with, for its
        archive); TrialStateError if it is not created or another trial of this rig is
        recording (naming that one)."""
        with self._lock, self._guard(f"trial {trial_id}: start"), self._session() as session:
            try:
                with session.begin():
                    trial = self._get(session, trial_id)
                    self._own(trial, "start")
                    if trial.status != "created":
                        raise TrialStateError(f"trial {trial_id} is {trial.status}; only a "
                                              "created trial can start (create a new one)")
                    other = session.scalars(select(Trial.id).where(
                        Trial.status == "recording", Trial.rig == self.rig)).first()
                    if other is not None:
                        raise TrialStateError(f"trial {trial_id} cannot start: trial {other} "
                                              f"is recording on rig {self.rig!r} (stop it "
                                              "first)")
                    trial.status, trial.started_at = "recording", _now()
                    if config is not None:
                        trial.config_json = json.dumps(config, indent=2, sort_keys=True)
            except IntegrityError:
                raise TrialStateError(f"trial {trial_id} cannot start: another trial started "
                                      "recording at the same time") from None
            return TrialInfo.of(trial, self._frames(session, trial_id))

    def stop_trial(self, trial_id: int) -> TrialInfo:
        """recording -> stopped; TrialStateError if the trial is not recording."""
        with self._lock, self._guard(f"trial {trial_id}: stop"), self._session() as session:
            with session.begin():
                trial = self._get(session, trial_id)
                self._own(trial, "stop")
                if trial.status != "recording":
                    raise TrialStateError(f"trial {trial_id} is {trial.status}, not recording; "
                                          "nothing to stop")
                trial.status, trial.stopped_at = "stopped", _now()
            return TrialInfo.of(trial, self._frames(session, trial_id))

    def delete_trial(self, trial_id: int) -> None:
        """Delete a trial and all its rows; TrialStateError while it is recording."""
        with self._lock, self._guard(f"trial {trial_id}: delete"), self._session() as session:
            with session.begin():
                trial = self._get(session, trial_id)
                if trial.status == "recording":
                    raise TrialStateError(f"trial {trial_id} is recording; stop it before "
                                          "deleting it")
                session.execute(delete(Trial).where(Trial.id == trial_id))

    def mark_interrupted(self) -> list[int]:
        """At service start: this rig's trials still recording (left by a crash) ->
        interrupted, their data kept (other rigs' recordings go on). Returns their ids."""
        with self._lock, self._guard("mark interrupted"), self._session() as session:
            with session.begin():
                ids = list(session.scalars(select(Trial.id).where(
                    Trial.status == "recording", Trial.rig == self.rig).order_by(Trial.id)))
                if ids:
                    session.execute(update(Trial).where(Trial.id.in_(ids))
                                    .values(status="interrupted"))
            return ids

    # -- results -------------------------------------------------------------------------
    def summary(self, trial_id: int) -> dict[str, Any]:
        """The paper's Table I/II metrics of a trial (see `metrics`); None where no data."""
        with self._guard(f"trial {trial_id}: summary"), self._session() as session:
            trial = self._get(session, trial_id)
            frames = session.execute(
                select(FrameRecord.t_s, FrameRecord.max_f_N, FrameRecord.length_mm,
                       FrameRecord.deflection_mm, FrameRecord.shape_rmse_mm,
                       FrameRecord.shape_maxe_mm, FrameRecord.sum_fx_N, FrameRecord.sum_fy_N,
                       FrameRecord.status)
                .where(FrameRecord.trial_id == trial_id)
                .order_by(FrameRecord.frame, FrameRecord.id)).all()
            res = session.execute(
                select(ResultantRecord.t_s, ResultantRecord.fx_N, ResultantRecord.fy_N,
                       ResultantRecord.fz_N).where(ResultantRecord.trial_id == trial_id)
                .order_by(ResultantRecord.t_s, ResultantRecord.id)).all()
        f_cols = list(zip(*frames, strict=True)) if frames else [()] * 9
        r_cols = list(zip(*res, strict=True)) if res else [()] * 4
        out: dict[str, Any] = {"trial_id": trial.id, "target": trial.target,
                               "status": trial.status}
        t_s, max_f, length, defl, rmse, maxe = f_cols[:6]
        out.update(frame_metrics(t_s, max_f, length, defl, rmse, maxe, status=f_cols[8]))
        out.update(resultant_metrics(*r_cols))
        out.update(consistency_metrics(f_cols[0], f_cols[6], f_cols[7], r_cols[0], r_cols[1],
                                       r_cols[2]))
        return out

    def replay(self, trial_id: int, cf_map_bin_mm: float = 1.0, *, offset: int = 0,
               limit: int | None = None) -> dict[str, Any]:
        """What the dashboard replays a trial from, whole (no limit) or a page at a time.

        Every answer has trial_id, offset, frames (the "frame" messages the live view drew,
        in (t_s, id) order, the offset-th on, at most `limit` of them; for frames recorded
        before they were kept: t_s, frame, status and max_f_N), frames_total (the trial's
        frames) and next_offset (where the next page starts; None when this one reaches the
        end). The page at offset 0 also has the header, the same for every page: trial, its
        images' ids by frame, the walls_mm and cf_limit_N it was recorded with, and cf_map
        (the maximal contact force per wall bin over the whole trial); the pages after it
        leave the header out (the CF map is a pass over all the trial's contacts). An offset
        at or past the end gives no frames. The page is cut by the database (ORDER BY t_s, id
        LIMIT/OFFSET), never from a full load. TrialValueError for an offset below 0 or a
        limit outside 1..REPLAY_PAGE_MAX; TrialNotFound for no such trial."""
        return dict(json.loads(self.replay_json(trial_id, cf_map_bin_mm, offset=offset,
                                                limit=limit)))

    def replay_json(self, trial_id: int, cf_map_bin_mm: float = 1.0, *, offset: int = 0,
                    limit: int | None = None) -> str:
        """`replay` as JSON text (what the API sends): the frames' messages spliced in as they
        were stored (valid JSON, no NaN), not parsed and encoded again, which took 0.8 s of
        a 1000-frame page (4.3 MB) against 6 ms for its query."""
        _check_page(trial_id, offset, limit)
        header = self._replay_header(trial_id, cf_map_bin_mm) if offset == 0 else {}
        with self._guard(f"trial {trial_id}: replay"), self._session() as session:
            self._get(session, trial_id)  # names a missing trial (pages after the first)
            query = (select(FrameRecord.frame, FrameRecord.t_s, FrameRecord.status,
                            FrameRecord.max_f_N, FrameRecord.message_json)
                     .where(FrameRecord.trial_id == trial_id)
                     .order_by(FrameRecord.t_s, FrameRecord.id).offset(offset))
            rows = session.execute(query if limit is None else query.limit(limit)).all()
            # counted after the page: a trial still recording only grows, so the count
            # never falls short of the page's end
            total = self._frames(session, trial_id)
        frames = [str(m) if m else json.dumps(
                      {"type": "frame", "frame": f, "t_s": t, "status": st, "max_f_N": mf,
                       "contacts": []}, separators=(",", ":"), allow_nan=False)
                  for f, t, st, mf, m in rows]
        end = offset + len(frames)
        head = json.dumps({"trial_id": trial_id, "offset": offset, "frames_total": total,
                           "next_offset": end if frames and end < total else None, **header},
                          separators=(",", ":"), allow_nan=False)
        return f'{head[:-1]},"frames":[{",".join(frames)}]}}'

    def _replay_header(self, trial_id: int, cf_map_bin_mm: float) -> dict[str, Any]:
        """The parts of a replay that are the same for every page (see `replay`)."""
        info = self.get_trial(trial_id)
        with self._guard(f"trial {trial_id}: replay"), self._session() as session:
            config_json = self._get(session, trial_id).config_json
            images = session.execute(
                select(ImageRecord.id, ImageRecord.frame).where(ImageRecord.trial_id == trial_id)
                .order_by(ImageRecord.frame, ImageRecord.id)).all()
            contacts = session.execute(
                select(ContactRecord.x_mm, ContactRecord.y_mm, ContactRecord.f_N)
                .where(ContactRecord.trial_id == trial_id)).all()
        config = json.loads(config_json) if config_json else {}
        walls = config.get("walls_mm") or []
        return {"trial": asdict(info),
                "images": [{"id": int(i), "frame": int(f)} for i, f in images],
                "walls_mm": walls, "cf_limit_N": config.get("safety", {}).get("cf_limit_N"),
                "cf_map": _trial_cf_map(walls, contacts, cf_map_bin_mm)}

    def replay_image(self, trial_id: int, image_id: int) -> str:
        """One replay image: the "image" message's JSON; TrialNotFound if the trial has no
        image of that id."""
        with self._guard(f"trial {trial_id}: image {image_id}"), self._session() as session:
            text = session.scalar(select(ImageRecord.message_json).where(
                ImageRecord.trial_id == trial_id, ImageRecord.id == image_id))
        if text is None:
            self.get_trial(trial_id)  # names a missing trial first
            raise TrialNotFound(f"trial {trial_id}: no image {image_id}")
        return str(text)

    def write_archive(self, trial_id: int, out: IO[bytes]) -> None:
        """The whole trial as one zip into `out`: its four CSVs (as the downloads),
        summary.json, trial.json (what it is), config.json (the settings it was recorded
        with; absent for trials recorded before they were kept, which trial.json says) and
        images/frame-N.jpg (the replay's camera images)."""
        info = self.get_trial(trial_id)
        with self._guard(f"trial {trial_id}: archive"), self._session() as session:
            config_json = self._get(session, trial_id).config_json
        stem = f"trial-{trial_id}"
        with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            for table in CSV_TABLES:
                with archive.open(f"{stem}/{table}.csv", "w") as member:
                    for line in self.csv_lines(trial_id, table):
                        member.write((line if line.endswith("\n") else line + "\n").encode())
            archive.writestr(f"{stem}/summary.json",
                             json.dumps(_json_safe(self.summary(trial_id)), indent=2,
                                        allow_nan=False))
            described = {**asdict(info), "config": "config.json" if config_json else
                         "not kept (recorded before the service kept each trial's settings)"}
            archive.writestr(f"{stem}/trial.json", json.dumps(described, indent=2))
            if config_json:
                archive.writestr(f"{stem}/config.json", config_json)
            for frame, message in self._images(trial_id):  # the replay's camera images
                archive.writestr(f"{stem}/images/frame-{frame:06d}.jpg",
                                 base64.b64decode(json.loads(message)["jpeg_b64"]),
                                 compress_type=zipfile.ZIP_STORED)  # JPEG: compressed already

    def _images(self, trial_id: int) -> Iterator[tuple[int, str]]:
        """(frame, image message JSON) of a trial's replay images, in frame order."""
        with self._guard(f"trial {trial_id}: images"), self._session() as session:
            ids = list(session.scalars(select(ImageRecord.id).where(
                ImageRecord.trial_id == trial_id).order_by(ImageRecord.frame, ImageRecord.id)))
        for start in range(0, len(ids), 50):  # a few MB at a time, not the whole trial
            with self._guard(f"trial {trial_id}: images"), self._session() as session:
                rows = session.execute(select(ImageRecord.frame, ImageRecord.message_json).where(
                    ImageRecord.id.in_(ids[start:start + 50])).order_by(
                    ImageRecord.frame, ImageRecord.id)).all()
            yield from ((int(f), str(m)) for f, m in rows)

    def report_by_target(self, rig: str | None = None) -> list[dict[str, Any]]:
        """Table I: per target artery with stopped or interrupted trials (of one rig), n_trials,
        their ids and per metric of SUMMARY_METRICS {n, mean, std} across those trials."""
        by_target: dict[str, list[dict[str, Any]]] = {}
        for info in self.list_trials(rig):
            if info.status in REPORTED_STATUSES:
                by_target.setdefault(info.target, []).append(self.summary(info.id))
        return [{"target": target, "n_trials": len(by_target[target]),
                 "trial_ids": [s["trial_id"] for s in by_target[target]],
                 "metrics": target_report(by_target[target], SUMMARY_METRICS)}
                for target in TARGETS if target in by_target]

    def csv_lines(self, trial_id: int, table: str, chunk_rows: int = 2000) -> Iterator[str]:
        """CSV text lines (header first) of one table: contacts, frames, resultant or robot.
        Checks the trial and table now (TrialNotFound, TrialValueError), then streams."""
        if table not in CSV_TABLES:
            raise TrialValueError(f"trial {trial_id}: no table {table!r} (one of "
                                  f"{', '.join(CSV_TABLES)})")
        self.get_trial(trial_id)
        return iter_csv_lines(self.engine, trial_id, table, chunk_rows)

    def _guard(self, what: str) -> _DatabaseErrors:
        return _DatabaseErrors(what, self.engine)


class _DatabaseErrors:
    """Context manager turning SQLAlchemy errors into StorageError naming the action."""

    def __init__(self, what: str, engine: Engine) -> None:
        self.what, self.engine = what, engine

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 _tb: object) -> None:
        if isinstance(exc, SQLAlchemyError):
            raise StorageError(f"{self.what}: database {self.engine.url!r} failed "
                               f"({type(exc).__name__}: {exc})") from None
