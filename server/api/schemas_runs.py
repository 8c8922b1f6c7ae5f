"""Bodies of the tracking-run API (`server.api.routes.runs`)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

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
