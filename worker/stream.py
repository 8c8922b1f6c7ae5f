"""Live streams: the Redis transport between the API process and a stream worker, and the worker's loop.

One stream = one worker loop (a Celery task on the `streams` queue, or a thread in the embedded shape)
with its own tracker. The API process pushes frames onto the stream's bounded Redis list and pops the
answers from another; it never decodes an image or runs the model. The worker snapshots the tracker
with every answer (atomically), so a reconnecting client, or a new worker after this one died, carries on
with the same track ids. Each worker holds a generation number: when the API re-dispatches a stream, an
older worker that wakes up again finds it is no longer the owner and leaves without writing.
"""

from __future__ import annotations

import json
import pickle
import struct
import threading
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Self

import cv2
import numpy as np
import redis
import redis.asyncio as aioredis
from celery import Celery
from pydantic import BaseModel, ValidationError
from sqlalchemy import delete, insert, select

from model.formats.errors import FormatError
from model.track.config import make_config
from model.track.io import Columns as DetsColumns
from model.track.io import check_header as check_dets_header
from model.track.io import to_detections as dets_from_rows
from model.track.learned import LearnedScorer
from model.track.tracker import Tracker
from model.types import Detections, TrackState
from server.api.schemas_streams import (
    FLAG_JSON,
    HEADER,
    DetectionsMessage,
    ErrorCode,
    Intrinsics,
    StreamError,
    decode_header,
    tracks_body,
)
from server.config import StreamSettings, get_settings, stream_settings

if TYPE_CHECKING:
    from fakeredis import FakeServer

    from model.nets.model import P3DTrackModel

END = b"END!"  # internal queue entries next to frames: finish the queued frames, then end
STOP = b"STOP"  # the client went away: stop now, keep the snapshot for a resume
STREAM_TASK = "p3dtrack.stream"
RESULT = struct.Struct("<cIf")  # result entries: kind (T tracks, E error, X ended), frame, processing ms, then JSON


def sync_redis(settings: StreamSettings) -> redis.Redis:
    """The stream transport's client; an in-process Redis (same Lua scripts) when none is configured."""
    if not settings.resolved_redis_url:
        import fakeredis

        return fakeredis.FakeRedis(server=_in_process_redis())
    return redis.Redis.from_url(settings.resolved_redis_url)


def async_redis(settings: StreamSettings) -> aioredis.Redis:
    if not settings.resolved_redis_url:
        import fakeredis

        return fakeredis.FakeAsyncRedis(server=_in_process_redis())
    return aioredis.Redis.from_url(settings.resolved_redis_url)


@lru_cache
def _in_process_redis() -> FakeServer:
    """The embedded shape without a Redis server: the same commands and Lua scripts on an in-memory
    Redis shared by the API's event loop and the stream threads of this one process."""
    import fakeredis

    return fakeredis.FakeServer()


@dataclass(frozen=True)
class StreamKeys:
    """Every Redis key of one stream, named in one place."""

    prefix: str
    sid: str

    def _k(self, name: str) -> str:
        return f"{self.prefix}stream:{self.sid}:{name}"

    @property
    def inbox(self) -> str:
        return self._k("in")

    @property
    def outbox(self) -> str:
        return self._k("out")

    @property
    def heartbeat(self) -> str:
        return self._k("hb")

    @property
    def owner(self) -> str:
        return self._k("owner")

    @property
    def meta(self) -> str:
        return self._k("meta")

    @property
    def snapshot(self) -> str:
        return self._k("snap")

    @property
    def attached(self) -> str:
        return self._k("attached")

    @property
    def rows(self) -> str:
        return self._k("rows")

    def token(self, token: str) -> str:
        return f"{self.prefix}resume:{token}"

    @property
    def active(self) -> str:
        return f"{self.prefix}streams:active"

    def all(self) -> list[str]:
        return [self.inbox, self.outbox, self.heartbeat, self.owner, self.meta, self.snapshot, self.attached,
                self.rows]


