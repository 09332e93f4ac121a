"""A recorded trial of the service's database as a study trial: the analysis settings it was
recorded with (the config kept at its start) and its labels (target, guidewire)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError
from sqlalchemy.orm import Session

from ..errors import LumenForceError
from ..service.storage.db import make_engine
from ..service.storage.models import Trial


def database_trial(url: str, trial_id: int) -> tuple[dict[str, Any], dict[str, str]]:
    """(TRIAL.toml-shaped settings, {"target", "guidewire"}) of a database trial; raises
    LumenForceError naming the database and the trial when it cannot be used."""
    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise LumenForceError(f"database {url!r}: not a database URL ({exc})") from None
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
        if not Path(parsed.database).is_file():
            raise LumenForceError(f"database {url}: no such SQLite file {parsed.database}")
    engine = make_engine(parsed)
    try:
        with Session(engine) as session:
            trial = session.scalars(select(Trial).where(Trial.id == trial_id)).first()
            if trial is None:
                raise LumenForceError(f"database {parsed!r}: no trial {trial_id}")
            config_json, target, guidewire = trial.config_json, trial.target, trial.guidewire
    except SQLAlchemyError as exc:
        raise LumenForceError(f"database {parsed!r}: cannot read trial {trial_id} "
                              f"({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    finally:
        engine.dispose()
    if not config_json:
        raise LumenForceError(f"database {parsed!r}: trial {trial_id} has no recorded settings "
                              "(it never started recording)")
    analysis = json.loads(config_json).get("analysis")
    if not isinstance(analysis, dict):
        raise LumenForceError(f"database {parsed!r}: trial {trial_id}'s settings have no "
                              "analysis section")
    return _trial_table(analysis), {"target": target, "guidewire": guidewire}


def _trial_table(analysis: dict[str, Any]) -> dict[str, Any]:
    """The TRIAL.toml table of a config snapshot's analysis settings (None: key unset)."""
    def present(table: Any) -> dict[str, Any]:
        return {k: v for k, v in (table or {}).items() if v is not None}

    segmentation = present(analysis.get("segmentation"))
    roadmap = analysis.get("roadmap_source")
    if isinstance(roadmap, str) and roadmap:
        # "camera"/"twin": an image taken live and not kept: the video's first frame stands in
        # (a study override of [segmentation] roadmap can give the empty-vessel image)
        segmentation["roadmap"] = "first_frame" if roadmap in ("camera", "twin") else roadmap
    return {"calibration": present(analysis.get("calibration")),
            "base": {"point_px": list(analysis.get("base_px") or [])},
            "guidewire": present(analysis.get("guidewire")),
            "segmentation": segmentation, "model": present(analysis.get("model"))}
