"""The service's tables (SQLAlchemy 2.0 typed ORM). The Alembic migrations in `migrations/` create them.

Every row a user can see hangs off a Team, directly or through its Clip, so one team never
sees another's data. Children cascade on delete, so removing a clip removes all it owns.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    false,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING = {"ix": "ix_%(column_0_label)s", "uq": "uq_%(table_name)s_%(column_0_name)s",
          "ck": "ck_%(table_name)s_%(constraint_name)s", "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
          "pk": "pk_%(table_name)s"}

CLIP_SOURCES = ("video", "images", "kitti", "mot")
CLIP_STATES = ("ingesting", "ready")
JOB_STATES = ("queued", "running", "succeeded", "failed", "cancelled")
JOB_FINAL_STATES = ("succeeded", "failed", "cancelled")
RUN_SOURCES = ("job", "stream", "upload")
WEBHOOK_EVENTS = ("job.succeeded", "job.failed", "job.cancelled")


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON, list[float]: JSON}


def one_of(column: str, values: tuple[str, ...]) -> CheckConstraint:
    """The database itself refuses a state or kind outside the known ones."""
    return CheckConstraint(f"{column} IN ({', '.join(repr(v) for v in values)})", name=column)


def _fk(target: str) -> ForeignKey:
    return ForeignKey(target, ondelete="CASCADE")


def _created() -> Mapped[datetime]:
    return mapped_column(DateTime(timezone=True), default=utcnow, nullable=False)


class Team(Base):
    __tablename__ = "team"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[datetime] = _created()


class ApiKey(Base):
    """A bearer key: only its SHA-256 hash is stored; `prefix` (the key's first characters) finds the row."""

    __tablename__ = "api_key"
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"), index=True)
    prefix: Mapped[str] = mapped_column(String(32), unique=True)
    key_hash: Mapped[str] = mapped_column(String(200))
    label: Mapped[str | None] = mapped_column(String(100))  # which machine or person holds it
    read_only: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())  # browses, changes nothing
    created_at: Mapped[datetime] = _created()
    revoked_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    team: Mapped[Team] = relationship()


class Webhook(Base):
    """A URL the service POSTs to when one of the team's jobs ends (`server.webhooks`), each body signed with
    `secret` (HMAC-SHA256); the last delivery's outcome is kept, so that a failing endpoint shows."""

    __tablename__ = "webhook"
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"), index=True)
    url: Mapped[str] = mapped_column(String(2000))
    secret: Mapped[str] = mapped_column(String(100))
    events: Mapped[list[Any]] = mapped_column()  # of WEBHOOK_EVENTS
    created_at: Mapped[datetime] = _created()
    last_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    last_event: Mapped[str | None] = mapped_column(String(32))
    last_status: Mapped[int | None] = mapped_column(Integer)  # the endpoint's HTTP status; None: none came back
    last_error: Mapped[str | None] = mapped_column(Text)


class Clip(Base):
    __tablename__ = "clip"
    __table_args__ = (one_of("source_kind", CLIP_SOURCES), one_of("status", CLIP_STATES))
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"), index=True)
    name: Mapped[str] = mapped_column(String(300))
    source_kind: Mapped[str] = mapped_column(String(16))
    num_frames: Mapped[int] = mapped_column(Integer, default=0)
    fps: Mapped[float] = mapped_column(Float, default=10.0)
    width: Mapped[int] = mapped_column(Integer, default=0)
    height: Mapped[int] = mapped_column(Integer, default=0)
    status: Mapped[str] = mapped_column(String(16), default="ingesting")
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[datetime] = _created()
    cameras: Mapped[list[Camera]] = relationship(back_populates="clip", cascade="all, delete-orphan",
                                                 passive_deletes=True, order_by="Camera.id")