# Push a frame; while the list is longer than the queue size, pop the oldest. Atomic against the worker's
# BLPOP, so a frame is either processed or reported dropped, never both. Returns the dropped headers.
OFFER_LUA = """
local n = redis.call('RPUSH', KEYS[1], ARGV[1])
redis.call('PEXPIRE', KEYS[1], ARGV[3])
local dropped = {}
while n > tonumber(ARGV[2]) do
  table.insert(dropped, string.sub(redis.call('LPOP', KEYS[1]), 1, tonumber(ARGV[4])))
  n = n - 1
end
return dropped
"""
# Heartbeat only while still the owner: a re-dispatched stream's old worker learns it must leave.
BEAT_LUA = """
if redis.call('GET', KEYS[1]) ~= ARGV[1] then return 0 end
redis.call('SET', KEYS[2], ARGV[1], 'PX', ARGV[2])
return 1
"""
# A worker's answer with its snapshot and the body a saved run records, only while it owns the stream.
ANSWER_LUA = """
if redis.call('GET', KEYS[1]) ~= ARGV[1] then return 0 end
redis.call('RPUSH', KEYS[2], ARGV[3])
redis.call('EXPIRE', KEYS[2], ARGV[2])
if ARGV[4] == '1' then
  redis.call('HSET', KEYS[3], 'state', ARGV[5], 'last_frame', ARGV[6], 'frames', ARGV[7])
  redis.call('EXPIRE', KEYS[3], ARGV[2])
  redis.call('EXPIRE', KEYS[4], ARGV[2])
end
if ARGV[8] ~= '' then
  redis.call('RPUSH', KEYS[5], ARGV[8])
  redis.call('EXPIRE', KEYS[5], ARGV[2])
end
return 1
"""
# Admission: forget expired entries, refuse at the limit, else hold a slot until ARGV[3] ms from now.
ADMIT_LUA = """
local t = redis.call('TIME')
local now = t[1] * 1000 + math.floor(t[2] / 1000)
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', now)
if not redis.call('ZSCORE', KEYS[1], ARGV[1]) and redis.call('ZCARD', KEYS[1]) >= tonumber(ARGV[2]) then
  return 0
end
redis.call('ZADD', KEYS[1], now + tonumber(ARGV[3]), ARGV[1])
return 1
"""


class StreamMeta(BaseModel):
    """What a worker needs to (re)start a stream; written by the API process at start."""

    team_id: int
    model_version: int | None
    intrinsics: Intrinsics | None
    preset: str = "default"
    options: dict[str, float | int | bool | str | None]
    queue_size: int
    run_id: int | None
    classes: list[str]
    columns: list[str]
    resume_token: str


def encode_result(kind: bytes, frame: int, processing_ms: float, body: bytes) -> bytes:
    return RESULT.pack(kind, frame, processing_ms) + body


def decode_result(entry: bytes) -> tuple[bytes, int, float, bytes]:
    kind, frame, processing_ms = RESULT.unpack_from(entry)
    return kind, frame, processing_ms, entry[RESULT.size:]


