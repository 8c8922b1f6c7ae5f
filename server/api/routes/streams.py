"""`WS /v1/streams`: live tracking. This process only authenticates, checks frame headers and order,
and moves bytes between the socket and the stream's Redis lists; a stream worker does the tracking."""

from __future__ import annotations

import asyncio
import contextlib
import json
import secrets
import time
import uuid
from collections import OrderedDict

import redis.asyncio as aioredis
from fastapi import APIRouter, WebSocket
from pydantic import ValidationError
from redis.exceptions import RedisError
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect, WebSocketState

from model.formats.errors import FormatError
from model.track.config import make_config
from server.api.schemas_streams import (
    FLAG_JSON,
    FLAG_POSE,
    HEADER,
    POSE,
    PROTOCOL_MESSAGES,
    DroppedMessage,
    EndedMessage,
    ErrorCode,
    StartedMessage,
    StartMessage,
    StreamError,
    decode_header,
    encode_frame,
    with_queue_ms,
)
from server.auth import active_key
from server.config import StreamSettings, stream_settings
from server.db.models import ModelVersion, TrackRun
from server.db.session import session_scope
from worker.stream import (
    END,
    STOP,
    ApiChannel,
    StreamKeys,
    StreamMeta,
    async_redis,
    decode_result,
    detection_columns,
    dispatch,
)

PROTOCOL = """Live tracking over a WebSocket at `/v1/streams` (full text: docs/streaming.md).

1. Authenticate: `Authorization: Bearer <key>` on the upgrade request, or (browsers) a first text
   message `{"type": "auth", "key": "<key>"}`.
2. Send `start` (model_version or null for bring-your-own detections, intrinsics, options, queue_size,
   save, resume). The server answers `started` with the stream id, a resume token and `next_frame`.
3. Send frames, with strictly increasing indices: binary messages of a 20-byte little-endian header
   (`P3DF`, version 1, flags (1 = pose follows), 2 reserved bytes, uint32 frame, float64 timestamp),
   optionally 16 float64 (row-major 4x4 world_from_camera), then JPEG or PNG bytes; or, for
   bring-your-own detections, text `{"type": "frame", "frame", "timestamp", "pose", "detections"}`
   with rows x1, y1, x2, y2, score[, X, Y, Z[, e0..eN]].
4. Every frame gets one answer: `tracks` (in frame order), `error` (the stream goes on), or a place in
   a `dropped` message (drop-oldest once `queue_size` frames wait; the newest frame always enters).
5. Send `{"type": "end"}`; the server answers the frames still queued, then `ended`.

A client that reconnects with `resume` continues with the same track ids from `next_frame`.
`GET /v1/streams/protocol` returns the JSON schema of every message."""

router = APIRouter(tags=["streams"])


@router.get("/v1/streams/protocol", summary="The live-tracking WebSocket protocol", description=PROTOCOL)
def protocol() -> dict[str, object]:
    return {"endpoint": "/v1/streams",
            "frame_header": {"struct": HEADER.format, "magic": "P3DF", "version": 1, "size": HEADER.size,
                             "pose_struct": POSE.format, "flags": {"pose": 1}},
            "messages": {name: model.model_json_schema() for name, model in PROTOCOL_MESSAGES.items()}}


def _team_id(key: str) -> int | None:
    """The key's team, None for an unknown or revoked key; a read-only key is refused: a stream runs a model
    for the team and may save a run."""
    with session_scope() as session:
        row = active_key(session, key)
        if row is not None and row.read_only:
            raise StreamError(ErrorCode.UNAUTHORIZED, f"key {row.prefix} is read-only: streaming takes a full key",
                              fatal=True)
        return None if row is None else row.team_id


def _new_run(team_id: int, start: StartMessage) -> int | None:
    """Check the model version belongs to the team and, when asked, open the TrackRun the worker fills."""
    with session_scope() as session:
        if start.model_version is not None:
            version = session.get(ModelVersion, start.model_version)
            if version is None or version.team_id != team_id:
                raise StreamError(ErrorCode.UNKNOWN_MODEL, f"model version {start.model_version} not found",
                                  fatal=True)
        if not start.save:
            return None
        run = TrackRun(team_id=team_id, model_version_id=start.model_version, source="stream",
                       config={"name": start.name, "preset": start.preset, "options": start.options,
                               "intrinsics": start.intrinsics.model_dump() if start.intrinsics else None})
        session.add(run)
        session.flush()
        return run.id


