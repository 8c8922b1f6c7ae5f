"""Wire formats of `WS /v1/streams`: the binary frame header, the JSON messages both ways, the error codes.

Clients (the CLI, the browser page, the benchmark), the API process and the stream worker all encode and
decode through this one module, so the protocol in docs/streaming.md has a single implementation.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from model.track.config import PRESET_HELP, PresetName
from model.types import TrackState

MAGIC = b"P3DF"
VERSION = 1
FLAG_POSE = 1  # a 4x4 world_from_camera pose (16 float64, row-major) follows the header
FLAG_JSON = 2  # internal: the body is a bring-your-own-detections JSON message, not an image
HEADER = struct.Struct("<4sBBHId")  # magic, version, flags, reserved, frame index, timestamp (s)
POSE = struct.Struct("<16d")
DROP_POLICY = "drop-oldest"


class ErrorCode(StrEnum):
    """Why a message was refused. Frame-level codes leave the stream running; the others close it."""

    BAD_HEADER = "bad_header"
    BAD_IMAGE = "undecodable_image"
    BAD_DETECTIONS = "bad_detections"
    FRAME_ORDER = "frame_backwards"
    BAD_MESSAGE = "bad_message"
    UNAUTHORIZED = "unauthorized"
    BAD_START = "bad_start"
    UNKNOWN_MODEL = "unknown_model"
    UNKNOWN_RESUME = "unknown_resume_token"
    BUSY = "stream_busy"
    TOO_MANY = "too_many_streams"
    NO_WORKER = "worker_unavailable"
    INTERNAL = "internal_error"


class StreamError(Exception):
    """A refusal the client is told about as an `error` message; `fatal` ones end the stream."""

    def __init__(self, code: ErrorCode, reason: str, frame: int | None = None, fatal: bool = False):
        super().__init__(reason)
        self.code, self.reason, self.frame, self.fatal = code, reason, frame, fatal

    def message(self) -> dict[str, object]:
        return {"type": "error", "code": self.code.value, "reason": self.reason, "frame": self.frame,
                "fatal": self.fatal}


@dataclass(frozen=True)
class FrameHeader:
    frame: int
    timestamp: float
    pose: np.ndarray | None  # (4, 4) world_from_camera
    flags: int = 0

    @property
    def size(self) -> int:
        return HEADER.size + (POSE.size if self.pose is not None else 0)


def encode_frame(frame: int, timestamp: float, body: bytes, pose: np.ndarray | None = None,
                 flags: int = 0) -> bytes:
    """One binary frame message: header, optional pose, then the JPEG/PNG bytes (or, internally, JSON)."""
    flags |= FLAG_POSE if pose is not None else 0
    head = HEADER.pack(MAGIC, VERSION, flags, 0, frame, timestamp)
    if pose is not None:
        head += POSE.pack(*np.asarray(pose, np.float64).reshape(16))
    return head + body


def decode_header(data: bytes) -> FrameHeader:
    """Parse the header of a binary frame message; StreamError(BAD_HEADER) says what is wrong."""
    if len(data) < HEADER.size:
        raise StreamError(ErrorCode.BAD_HEADER, f"message of {len(data)} bytes is shorter than the "
                                                f"{HEADER.size}-byte frame header")
    magic, version, flags, _, frame, timestamp = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise StreamError(ErrorCode.BAD_HEADER, f"field 'magic': expected {MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise StreamError(ErrorCode.BAD_HEADER, f"field 'version': unsupported version {version}", frame)
    pose = None
    if flags & FLAG_POSE:
        if len(data) < HEADER.size + POSE.size:
            raise StreamError(ErrorCode.BAD_HEADER, "field 'pose': flag set but the 128 pose bytes are missing",
                              frame)
        pose = np.array(POSE.unpack_from(data, HEADER.size), np.float64).reshape(4, 4)
        if not np.isfinite(pose).all() or not np.allclose(pose[3], (0, 0, 0, 1)):
            raise StreamError(ErrorCode.BAD_HEADER, "field 'pose': not a finite 4x4 rigid transform "
                                                    "with last row 0 0 0 1", frame)
    return FrameHeader(frame, timestamp, pose, flags)


class Intrinsics(BaseModel):
    """Pinhole intrinsics of the streamed camera: images of another size are refused, saved runs keep them."""

    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    width: int = Field(gt=0, le=16384)
    height: int = Field(gt=0, le=16384)

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix (the detector places its 3D centres through it)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


class StartMessage(BaseModel):
    """The first message after authentication. `model_version` null selects bring-your-own detections."""

    model_config = ConfigDict(extra="forbid")
    type: Literal["start"]
    model_version: int | None = Field(None, description="ModelVersion id; null: the client sends detections")
    intrinsics: Intrinsics | None = None
    preset: PresetName = Field("default", description=PRESET_HELP)
    options: dict[str, float | int | bool | str | None] = Field(default_factory=dict, description=(
        "tracker settings over the preset, e.g. alpha, high_score, low_score, max_age, iou_threshold"))
    queue_size: int | None = Field(None, ge=1, description="frames waiting per stream before dropping")
    save: bool = Field(False, description="record the stream as a TrackRun")
    name: str = Field("stream", max_length=200)
    classes: list[str] = Field(default_factory=list, description="class names by index, for saved runs")
    columns: list[str] = Field(["x1", "y1", "x2", "y2", "score"], description=(
        "bring-your-own mode: the detection columns, as a `p3dtrack track-dets` DETS.csv header without "
        "`frame`: x1,y1,x2,y2,score then optionally class (an index into `classes`), X,Y,Z and e0..eN"))
    resume: str | None = Field(None, description="resume token from an earlier `started` message")


class DetectionsMessage(BaseModel):
    """Bring-your-own mode: one frame's detections, each row in the stream's `columns` (a DETS.csv header
    of `p3dtrack track-dets` without `frame`: x1, y1, x2, y2, score, then optionally class (as its index), X,
    Y, Z, e0..eN)."""

    type: Literal["frame"]
    frame: int = Field(ge=0, lt=2**32)
    timestamp: float = 0.0
    pose: list[float] | None = Field(None, min_length=16, max_length=16)
    detections: list[list[float]]


class EndMessage(BaseModel):
    type: Literal["end"]


class TrackOut(BaseModel):
    id: int
    box: tuple[float, float, float, float]
    score: float
    cls: int
    center_cam: tuple[float, float, float] | None
    center_world: tuple[float, float, float] | None


class TracksMessage(BaseModel):
    """The answer to one frame; frames are answered in the order they were sent."""

    type: Literal["tracks"]
    frame: int
    timestamp: float
    tracks: list[TrackOut]
    processing_ms: float = Field(description="time the worker spent on this frame")
    queue_ms: float = Field(description="time in the service other than processing: queue and transport")


class DroppedMessage(BaseModel):
    type: Literal["dropped"]
    frames: list[int]
    reason: Literal["queue_full", "worker_lost"]
    policy: str = DROP_POLICY


class StartedMessage(BaseModel):
    type: Literal["started"]
    stream_id: str
    resume_token: str
    next_frame: int = Field(description="the smallest frame index the stream accepts now")
    resumed: bool
    queue_size: int
    drop_policy: str = DROP_POLICY
    run_id: int | None


class EndedMessage(BaseModel):
    type: Literal["ended"]
    frames: int
    dropped: int
    run_id: int | None


class ErrorMessage(BaseModel):
    type: Literal["error"]
    code: ErrorCode
    reason: str
    frame: int | None
    fatal: bool


PROTOCOL_MESSAGES: dict[str, type[BaseModel]] = {
    "start": StartMessage, "frame": DetectionsMessage, "end": EndMessage, "started": StartedMessage,
    "tracks": TracksMessage, "dropped": DroppedMessage, "ended": EndedMessage, "error": ErrorMessage}


def _vec(v: tuple[float, ...] | None) -> list[float] | None:
    return None if v is None else [round(float(x), 4) for x in v]


def tracks_body(frame: int, timestamp: float, tracks: list[TrackState], processing_ms: float) -> bytes:
    """The `tracks` message without `queue_ms`, serialised by hand because it is on every frame's path;
    it ends in `processing_ms` so the API process appends `queue_ms` without parsing it (`with_queue_ms`)."""
    rows = [{"id": t.track_id, "box": [round(float(x), 2) for x in t.box], "score": round(float(t.score), 4),
             "cls": int(t.cls), "center_cam": _vec(t.center_cam), "center_world": _vec(t.center_world)}
            for t in tracks]
    return json.dumps({"type": "tracks", "frame": frame, "timestamp": timestamp, "tracks": rows,
                       "processing_ms": round(processing_ms, 3)}, separators=(",", ":")).encode()


def with_queue_ms(body: bytes, queue_ms: float) -> bytes:
    return body[:-1] + b',"queue_ms":%.3f}' % queue_ms