class ApiChannel:
    """The API process's side of one stream (asyncio)."""

    def __init__(self, client: aioredis.Redis, keys: StreamKeys, settings: StreamSettings, queue_size: int):
        self.r, self.keys, self.settings, self.queue_size = client, keys, settings, queue_size
        self._offer = client.register_script(OFFER_LUA)
        self._admit = client.register_script(ADMIT_LUA)

    @property
    def _ttl_ms(self) -> int:
        return self.settings.resume_ttl_s * 1000

    @property
    def _hold_ms(self) -> int:
        """How long a stream slot and the attachment last unless refreshed (four heartbeats)."""
        return int(self.settings.heartbeat_s * 4000)

    async def admit(self) -> bool:
        """Take (or refresh) one of the `max_streams` slots; the slot lapses unless refreshed."""
        return bool(await self._admit(keys=[self.keys.active],
                                      args=[self.keys.sid, self.settings.max_streams, self._hold_ms]))

    async def attach(self) -> bool:
        """One client per stream at a time: a resume while the old connection lives is refused."""
        return bool(await self.r.set(self.keys.attached, b"1", nx=True, px=self._hold_ms))

    async def keep_attached(self) -> None:
        await self.r.pexpire(self.keys.attached, self._hold_ms)

    async def create(self, meta: StreamMeta) -> None:
        async with self.r.pipeline(transaction=True) as pipe:
            pipe.set(self.keys.meta, meta.model_dump_json(), px=self._ttl_ms)
            pipe.set(self.keys.token(meta.resume_token), self.keys.sid, px=self._ttl_ms)
            pipe.delete(self.keys.inbox, self.keys.outbox, self.keys.snapshot, self.keys.owner)
            await pipe.execute()

    async def meta(self) -> StreamMeta | None:
        raw = await self.r.get(self.keys.meta)
        return None if raw is None else StreamMeta.model_validate_json(raw)

    async def last_frame(self) -> int:
        """The last frame the worker answered (-1 before any); a resume continues after it."""
        raw = await self.r.hget(self.keys.snapshot, "last_frame")
        return -1 if raw is None else int(raw)

    async def new_generation(self, fresh_queue: bool) -> int:
        """Make a fresh worker the owner; an older one can write nothing more and stops at its next
        heartbeat. A failover keeps the queued frames for the new worker, a resume starts empty."""
        async with self.r.pipeline(transaction=True) as pipe:
            pipe.incr(self.keys.owner)
            if fresh_queue:
                pipe.delete(self.keys.inbox, self.keys.outbox)
            pipe.pexpire(self.keys.owner, self._ttl_ms)
            pipe.delete(self.keys.heartbeat)
            generation, *_ = await pipe.execute()
        return int(generation)

    async def worker_alive(self, generation: int) -> bool:
        beat = await self.r.get(self.keys.heartbeat)
        return beat is not None and int(beat) == generation

    async def offer(self, entry: bytes) -> list[int]:
        """Queue a frame; returns the frames dropped to keep the queue bounded (drop-oldest)."""
        dropped = await self._offer(keys=[self.keys.inbox],
                                    args=[entry, self.queue_size, self._ttl_ms, HEADER.size])
        return [HEADER.unpack(d)[4] for d in dropped]

    async def control(self, marker: bytes) -> None:
        """END goes behind the queued frames; STOP ahead of them (the client is gone, skip the rest)."""
        if marker == END:
            await self.r.rpush(self.keys.inbox, marker)
        else:
            async with self.r.pipeline(transaction=True) as pipe:
                pipe.delete(self.keys.inbox)
                pipe.rpush(self.keys.inbox, marker)
                pipe.pexpire(self.keys.inbox, self._ttl_ms)
                await pipe.execute()

    async def result(self, timeout: float) -> bytes | None:
        popped = await self.r.blpop([self.keys.outbox], timeout=timeout)
        return None if popped is None else popped[1]

    async def detach(self, finished: bool) -> None:
        """Leave the stream: all of it when it ended, else keep what a resume needs."""
        meta = await self.meta()
        async with self.r.pipeline(transaction=True) as pipe:
            pipe.zrem(self.keys.active, self.keys.sid)
            pipe.delete(self.keys.attached)
            if finished:
                pipe.delete(*self.keys.all())
                if meta is not None:
                    pipe.delete(self.keys.token(meta.resume_token))
            await pipe.execute()


class WorkerChannel:
    """The worker's side of one stream (blocking); `alive` turns False when it lost ownership."""

    def __init__(self, client: redis.Redis, keys: StreamKeys, generation: int, settings: StreamSettings):
        self.r, self.keys, self.generation, self.settings = client, keys, generation, settings
        self._beat = client.register_script(BEAT_LUA)
        self._answer = client.register_script(ANSWER_LUA)
        self.alive = self.beat()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat_loop, daemon=True, name=f"beat-{keys.sid[:8]}")

    def beat(self) -> bool:
        return bool(self._beat(keys=[self.keys.owner, self.keys.heartbeat],
                               args=[self.generation, int(self.settings.heartbeat_s * 1000)]))

    def _beat_loop(self) -> None:
        """Beat from a thread so a long model call is not mistaken for a dead worker."""
        while self.alive and not self._stop.wait(self.settings.heartbeat_s / 4):
            try:
                self.alive = self.beat()
            except redis.RedisError:
                continue

    def __enter__(self) -> Self:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join()
        if self.alive:
            self.r.delete(self.keys.heartbeat)

    def take(self, timeout: float) -> bytes | None:
        popped = self.r.blpop([self.keys.inbox], timeout=timeout)
        return None if popped is None else popped[1]

    def answer(self, result: bytes, snapshot: dict[str, bytes | int] | None, saved: bytes | None = None) -> None:
        """The answer, the tracker snapshot that produced it and (saved runs) the body to record, written
        atomically and only while this worker owns the stream: a resumed stream never repeats or skips a
        frame's effect on the tracker or the run, and a stale worker writes nothing."""
        snap = snapshot or {}
        self.alive = bool(self._answer(
            keys=[self.keys.owner, self.keys.outbox, self.keys.snapshot, self.keys.meta, self.keys.rows],
            args=[self.generation, self.settings.resume_ttl_s, result, int(snapshot is not None),
                  snap.get("state", b""), snap.get("last_frame", -1), snap.get("frames", 0), saved or b""]))

    def snapshot(self) -> dict[bytes, bytes]:
        return self.r.hgetall(self.keys.snapshot)


