"""Bodies of the tracking-run API (`server.api.routes.runs`)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from server.api.schemas import Out


class RunOut(Out):
    id: int
    clip_id: int | None
    model_version_id: int | None
    job_id: int | None
    source: str
    config: dict[str, Any]
    metrics: dict[str, Any] | None
    created_at: datetime


class TrackBoxOut(Out):
    frame: int
    track_id: int
    cls: str
    score: float
    x1: float
    y1: float
    x2: float
    y2: float
    cx: float | None
    cy: float | None
    cz: float | None
    wx: float | None
    wy: float | None
    wz: float | None
    interpolated: bool


class MergeEdit(BaseModel):
    op: Literal["merge"]
    track_id: int
    into: int = Field(description="the track that takes the boxes (a new id renames the track)")


class SplitEdit(BaseModel):
    op: Literal["split"]
    track_id: int
    from_frame: int = Field(ge=0, description="the boxes from this frame on go to a new track")


class DeleteEdit(BaseModel):
    op: Literal["delete"]
    track_id: int
    frame_from: int | None = Field(None, ge=0, description="first frame to delete (default: the track's first)")
    frame_to: int | None = Field(None, ge=0, description="last frame to delete, inclusive (default: its last)")


class ClassEdit(BaseModel):
    op: Literal["class"]
    track_id: int
    cls: str = Field(min_length=1, max_length=64, description="the track's new class name")


RunEdit = Annotated[MergeEdit | SplitEdit | DeleteEdit | ClassEdit, Field(discriminator="op")]


class RunEditOut(BaseModel):
    run_id: int
    op: str
    boxes: int = Field(description="how many boxes the edit changed or deleted")
    track_id: int | None = Field(description="the track that holds them now: the merged-into one, a split's new "
                                 "one; null once a delete left none")