class StreamLink:
    """One client connection to one stream: the order check, the frames in flight, failover."""

    def __init__(self, ws: WebSocket, channel: ApiChannel, settings: StreamSettings, last_frame: int,
                 meta: StreamMeta, key: str):
        self.ws, self.channel, self.settings, self.key = ws, channel, settings, key
        self.last_frame, self.run_id, self.images = last_frame, meta.run_id, meta.model_version is not None
        self.pending: OrderedDict[int, float] = OrderedDict()  # frame -> arrival; at most queue_size + 1
        self.dropped = 0
        self.generation = 0
        self._send_lock = asyncio.Lock()
        self._answered = asyncio.Event()

    async def send(self, message: dict[str, object] | bytes) -> None:
        data = message.decode() if isinstance(message, bytes) else json.dumps(message)
        async with self._send_lock:
            await self.ws.send_text(data)

    async def start_worker(self, fresh_queue: bool) -> None:
        self.generation = await self.channel.new_generation(fresh_queue)
        await run_in_threadpool(dispatch, self.channel.keys.sid, self.generation)

    def _entry(self, message: dict[str, object]) -> bytes:
        """Turn a client message into a queue entry: a frame header (+ image or JSON) the worker reads."""
        if message.get("bytes") is not None:
            data = message["bytes"]
            header = decode_header(data)
            frame = header.frame
            if header.flags & ~FLAG_POSE:
                raise StreamError(ErrorCode.BAD_HEADER, f"field 'flags': only bit {FLAG_POSE} (pose) may be set, "
                                                        f"got {header.flags}", frame)
            if not self.images:
                raise StreamError(ErrorCode.BAD_MESSAGE, "this stream tracks your detections: send JSON "
                                                         "`frame` messages, not images", frame)
        else:
            try:
                obj = json.loads(message["text"])
            except json.JSONDecodeError as error:
                raise StreamError(ErrorCode.BAD_MESSAGE, f"not JSON: {error}") from None
            if not isinstance(obj, dict):
                raise StreamError(ErrorCode.BAD_MESSAGE, "expected a JSON object")
            kind = obj.get("type")
            if kind == "end":
                return END
            frame, timestamp = obj.get("frame"), obj.get("timestamp", 0.0)
            known = frame if isinstance(frame, int) else None
            if kind != "frame" or self.images:
                expected = "a binary image frame or 'end'" if self.images else "'frame' or 'end'"
                raise StreamError(ErrorCode.BAD_MESSAGE, f"field 'type': expected {expected}, got {kind!r}", known)
            if known is None or not 0 <= frame < 2**32:
                raise StreamError(ErrorCode.BAD_MESSAGE, f"field 'frame': expected an integer 0..2^32-1, "
                                                         f"got {frame!r}")
            if not isinstance(timestamp, int | float):
                raise StreamError(ErrorCode.BAD_MESSAGE, "field 'timestamp': expected a number", frame)
            data = encode_frame(frame, float(timestamp), message["text"].encode(), flags=FLAG_JSON)
        if frame <= self.last_frame:
            raise StreamError(ErrorCode.FRAME_ORDER, f"frame {frame} is not after frame {self.last_frame}", frame)
        return data

    async def receive(self) -> bool:
        """Client -> queue until `end` (True) or a disconnect (False)."""
        while True:
            await self._room()
            message = await self.ws.receive()
            if message["type"] == "websocket.disconnect":
                return False
            try:
                entry = self._entry(message)
            except StreamError as error:
                await self.send(error.message())
                continue
            if entry == END:
                await self.channel.control(END)
                return True
            frame = HEADER.unpack_from(entry)[4]
            self.last_frame = frame
            self.pending[frame] = time.perf_counter()
            dropped = await self.channel.offer(entry)
            if dropped:
                await self._drop(dropped, "queue_full")

    async def _room(self) -> None:
        """A client that stops reading answers must not pile them up in Redis: once more frames than the
        queue, the worker and as many answers again are unanswered, stop reading its frames (TCP then
        slows the client down) until answers go out again."""
        while len(self.pending) > 2 * self.channel.queue_size + 1:
            self._answered.clear()
            await self._answered.wait()

    async def _drop(self, frames: list[int], reason: str) -> None:
        for frame in frames:
            self.pending.pop(frame, None)
        self._answered.set()
        self.dropped += len(frames)
        await self.send(DroppedMessage(type="dropped", frames=frames, reason=reason).model_dump())

    async def forward(self) -> StreamError | None:
        """Worker -> client until `ended` (None) or a fatal error; re-dispatches a stream whose worker died."""
        poll = self.settings.heartbeat_s / 4
        dispatched, seen, failovers, refreshed = time.monotonic(), False, 0, time.monotonic()
        key_checked = refreshed
        while True:
            entry = await self.channel.result(timeout=poll)
            now = time.monotonic()
            if now - refreshed > poll:
                refreshed = now
                await self.channel.keep_attached()
                await self.channel.admit()
            if now - key_checked > self.settings.key_check_s:
                key_checked = now
                if await run_in_threadpool(_team_id, self.key) is None:
                    return StreamError(ErrorCode.UNAUTHORIZED, "the stream's API key was revoked", fatal=True)
            if entry is None:
                if await self.channel.worker_alive(self.generation):
                    seen = True
                elif seen or now - dispatched > self.settings.start_timeout_s:
                    failovers += 1
                    if not seen or failovers > self.settings.max_failovers:
                        return StreamError(ErrorCode.NO_WORKER, "no stream worker took the stream "
                                                                f"(failovers: {failovers - 1})", fatal=True)
                    await self.start_worker(fresh_queue=False)
                    dispatched, seen = now, False
                continue
            kind, frame, processing_ms, body = decode_result(entry)
            if kind == b"X":
                if self.pending:
                    await self._drop(list(self.pending), "worker_lost")
                frames = json.loads(body)["frames"]
                await self.send(EndedMessage(type="ended", frames=frames, dropped=self.dropped,
                                             run_id=self.run_id).model_dump())
                return None
            lost = [f for f in self.pending if f < frame]
            if lost:
                await self._drop(lost, "worker_lost")
            arrived = self.pending.pop(frame, None)
            self._answered.set()
            if kind == b"E":
                error = json.loads(body)
                if error["fatal"]:
                    return StreamError(ErrorCode(error["code"]), error["reason"], error["frame"], fatal=True)
                await self.send(body)
                continue
            total_ms = 0.0 if arrived is None else (time.perf_counter() - arrived) * 1000
            await self.send(with_queue_ms(body, max(total_ms - processing_ms, 0.0)))