def detection_columns(columns: list[str]) -> DetsColumns:
    """Check a stream's detection columns (a DETS.csv header without `frame`): which optional ones it has."""
    return check_dets_header("start message", ["frame", *columns])


def parse_detections(msg: DetectionsMessage, columns: list[str], layout: DetsColumns) -> Detections:
    """One message's rows, in the stream's `columns` (`detection_columns` gives their `layout`; a class is its
    index in the start message's `classes`); FormatError names the frame, the row (as the line) and the
    column, with the checks `p3dtrack track-dets` applies to a DETS.csv."""
    where = f"frame {msg.frame}"
    for i, row in enumerate(msg.detections):
        if len(row) != len(columns):
            raise FormatError(where, f"{len(row)} columns, the stream's columns are {','.join(columns)}", i + 1,
                              columns[min(len(row), len(columns) - 1)])
    a = np.asarray(msg.detections, np.float64).reshape(-1, len(columns))
    bad = ~np.isfinite(a)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise FormatError(where, "not a finite number", int(i) + 1, columns[j])
    checks = [(a[:, 2] < a[:, 0], 2, "x2 is left of x1"), (a[:, 3] < a[:, 1], 3, "y2 is above y1")]
    if layout.has_class:
        cls = a[:, layout.index("class")]
        checks.append(((cls < 0) | (cls != np.round(cls)), layout.index("class"), "class must be a class index: 0, 1, ..."))
    if layout.has_center:
        checks.append((a[:, layout.index("Z")] <= 0, layout.index("Z"), "Z must be positive (in front of the camera)"))
    for bad_rows, column, message in checks:
        if bad_rows.any():
            raise FormatError(where, message, int(np.argmax(bad_rows)) + 1, columns[column])
    return dets_from_rows(a, layout)


def decode_image(body: bytes, frame: int, intrinsics: Intrinsics | None) -> np.ndarray:
    """JPEG or PNG bytes to an RGB array, refusing what cannot be decoded or mismatches the camera."""
    image = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR) if body else None
    if image is None:
        raise StreamError(ErrorCode.BAD_IMAGE, f"frame {frame}: {len(body)} bytes are not a JPEG or PNG image",
                          frame)
    if intrinsics is not None and image.shape[:2] != (intrinsics.height, intrinsics.width):
        raise StreamError(ErrorCode.BAD_IMAGE, f"frame {frame}: image is {image.shape[1]}x{image.shape[0]}, the "
                                               f"camera {intrinsics.width}x{intrinsics.height}", frame)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


