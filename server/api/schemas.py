"""Request and response bodies of the API, kept apart from the ORM models."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, HttpUrl, StringConstraints

from server.db.models import WEBHOOK_EVENTS


class Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class TeamOut(Out):
    id: int
    name: str
    created_at: datetime
    read_only: bool = Field(False, description="whether the key of this request is read-only (the pages hide "
                            "what it may not do)")


class KeyIn(BaseModel):
    label: str | None = Field(None, min_length=1, max_length=100,
                              description="which machine or person holds the key, e.g. 'laptop'")
    read_only: bool = Field(False, description="browse only: the API refuses the key every request but GET "
                                               "(and opening a 3D viewer)")


class KeyInfoOut(Out):
    """An API key as listed: never the key itself, which only its creation returns."""

    id: int
    prefix: str = Field(description="the key's first characters after 'p3d_': how to recognise it")
    label: str | None
    read_only: bool = False
    created_at: datetime
    revoked_at: datetime | None
    current: bool = Field(False, description="the key this request was made with")


class KeyOut(KeyInfoOut):
    key: str = Field(description="the whole key, shown this once")


WebhookEvent = Literal[WEBHOOK_EVENTS]  # type: ignore[valid-type]


class WebhookIn(BaseModel):
    url: HttpUrl = Field(description="where to POST each event (http or https)")
    events: list[WebhookEvent] = Field(list(WEBHOOK_EVENTS), min_length=1, description="which job endings to send")


class WebhookOut(Out):
    """A webhook as listed: never its secret, which only its creation returns."""

    id: int
    url: str
    events: list[str]
    created_at: datetime
    last_at: datetime | None = Field(description="when the last delivery ended (after its retries)")
    last_event: str | None
    last_status: int | None = Field(description="the endpoint's HTTP status; null when it did not answer")
    last_error: str | None = Field(description="why the last delivery failed; null when it reached the endpoint")


class WebhookCreatedOut(WebhookOut):
    secret: str = Field(description="signs every body (X-P3DTrack-Signature: sha256=HMAC-SHA256), shown this once")


class CameraOut(Out):
    name: str
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    projection: list[list[float]]


class ClipOut(Out):
    id: int
    name: str
    source_kind: str
    num_frames: int
    fps: float
    width: int
    height: int
    status: str
    meta: dict[str, Any]
    created_at: datetime
    cameras: list[CameraOut] = []
    num_annotations: int = 0
    has_poses: bool = False


class RenameIn(BaseModel):
    """A clip's or a model's new name (an upload is named after its file); blank, or only spaces, is refused."""

    name: Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200)]


class ReplacedOut(BaseModel):
    clip_id: int
    count: int


class DetectionsOut(ReplacedOut):
    frames: int = Field(description="frames with at least one detection")
    classes: list[str] = Field(description="the file's class names (its `class` column), in order of appearance; "
                               "empty without one (the tracks are then named Car)")


class JobIn(BaseModel):
    kind: str = Field(description="pseudolabel, train, track, evaluate, probe, ...")
    params: dict[str, Any] = {}


class JobBatchIn(JobIn):
    clip_ids: list[int] = Field(min_length=1, max_length=1000,
                                description="one job per clip, each with these params and its clip_id")


class JobCancelIn(BaseModel):
    job_ids: list[int] = Field(min_length=1, max_length=1000, description="jobs to cancel; finished ones stay as they are")


class JobStageOut(BaseModel):
    stage: str
    at: datetime
    progress: float


class JobOut(Out):
    id: int
    kind: str
    state: str
    progress: float
    stage: str
    stages: list[JobStageOut] = Field(description="the last attempt's stages, each with when it began")
    error: str | None
    attempts: int
    params: dict[str, Any]
    result: dict[str, Any] | None
    clip_id: int | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobKindOut(BaseModel):
    kind: str
    params_schema: dict[str, Any]


class StageCurvesOut(BaseModel):
    stage: str
    steps: list[int] = Field(description="each point's step in the stage (the last of the steps it averages)")
    series: dict[str, list[float | None]] = Field(description="per logged field (each loss, lr, grad_norm), its "
                                                              "mean over the point's steps; null where none was finite")


class CurvesOut(BaseModel):
    """Training curves: each stage the training ran, in order, with its losses over its steps."""

    stages: list[StageCurvesOut]


class ModelVersionOut(Out):
    id: int
    name: str
    checkpoint_key: str
    config: dict[str, Any]
    metrics: dict[str, Any]
    job_id: int | None
    created_at: datetime
