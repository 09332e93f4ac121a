"""Trials: create, list, start and stop recording, delete, summary, CSV downloads, and the
per-target report (the paper's Table I)."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from dataclasses import asdict
from typing import IO, Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, status
from fastapi.responses import Response, StreamingResponse
from sqlalchemy.exc import SQLAlchemyError

from lumenforce.service.routes.deps import Operator, Researcher, RuntimeDep, Viewer
from lumenforce.service.schemas import (
    Problem,
    ReplayPage,
    TargetReport,
    TrialCreate,
    TrialPublic,
    TrialSummary,
)
from lumenforce.service.storage.errors import StorageError, UploadStorageError
from lumenforce.service.storage.store import REPLAY_PAGE_MAX, TrialInfo

router = APIRouter(prefix="/api", tags=["trials"],
                   responses={401: {"model": Problem}, 403: {"model": Problem}})
Responses = dict[int | str, dict[str, Any]]
_NOT_FOUND: Responses = {404: {"model": Problem, "description": "no trial with that id"}}
_STATE: Responses = {409: {"model": Problem, "description": "not allowed in the trial's state"}}

TrialId = Annotated[int, Path(ge=1, le=2**62, description="the trial's id")]
Table = Literal["contacts", "frames", "resultant", "robot"]


def _public(info: TrialInfo, runtime: RuntimeDep) -> TrialPublic:
    """The trial as the API shows it, marked when it is this service's rig's."""
    return TrialPublic.model_validate({**asdict(info),
                                       "this_rig": info.rig == runtime.config.server.rig_name})


@router.post("/trials", response_model=TrialPublic, status_code=status.HTTP_201_CREATED,
             summary="Create a trial")
def create_trial(body: TrialCreate, runtime: RuntimeDep, _: Operator) -> TrialPublic:
    """A new trial (status "created"); POST .../start begins recording."""
    return _public(runtime.store.create_trial(body.target, body.guidewire, body.operator,
                                              body.notes), runtime)


RigFilter = Annotated[str | None, Query(min_length=1, max_length=100,
                                        description="only this rig's trials ([server] "
                                                    "rig_name of the service that recorded "
                                                    "them)")]


@router.get("/trials", response_model=list[TrialPublic], summary="List the trials")
def list_trials(runtime: RuntimeDep, _: Viewer, rig: RigFilter = None) -> list[TrialPublic]:
    """Every rig's trials on this database (or one rig's), oldest first."""
    return [_public(t, runtime) for t in runtime.store.list_trials(rig)]


@router.get("/trials/{trial_id}", response_model=TrialPublic, responses=_NOT_FOUND,
            summary="One trial")
def get_trial(trial_id: TrialId, runtime: RuntimeDep, _: Viewer) -> TrialPublic:
    return _public(runtime.store.get_trial(trial_id), runtime)


@router.post("/trials/{trial_id}/start", response_model=TrialPublic,
             responses={**_NOT_FOUND, **_STATE}, summary="Start recording a trial")
def start_trial(trial_id: TrialId, runtime: RuntimeDep, _: Operator) -> TrialPublic:
    """Only a created trial starts, and only one trial records at a time (409 otherwise)."""
    return _public(runtime.start_trial(trial_id), runtime)


@router.post("/trials/{trial_id}/stop", response_model=TrialPublic,
             responses={**_NOT_FOUND, **_STATE}, summary="Stop recording a trial")
def stop_trial(trial_id: TrialId, runtime: RuntimeDep, _: Operator) -> TrialPublic:
    """Stop recording; the buffered rows are committed before the trial is marked stopped."""
    return _public(runtime.stop_trial(trial_id), runtime)


@router.delete("/trials/{trial_id}", status_code=status.HTTP_204_NO_CONTENT,
               responses={**_NOT_FOUND, **_STATE}, summary="Delete a trial and its data")
def delete_trial(trial_id: TrialId, runtime: RuntimeDep, _: Operator) -> None:
    """Not while it records (409)."""
    runtime.store.delete_trial(trial_id)


@router.get("/trials/{trial_id}/summary", response_model=TrialSummary, responses=_NOT_FOUND,
            summary="Table I and II metrics of a trial")
def trial_summary(trial_id: TrialId, runtime: RuntimeDep, _: Viewer) -> TrialSummary:
    """Contact force (max, mean, integral), F/T resultant (max, mean, integral), length,
    deflection, shape error and the estimate-vs-sensor consistency."""
    return TrialSummary.model_validate(runtime.store.summary(trial_id))


SPOOL_IN_MEMORY_BYTES = 16 * 1024 * 1024  # larger CSVs are spooled to a temporary file


def _chunks(spool: IO[bytes], size: int = 256 * 1024) -> Iterator[bytes]:
    try:
        while chunk := spool.read(size):
            yield chunk
    finally:
        spool.close()


def _spooled(write: Any, what: str, media_type: str, filename: str) -> StreamingResponse:
    """write(spool) is run to the end first (a worker thread), so that a database that fails
    half way is a 503 naming the cause, never a 200 that stops in the middle of the file."""
    spool = tempfile.SpooledTemporaryFile(max_size=SPOOL_IN_MEMORY_BYTES)  # noqa: SIM115
    try:
        try:
            write(spool)
        except SQLAlchemyError as exc:
            raise StorageError(f"{what} cannot be read from the database "
                               f"({type(exc).__name__}: {exc})") from None
        except OSError as exc:
            raise UploadStorageError.of(exc, what) from None
        size = spool.tell()
        spool.seek(0)
    except BaseException:
        spool.close()
        raise
    return StreamingResponse(
        _chunks(spool), media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"',
                 "Content-Length": str(size)})


def _csv(runtime: RuntimeDep, trial_id: int, table: Table) -> StreamingResponse:
    """The whole CSV, written out first (0.5 s for a 10-minute trial)."""
    lines = runtime.store.csv_lines(trial_id, table)  # checks the trial first

    def write(spool: IO[bytes]) -> None:
        for line in lines:
            spool.write((line if line.endswith("\n") else line + "\n").encode())
    return _spooled(write, f"trial {trial_id}: {table}.csv", "text/csv",
                    f"trial-{trial_id}-{table}.csv")


_CSV: Responses = {200: {"content": {"text/csv": {}}, "description": "CSV, header first"},
                   **_NOT_FOUND}


@router.get("/trials/{trial_id}/contacts.csv", response_class=StreamingResponse,
            responses=_CSV, summary="Contacts of a trial (contacts.csv)")
def contacts_csv(trial_id: TrialId, runtime: RuntimeDep, _: Researcher) -> StreamingResponse:
    return _csv(runtime, trial_id, "contacts")


@router.get("/trials/{trial_id}/frames.csv", response_class=StreamingResponse,
            responses=_CSV, summary="Frames of a trial (frames.csv)")
def frames_csv(trial_id: TrialId, runtime: RuntimeDep, _: Researcher) -> StreamingResponse:
    return _csv(runtime, trial_id, "frames")


@router.get("/trials/{trial_id}/resultant.csv", response_class=StreamingResponse,
            responses=_CSV, summary="F/T resultant of a trial (resultant.csv)")
def resultant_csv(trial_id: TrialId, runtime: RuntimeDep, _: Researcher) -> StreamingResponse:
    return _csv(runtime, trial_id, "resultant")


@router.get("/trials/{trial_id}/robot.csv", response_class=StreamingResponse,
            responses=_CSV, summary="Robot telemetry of a trial (robot.csv)")
def robot_csv(trial_id: TrialId, runtime: RuntimeDep, _: Researcher) -> StreamingResponse:
    return _csv(runtime, trial_id, "robot")


@router.get("/trials/{trial_id}/archive.zip", response_class=StreamingResponse,
            responses={200: {"content": {"application/zip": {}},
                             "description": "trial-N/: contacts.csv, frames.csv, "
                                            "resultant.csv, robot.csv, summary.json, "
                                            "trial.json, config.json"}, **_NOT_FOUND},
            summary="The whole trial as one archive")
def trial_archive(trial_id: TrialId, runtime: RuntimeDep, _: Researcher) -> StreamingResponse:
    """Its CSVs, its summary, what it is and the settings it was recorded with, in one zip
    (written out first, as the CSVs, so a failing database is a 503, never half a file)."""
    return _spooled(lambda spool: runtime.store.write_archive(trial_id, spool),
                    f"trial {trial_id}: archive", "application/zip", f"trial-{trial_id}.zip")


ReplayOffset = Annotated[int, Query(ge=0, le=2**62,
                                    description="frames to skip (in time order): where the "
                                                "page starts")]
ReplayLimit = Annotated[int | None, Query(ge=1, le=REPLAY_PAGE_MAX,
                                          description="the most frames in the page (absent: "
                                                      "all from offset on)")]


@router.get("/trials/{trial_id}/replay", response_model=ReplayPage,
            responses=_NOT_FOUND,
            summary="What the dashboard replays a trial from (whole or a page at a time)")
def trial_replay(trial_id: TrialId, runtime: RuntimeDep, _: Viewer, offset: ReplayOffset = 0,
                 limit: ReplayLimit = None) -> Response:
    """Its frames (the "frame" messages the live view drew, in time order), its images' ids
    by frame, the walls and CF limit it was recorded with, and its wall CF map over the whole
    trial.

    Paging: `?offset=N&limit=M` (M in 1..2000) gives the frames N .. N+M-1; without a limit
    all frames from the offset on (no parameters: the whole trial in one answer, as before
    paging). Every answer has `trial_id`, `offset`, `frames`, `frames_total` (the trial's
    frames) and `next_offset` (the offset of the next page; null when this page reaches the
    end). The header (`trial`, `images`, `walls_mm`, `cf_limit_N`, `cf_map`) is the same for
    every page and is sent in the page at offset 0 only: later pages leave it out, which
    spares the CF map's pass over all the trial's contacts. An offset at or past the end gives
    an empty page (next_offset null). A negative offset or a limit outside 1..2000 is a 422
    naming the parameter. A 1000-frame page is ~4.3 MB on the twin. The frames are cut by
    the database (ORDER BY t_s, id with LIMIT/OFFSET)."""
    return Response(runtime.store.replay_json(trial_id, runtime.config.live.cf_map_bin_mm,
                                              offset=offset, limit=limit),
                    media_type="application/json")


@router.get("/trials/{trial_id}/replay/images/{image_id}", responses=_NOT_FOUND,
            summary="One camera image of a trial's replay (an image message)")
def trial_replay_image(trial_id: TrialId, image_id: Annotated[int, Path(ge=1, le=2**62)],
                       runtime: RuntimeDep, _: Viewer) -> Response:
    return Response(runtime.store.replay_image(trial_id, image_id),
                    media_type="application/json",
                    headers={"Cache-Control": "private, max-age=3600"})


@router.get("/reports/by-target", response_model=list[TargetReport],
            summary="Mean and STD per target artery (Table I)")
def report_by_target(runtime: RuntimeDep, _: Researcher, rig: RigFilter = None
                     ) -> list[TargetReport]:
    return [TargetReport.model_validate(row) for row in runtime.store.report_by_target(rig)]