class RunRecorder:
    """Saves a stream as a TrackRun. Answers queue in Redis with the snapshot and are written to the
    database in batches, off the per-frame path; a resumed worker rewrites the unflushed tail."""

    def __init__(self, client: redis.Redis, keys: StreamKeys, run_id: int, classes: list[str], flushed: int):
        self.r, self.keys, self.run_id, self.classes, self.flushed = client, keys, run_id, classes, flushed

    def flush(self, last_frame: int) -> None:
        from server.db.models import TrackBox, TrackRun
        from server.db.session import session_scope

        bodies = self.r.lrange(self.keys.rows, 0, -1)
        rows = []
        for body in bodies:
            message = json.loads(body)
            for t in message["tracks"]:
                cam, world = t["center_cam"] or (None,) * 3, t["center_world"] or (None,) * 3
                cls = self.classes[t["cls"]] if 0 <= t["cls"] < len(self.classes) else str(t["cls"])
                x1, y1, x2, y2 = t["box"]
                rows.append({"run_id": self.run_id, "frame": message["frame"], "track_id": t["id"], "cls": cls,
                             "score": t["score"], "x1": x1, "y1": y1, "x2": x2, "y2": y2, "cx": cam[0],
                             "cy": cam[1], "cz": cam[2], "wx": world[0], "wy": world[1], "wz": world[2]})
        with session_scope() as session:
            # The row lock keeps a concurrent DELETE /v1/runs/{id} out until the batch is in; once the run
            # is deleted, its rows are dropped here and the stream goes on unsaved.
            if session.scalar(select(TrackRun.id).where(TrackRun.id == self.run_id).with_for_update()) is not None:
                session.execute(delete(TrackBox).where(TrackBox.run_id == self.run_id, TrackBox.frame > self.flushed))
                if rows:
                    session.execute(insert(TrackBox), rows)
        with self.r.pipeline(transaction=True) as pipe:
            pipe.ltrim(self.keys.rows, len(bodies), -1)
            pipe.hset(self.keys.snapshot, "flushed", last_frame)
            pipe.execute()
        self.flushed = last_frame


# The tracker's parts rebuilt from the stream's meta instead of snapshotted (a learned scorer holds a network).
UNSNAPSHOTTED = ("config", "scorer")


class StreamSession:
    """One stream on a worker: its tracker (restored from the snapshot), its detector, its recorder."""

    def __init__(self, client: redis.Redis, keys: StreamKeys, meta: StreamMeta, snapshot: dict[bytes, bytes]):
        self.meta = meta
        self.layout = detection_columns(meta.columns)  # checked by the API at start; once, not per frame
        model = None if meta.model_version is None else load_model_version(meta.team_id, meta.model_version)
        config = make_config(meta.preset, **meta.options)
        self.tracker = Tracker(config, LearnedScorer(model) if model is not None and config.use_gnn else None)
        self.detector = None if model is None else model.detect
        self.K = None if meta.intrinsics is None else meta.intrinsics.K  # where the detector's 3D centres go
        self.last_frame, self.frames, flushed = -1, 0, -1
        if snapshot:
            vars(self.tracker).update(pickle.loads(snapshot[b"state"]))
            self.last_frame, self.frames = int(snapshot[b"last_frame"]), int(snapshot[b"frames"])
            flushed = int(snapshot.get(b"flushed", -1))
        classes = meta.classes or (list(model.config.classes) if model is not None else [])
        self.recorder = None if meta.run_id is None else RunRecorder(client, keys, meta.run_id, classes, flushed)

    def detections(self, entry: bytes) -> tuple[int, float, Detections, np.ndarray | None]:
        header = decode_header(entry)
        body = entry[header.size:]
        if header.flags & FLAG_JSON:
            try:
                msg = DetectionsMessage.model_validate_json(body)
                dets = parse_detections(msg, self.meta.columns, self.layout)
            except (ValidationError, FormatError) as error:
                raise StreamError(ErrorCode.BAD_DETECTIONS, str(error), header.frame) from None
            pose = None if msg.pose is None else np.asarray(msg.pose, np.float64).reshape(4, 4)
            return header.frame, header.timestamp, dets, pose
        image = decode_image(body, header.frame, self.meta.intrinsics)
        return header.frame, header.timestamp, self.detector(image, K=self.K), header.pose

    def step(self, entry: bytes) -> tuple[bytes, dict[str, bytes | int] | None, bytes | None]:
        """One queued frame: the result entry, the snapshot after it, and the body a saved run keeps."""
        start = time.perf_counter()
        try:
            frame, timestamp, dets, pose = self.detections(entry)
            try:
                states: list[TrackState] = self.tracker.update(dets, pose)
            except Exception as error:  # a tracker bug on one frame must not end every client's stream
                raise StreamError(ErrorCode.INTERNAL, f"frame {frame}: tracking failed: {error!r}", frame) from error
        except StreamError as error:
            frame = error.frame if error.frame is not None else HEADER.unpack_from(entry)[4]
            return encode_result(b"E", frame, 0.0, json.dumps(error.message()).encode()), None, None
        self.last_frame, self.frames = frame, self.frames + 1
        ms = (time.perf_counter() - start) * 1000
        body = tracks_body(frame, timestamp, states, ms)
        state = pickle.dumps({k: v for k, v in vars(self.tracker).items() if k not in UNSNAPSHOTTED},
                             protocol=pickle.HIGHEST_PROTOCOL)
        snapshot = {"state": state, "last_frame": frame, "frames": self.frames}
        return encode_result(b"T", frame, ms, body), snapshot, body if self.recorder else None