class Camera(Base):
    __tablename__ = "camera"
    __table_args__ = (UniqueConstraint("clip_id", "name"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(_fk("clip.id"), index=True)
    name: Mapped[str] = mapped_column(String(64), default="image_02")
    fx: Mapped[float] = mapped_column(Float)
    fy: Mapped[float] = mapped_column(Float)
    cx: Mapped[float] = mapped_column(Float)
    cy: Mapped[float] = mapped_column(Float)
    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    projection: Mapped[list[Any]] = mapped_column()  # 3x4 P matrix, rows
    clip: Mapped[Clip] = relationship(back_populates="cameras")


class CameraPose(Base):
    __tablename__ = "camera_pose"
    __table_args__ = (UniqueConstraint("camera_id", "frame"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(_fk("clip.id"), index=True)
    camera_id: Mapped[int] = mapped_column(_fk("camera.id"))
    frame: Mapped[int] = mapped_column(Integer)
    world_from_camera: Mapped[list[float]] = mapped_column()  # 16 floats, row-major


class Annotation(Base):
    __tablename__ = "annotation"
    __table_args__ = (Index("ix_annotation_clip_frame", "clip_id", "frame"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(_fk("clip.id"))
    camera_id: Mapped[int | None] = mapped_column(_fk("camera.id"))
    frame: Mapped[int] = mapped_column(Integer)
    track_id: Mapped[int] = mapped_column(Integer)
    cls: Mapped[str] = mapped_column(String(64))
    x1: Mapped[float] = mapped_column(Float)
    y1: Mapped[float] = mapped_column(Float)
    x2: Mapped[float] = mapped_column(Float)
    y2: Mapped[float] = mapped_column(Float)
    truncated: Mapped[float] = mapped_column(Float, default=0.0)
    occluded: Mapped[int] = mapped_column(Integer, default=0)
    score: Mapped[float | None] = mapped_column(Float)
    visibility: Mapped[float | None] = mapped_column(Float)  # MOTChallenge's visible fraction
    dims: Mapped[list[float] | None] = mapped_column()  # h, w, l metres
    location: Mapped[list[float] | None] = mapped_column()  # bottom centre, camera frame
    rotation_y: Mapped[float | None] = mapped_column(Float)
    moving: Mapped[bool | None] = mapped_column(Boolean)


class Job(Base):
    __tablename__ = "job"
    __table_args__ = (Index("ix_job_team_state", "team_id", "state"), one_of("state", JOB_STATES))
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"))
    kind: Mapped[str] = mapped_column(String(32))
    state: Mapped[str] = mapped_column(String(16), default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str] = mapped_column(String(200), default="queued")
    # [{"stage", "at", "progress"}]: where each of the last attempt's stages began (`worker.context.RunnerContext.progress`)
    stages: Mapped[list[Any]] = mapped_column(default=list, server_default=text("'[]'"))
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    result: Mapped[dict[str, Any] | None] = mapped_column()
    clip_id: Mapped[int | None] = mapped_column(ForeignKey("clip.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = _created()
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True))  # set while running
    clip_links: Mapped[list[JobClip]] = relationship(cascade="all, delete-orphan", passive_deletes=True)


class JobClip(Base):
    """One clip a job works on: the clip its params name, each of a train job's clips, or the clip of a run it
    renders or evaluates (`server.jobs.clips_worked_on`)."""

    __tablename__ = "job_clip"
    job_id: Mapped[int] = mapped_column(_fk("job.id"), primary_key=True)
    clip_id: Mapped[int] = mapped_column(_fk("clip.id"), primary_key=True, index=True)


class PseudoLabel(Base):
    __tablename__ = "pseudo_label"
    __table_args__ = (Index("ix_pseudo_label_clip_frame", "clip_id", "frame"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    clip_id: Mapped[int] = mapped_column(_fk("clip.id"))
    job_id: Mapped[int | None] = mapped_column(_fk("job.id"), index=True)
    camera_id: Mapped[int | None] = mapped_column(_fk("camera.id"))
    frame: Mapped[int] = mapped_column(Integer)
    track_id: Mapped[int] = mapped_column(Integer)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    z: Mapped[float] = mapped_column(Float)
    wx: Mapped[float] = mapped_column(Float)
    wy: Mapped[float] = mapped_column(Float)
    wz: Mapped[float] = mapped_column(Float)
    num_points: Mapped[int] = mapped_column(Integer, default=0)
    relative_scale: Mapped[bool] = mapped_column(Boolean, default=False)


class ModelVersion(Base):
    __tablename__ = "model_version"
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    checkpoint_key: Mapped[str] = mapped_column(String(500))
    config: Mapped[dict[str, Any]] = mapped_column(default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(default=dict)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = _created()


class TrackRun(Base):
    __tablename__ = "track_run"
    __table_args__ = (one_of("source", RUN_SOURCES),)
    id: Mapped[int] = mapped_column(primary_key=True)
    team_id: Mapped[int] = mapped_column(_fk("team.id"), index=True)
    clip_id: Mapped[int | None] = mapped_column(ForeignKey("clip.id", ondelete="SET NULL"))
    model_version_id: Mapped[int | None] = mapped_column(ForeignKey("model_version.id", ondelete="SET NULL"))
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    source: Mapped[str] = mapped_column(String(16), default="job")
    config: Mapped[dict[str, Any]] = mapped_column(default=dict)
    metrics: Mapped[dict[str, Any] | None] = mapped_column()
    created_at: Mapped[datetime] = _created()


class TrackBox(Base):
    __tablename__ = "track_box"
    __table_args__ = (Index("ix_track_box_run_frame", "run_id", "frame"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(_fk("track_run.id"))
    frame: Mapped[int] = mapped_column(Integer)
    track_id: Mapped[int] = mapped_column(Integer)
    cls: Mapped[str] = mapped_column(String(64))
    score: Mapped[float] = mapped_column(Float)
    x1: Mapped[float] = mapped_column(Float)
    y1: Mapped[float] = mapped_column(Float)
    x2: Mapped[float] = mapped_column(Float)
    y2: Mapped[float] = mapped_column(Float)
    cx: Mapped[float | None] = mapped_column(Float)
    cy: Mapped[float | None] = mapped_column(Float)
    cz: Mapped[float | None] = mapped_column(Float)
    wx: Mapped[float | None] = mapped_column(Float)
    wy: Mapped[float | None] = mapped_column(Float)
    wz: Mapped[float | None] = mapped_column(Float)
    interpolated: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