async def _text(ws: WebSocket, what: str) -> str:
    message = await ws.receive()
    if message["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(message.get("code", 1000))
    if message.get("text") is None:
        raise StreamError(ErrorCode.BAD_START, f"expected the {what} as a JSON text message", fatal=True)
    return message["text"]


async def _open(ws: WebSocket, client: aioredis.Redis, settings: StreamSettings) -> StreamLink:
    """Authenticate, read `start`, admit the stream and start its worker; StreamError says why not."""
    auth = ws.headers.get("authorization", "")
    key = auth[7:].strip() if auth.lower().startswith("bearer ") else None
    if key is None:
        try:
            first = json.loads(await _text(ws, "auth message"))
        except json.JSONDecodeError:
            first = None
        if not isinstance(first, dict) or first.get("type") != "auth" or not isinstance(first.get("key"), str):
            raise StreamError(ErrorCode.UNAUTHORIZED, "send 'Authorization: Bearer <key>' or a first message "
                                                      "{\"type\": \"auth\", \"key\": \"<key>\"}", fatal=True)
        key = first["key"]
    team_id = await run_in_threadpool(_team_id, key)
    if team_id is None:
        raise StreamError(ErrorCode.UNAUTHORIZED, "unknown or revoked API key", fatal=True)
    try:
        start = StartMessage.model_validate_json(await _text(ws, "start message"))
    except ValidationError as error:
        problems = "; ".join(f"field '{'.'.join(map(str, e['loc']))}': {e['msg']}" for e in error.errors())
        raise StreamError(ErrorCode.BAD_START, f"start message: {problems}", fatal=True) from None

    if start.resume is not None:
        sid = await client.get(StreamKeys(settings.key_prefix, "").token(start.resume))
        channel = ApiChannel(client, StreamKeys(settings.key_prefix, sid.decode() if sid else ""), settings, 1)
        meta = await channel.meta() if sid else None
        if meta is None or meta.team_id != team_id:
            raise StreamError(ErrorCode.UNKNOWN_RESUME, "unknown or expired resume token", fatal=True)
        channel.queue_size = meta.queue_size
    else:
        try:
            make_config(start.preset, **start.options)
        except (ValueError, TypeError) as error:
            raise StreamError(ErrorCode.BAD_START, f"field 'options': {error}", fatal=True) from None
        try:
            detection_columns(start.columns)
        except FormatError as error:
            raise StreamError(ErrorCode.BAD_START, f"field 'columns': {error.message}", fatal=True) from None
        queue_size = min(start.queue_size or settings.queue_size, settings.max_queue_size)
        channel = ApiChannel(client, StreamKeys(settings.key_prefix, uuid.uuid4().hex), settings, queue_size)
        meta = StreamMeta(team_id=team_id, model_version=start.model_version, intrinsics=start.intrinsics,
                          preset=start.preset, options=start.options, queue_size=queue_size, run_id=None,
                          classes=start.classes, columns=start.columns, resume_token=secrets.token_urlsafe(24))
    if not await channel.attach():
        raise StreamError(ErrorCode.BUSY, "this stream is still connected elsewhere; retry once that "
                                          "connection has closed", fatal=True)
    if not await channel.admit():
        await channel.detach(finished=False)
        raise StreamError(ErrorCode.TOO_MANY, f"the service is at its limit of {settings.max_streams} "
                                              "concurrent streams; retry later", fatal=True)
    try:
        if start.resume is None:
            meta.run_id = await run_in_threadpool(_new_run, team_id, start)
            await channel.create(meta)
        link = StreamLink(ws, channel, settings, await channel.last_frame(), meta, key)
        await link.start_worker(fresh_queue=True)
    except BaseException:
        await channel.detach(finished=start.resume is None)
        raise
    await link.send(StartedMessage(type="started", stream_id=channel.keys.sid, resume_token=meta.resume_token,
                                   next_frame=link.last_frame + 1, resumed=start.resume is not None,
                                   queue_size=channel.queue_size, run_id=meta.run_id).model_dump())
    return link


async def _serve(link: StreamLink) -> None:
    """Run both directions; on `end` wait for the last answers, on anything else stop the worker and
    keep the snapshot so the client can resume."""
    receiver = asyncio.create_task(link.receive())
    forwarder = asyncio.create_task(link.forward())
    outcome: StreamError | None | str = "disconnected"
    try:
        done, _ = await asyncio.wait({receiver, forwarder}, return_when=asyncio.FIRST_COMPLETED)
        if receiver in done and receiver.exception() is None and receiver.result():
            await asyncio.wait({forwarder})
        if forwarder.done() and forwarder.exception() is None:
            outcome = forwarder.result()
    finally:
        for task in (receiver, forwarder):
            task.cancel()
        if outcome is not None:
            await link.channel.control(STOP)
        await link.channel.detach(finished=outcome is None)
    if isinstance(outcome, StreamError):
        raise outcome


async def _tell(ws: WebSocket, error: StreamError) -> None:
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        await ws.send_text(json.dumps(error.message()))


@router.websocket("/v1/streams")
async def stream(ws: WebSocket) -> None:
    await ws.accept()
    settings = stream_settings()
    client = async_redis(settings)
    refusal: StreamError | None = None
    try:
        await _serve(await _open(ws, client, settings))
    except StreamError as error:
        refusal = error
    except RedisError as error:
        refusal = StreamError(ErrorCode.NO_WORKER, f"live streams need Redis (P3D_STREAM_REDIS_URL), "
                                                   f"which is not reachable: {error}", fatal=True)
    except WebSocketDisconnect:
        pass
    finally:
        await client.aclose()
        if refusal is not None:
            await _tell(ws, refusal)
        if ws.client_state == WebSocketState.CONNECTED:
            # The close frame repeats a refusal's reason (policy violation, 1008): a client still sending
            # its opening messages when the server refuses sees the connection closed, not the message.
            code, reason = (1008, f"{refusal.code.value}: {refusal.reason}") if refusal else (1000, "")
            with contextlib.suppress(WebSocketDisconnect, RuntimeError):
                await ws.close(code, reason.encode()[:123].decode(errors="ignore"))
