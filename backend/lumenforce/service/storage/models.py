"""SQLAlchemy 2 models of the trial database: trials and their recorded rows.

One table per stream a trial records, with the columns of `lumenforce analyze`'s CSV files
(units in the names: s, mm, N, N*mm, deg, MPa). Every row table refers to its trial with ON
DELETE CASCADE, so deleting a trial removes its data in the database itself.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    BigInteger,
    CheckConstraint,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

TRIAL_STATUSES = ("created", "recording", "stopped", "interrupted")
"""created -> recording -> stopped; a trial left recording by a crash becomes interrupted."""

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

# 64-bit row ids on PostgreSQL; SQLite's INTEGER PRIMARY KEY (the rowid) is already 64 bit.
RowId = BigInteger().with_variant(Integer(), "sqlite")


class Base(DeclarativeBase):
    """Declarative base: floats are DOUBLE PRECISION, constraint names follow the convention."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {float: Double(), str: String(200), datetime: DateTime(timezone=True)}


def _trial_fk() -> Mapped[int]:
    return mapped_column(ForeignKey("trials.id", ondelete="CASCADE"), nullable=False)


class Trial(Base):
    """One recorded trial: what was done (target artery, guidewire, operator) and its state."""

    __tablename__ = "trials"
    __table_args__ = (
        CheckConstraint("status IN ('created', 'recording', 'stopped', 'interrupted')",
                        name="status"),
        # at most one trial recording at a time per rig, enforced by the database (partial
        # index): the rigs of a lab sharing one database record side by side
        Index("ix_trials_one_recording_per_rig", "rig", unique=True,
              sqlite_where=text("status = 'recording'"),
              postgresql_where=text("status = 'recording'")),
        Index("ix_trials_rig", "rig"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    rig: Mapped[str] = mapped_column(String(100))  # [server] rig_name of the service
    target: Mapped[str] = mapped_column(String(16))
    guidewire: Mapped[str]
    operator: Mapped[str]
    notes: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime]
    started_at: Mapped[datetime | None]
    stopped_at: Mapped[datetime | None]
    # the rig's and the analysis's settings at its start (JSON; None before migration 0004)
    config_json: Mapped[str | None] = mapped_column(Text)


class FrameRecord(Base):
    """One analysed frame (frames.csv + deflection, the estimated force sum on the phantom and
    the processing latency)."""

    __tablename__ = "frames"
    __table_args__ = (Index("ix_frames_trial_id_frame", "trial_id", "frame"),
                      Index("ix_frames_trial_id_t_s", "trial_id", "t_s"))

    id: Mapped[int] = mapped_column(RowId, primary_key=True)
    trial_id: Mapped[int] = _trial_fk()
    frame: Mapped[int]
    t_s: Mapped[float]
    status: Mapped[str] = mapped_column(String(32))
    length_mm: Mapped[float | None]
    tip_x_mm: Mapped[float | None]
    tip_y_mm: Mapped[float | None]
    n_contacts: Mapped[int | None]
    max_f_N: Mapped[float | None]
    max_stress_MPa: Mapped[float | None]
    shape_rmse_mm: Mapped[float | None]
    shape_maxe_mm: Mapped[float | None]
    seconds: Mapped[float | None]
    deflection_mm: Mapped[float | None]
    sum_fx_N: Mapped[float | None]
    sum_fy_N: Mapped[float | None]
    latency_ms: Mapped[float | None]
    # the "frame" message the dashboard drew (JSON), for the trial's replay (None before 0005)
    message_json: Mapped[str | None] = mapped_column(Text)


class ContactRecord(Base):
    """One estimated contact of one frame (contacts.csv); f_lo_N, f_hi_N: the 90 % interval
    of f_N (NULL where unknown, and in rows recorded before migration 0006)."""

    __tablename__ = "contacts"
    __table_args__ = (Index("ix_contacts_trial_id_frame", "trial_id", "frame"),)

    id: Mapped[int] = mapped_column(RowId, primary_key=True)
    trial_id: Mapped[int] = _trial_fk()
    frame: Mapped[int]
    t_s: Mapped[float]
    contact_id: Mapped[int]
    s_mm: Mapped[float | None]
    x_mm: Mapped[float | None]
    y_mm: Mapped[float | None]
    fx_N: Mapped[float | None]
    fy_N: Mapped[float | None]
    f_N: Mapped[float | None]
    fn_N: Mapped[float | None]
    ft_N: Mapped[float | None]
    f_lo_N: Mapped[float | None]
    f_hi_N: Mapped[float | None]


class ResultantRecord(Base):
    """One F/T sensor sample (resultant.csv): forces in N, torques in N*mm, tared; the bias
    it was tared by (NULL in rows recorded before migration 0002)."""

    __tablename__ = "resultants"
    __table_args__ = (Index("ix_resultants_trial_id_t_s", "trial_id", "t_s"),)

    id: Mapped[int] = mapped_column(RowId, primary_key=True)
    trial_id: Mapped[int] = _trial_fk()
    t_s: Mapped[float]
    fx_N: Mapped[float | None]
    fy_N: Mapped[float | None]
    fz_N: Mapped[float | None]
    tx_Nmm: Mapped[float | None]
    ty_Nmm: Mapped[float | None]
    tz_Nmm: Mapped[float | None]
    bias_fx_N: Mapped[float | None]
    bias_fy_N: Mapped[float | None]
    bias_fz_N: Mapped[float | None]
    bias_tx_Nmm: Mapped[float | None]
    bias_ty_Nmm: Mapped[float | None]
    bias_tz_Nmm: Mapped[float | None]


class ImageRecord(Base):
    """One camera image of a trial at the live view's rate, for its replay: the "image"
    message (a downscaled JPEG, base64, with its mm scale) as JSON, and the frame it shows."""

    __tablename__ = "images"
    __table_args__ = (Index("ix_images_trial_id_frame", "trial_id", "frame"),)

    id: Mapped[int] = mapped_column(RowId, primary_key=True)
    trial_id: Mapped[int] = _trial_fk()
    frame: Mapped[int]
    message_json: Mapped[str] = mapped_column(Text)


class RobotRecord(Base):
    """One robot telemetry sample (robot.csv + the robot's state)."""

    __tablename__ = "robot_samples"
    __table_args__ = (Index("ix_robot_samples_trial_id_t_s", "trial_id", "t_s"),)

    id: Mapped[int] = mapped_column(RowId, primary_key=True)
    trial_id: Mapped[int] = _trial_fk()
    t_s: Mapped[float]
    insertion_mm: Mapped[float | None]
    rotation_deg: Mapped[float | None]
    insertion_mm_s: Mapped[float | None]
    rotation_deg_s: Mapped[float | None]
    state: Mapped[str | None] = mapped_column(String(32))