@lru_cache(maxsize=4)
def _checkpoint_model(checkpoint_key: str) -> P3DTrackModel:
    """One copy per worker process of each model its streams use (on the GPU when there is one)."""
    import tempfile

    import torch

    from model.nets import load_model
    from server.storage import get_storage

    if stream_settings().torch_threads:
        torch.set_num_threads(stream_settings().torch_threads)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "checkpoint.pt"
        get_storage().download(checkpoint_key, path)
        return load_model(path, "cuda" if torch.cuda.is_available() else "cpu")


def load_model_version(team_id: int, model_version: int) -> P3DTrackModel:
    """The team's model version; StreamError(UNKNOWN_MODEL) when it is missing or its checkpoint unusable."""
    from server.db.models import ModelVersion
    from server.db.session import session_scope

    with session_scope() as session:
        version = session.get(ModelVersion, model_version)
        if version is None or version.team_id != team_id:
            raise StreamError(ErrorCode.UNKNOWN_MODEL, f"model version {model_version} not found", fatal=True)
        key = version.checkpoint_key
    try:
        return _checkpoint_model(key)
    except (FormatError, OSError, KeyError, RuntimeError) as error:
        raise StreamError(ErrorCode.UNKNOWN_MODEL, f"model version {model_version}: checkpoint {key} is "
                                                   f"unusable: {error}", fatal=True) from None


def run_stream(sid: str, generation: int) -> None:
    """The worker loop of one stream: answer queued frames in order until END, STOP or lost ownership."""
    settings = stream_settings()
    client = sync_redis(settings)
    keys = StreamKeys(settings.key_prefix, sid)
    with WorkerChannel(client, keys, generation, settings) as channel:
        raw = client.get(keys.meta)
        if not channel.alive or raw is None:
            return
        try:
            session = StreamSession(client, keys, StreamMeta.model_validate_json(raw), channel.snapshot())
        except StreamError as error:
            channel.answer(encode_result(b"E", 0, 0.0, json.dumps(error.message()).encode()), None)
            return
        if session.recorder is not None:
            session.recorder.flush(session.last_frame)
        since_flush = 0
        while channel.alive:
            entry = channel.take(timeout=settings.heartbeat_s / 4)
            if entry is None:
                continue
            if entry in (END, STOP):
                if session.recorder is not None:
                    session.recorder.flush(session.last_frame)
                if entry == END:
                    channel.answer(encode_result(b"X", max(session.last_frame, 0), 0.0,
                                                 json.dumps({"frames": session.frames}).encode()), None)
                return
            result, snapshot, body = session.step(entry)
            if not channel.alive:
                return
            channel.answer(result, snapshot, body)
            since_flush += body is not None
            if session.recorder is not None and since_flush >= settings.flush_frames:
                session.recorder.flush(session.last_frame)
                since_flush = 0


def register_task(app: Celery) -> None:
    """Make `app` (the stream workers' Celery app) run streams. Acknowledged at once: a lost stream is
    re-dispatched by the API process from its heartbeat, not redelivered by the broker."""
    app.task(name=STREAM_TASK, acks_late=False, ignore_result=True)(run_stream)


def dispatch(sid: str, generation: int) -> None:
    """Start the stream's worker: a Celery task on the stream queue, or a thread in the embedded shape."""
    if get_settings().embedded:
        threading.Thread(target=run_stream, args=(sid, generation), daemon=True, name=f"stream-{sid[:8]}").start()
    else:
        from worker.celery_app import get_celery

        get_celery().send_task(STREAM_TASK, args=[sid, generation], queue=stream_settings().queue)
