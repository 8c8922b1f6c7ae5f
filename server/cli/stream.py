"""`p3dtrack stream`: a live-tracking client, and `p3dtrack stream-worker`: the Celery worker serving streams.

`StreamClient` is the one asyncio client of `WS /v1/streams`; the benchmark and the tests use it too.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import typer

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


class StreamClient:
    """One stream: `connect` sends `start` and returns with the `started` message in `.started`."""

    def __init__(self, ws: Any, started: dict[str, Any]):
        self.ws, self.started = ws, started

    @classmethod
    async def connect(cls, url: str, key: str, start: dict[str, Any], header_auth: bool = True) -> StreamClient:
        """`header_auth` False authenticates with a first message, as a browser must."""
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        headers = {"Authorization": f"Bearer {key}"} if header_auth else None
        ws = await connect(url.rstrip("/") + "/v1/streams", additional_headers=headers, max_size=None,
                           compression=None)
        opening = ([json.dumps({"type": "auth", "key": key})] if not header_auth else []) + [
            json.dumps({"type": "start", **start})]
        try:
            for message in opening:
                await ws.send(message)
            reply = json.loads(await ws.recv())
        except ConnectionClosed as closed:  # refused (a bad key, say) before our messages were read
            raise ConnectionRefusedError(closed.rcvd.reason if closed.rcvd else "closed") from None
        if reply["type"] != "started":
            await ws.close()
            raise ConnectionRefusedError(f"{reply.get('code')}: {reply.get('reason')}")
        return cls(ws, reply)

    async def send_image(self, frame: int, timestamp: float, data: bytes, pose: np.ndarray | None = None) -> None:
        from server.api.schemas_streams import encode_frame

        await self.ws.send(encode_frame(frame, timestamp, data, pose))

    async def send_detections(self, frame: int, timestamp: float, rows: list[list[float]],
                              pose: np.ndarray | None = None) -> None:
        message = {"type": "frame", "frame": frame, "timestamp": timestamp, "detections": rows}
        if pose is not None:
            message["pose"] = np.asarray(pose, float).reshape(16).tolist()
        await self.ws.send(json.dumps(message))

    async def end(self) -> None:
        await self.ws.send(json.dumps({"type": "end"}))

    async def messages(self) -> AsyncIterator[dict[str, Any]]:
        """Server messages until `ended` (included) or the server closes the socket."""
        from websockets.exceptions import ConnectionClosed

        try:
            async for raw in self.ws:
                message = json.loads(raw)
                yield message
                if message["type"] == "ended":
                    return
        except ConnectionClosed:
            return

    async def close(self) -> None:
        await self.ws.close()


def dets_frames(path: Path) -> tuple[list[str], list[str], Iterator[tuple[int, list[list[float]]]]]:
    """A DETS.csv of `p3dtrack track-dets`: its columns after `frame` (a class as its index), its class names
    by index, and every frame's rows in those columns."""
    from model.track.io import BASE_COLUMNS, CENTER_COLUMNS, CLASS_COLUMN, read_dets_csv

    by_frame, num_frames, class_names = read_dets_csv(path)
    like, with_class = next(iter(by_frame.values())), bool(class_names)
    columns = [*BASE_COLUMNS[1:], *([CLASS_COLUMN] if with_class else []), *(CENTER_COLUMNS if like.centers is not None else ()),
               *(f"e{j}" for j in range(0 if like.embeddings is None else like.embeddings.shape[1]))]

    def rows(frame: int) -> list[list[float]]:
        dets = by_frame.get(frame)
        if dets is None:
            return []
        parts = [dets.boxes, dets.scores[:, None]] + ([dets.classes[:, None]] if with_class else [])
        parts += [a for a in (dets.centers, dets.embeddings) if a is not None]
        return np.hstack(parts).astype(float).round(4).tolist()

    return columns, [class_names[i] for i in range(len(class_names))], ((f, rows(f)) for f in range(num_frames))


def _images(source: Path) -> Iterator[tuple[bytes, float]]:
    """Encoded frames (JPEG for video) and their source frame rate, from a video or an image folder."""
    import cv2

    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise typer.BadParameter(f"{source}: no .jpg or .png images")
        for path in files:
            yield path.read_bytes(), 0.0
        return
    video = cv2.VideoCapture(str(source))
    if not video.isOpened():
        raise typer.BadParameter(f"{source}: not a readable video or image folder")
    fps = video.get(cv2.CAP_PROP_FPS) or 30.0
    while True:
        ok, image = video.read()
        if not ok:
            return
        yield cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes(), fps


async def stream_source(client: StreamClient, frames: Iterator[tuple[int, bytes | list[list[float]]]], fps: float,
                        show: bool) -> dict[str, float]:
    """Send frames at `fps` while printing answers; returns the statistics. `fps` 0 sends as fast as the
    service answers: at most `queue_size` frames in flight, so none is dropped."""
    sent: dict[int, float] = {}
    latencies: list[float] = []
    counts = {"tracks": 0, "dropped": 0, "error": 0}
    window = asyncio.Semaphore(client.started["queue_size"]) if fps <= 0 else None
    started = time.perf_counter()

    async def send() -> None:
        for i, (frame, payload) in enumerate(frames):
            if window is not None:
                await window.acquire()
            else:
                await asyncio.sleep(max(0.0, started + i / fps - time.perf_counter()))
            sent[frame] = time.perf_counter()
            timestamp = frame / (fps or 30.0)
            if isinstance(payload, bytes):
                await client.send_image(frame, timestamp, payload)
            else:
                await client.send_detections(frame, timestamp, payload)
        await client.end()

    sender = asyncio.create_task(send())
    last_report = time.perf_counter()
    async for message in client.messages():
        kind = message["type"]
        answered = message["frames"] if kind == "dropped" else [message.get("frame")]
        counts[kind] = counts.get(kind, 0) + len(answered)
        for frame in answered:
            at = sent.pop(frame, None)
            if at is None:
                continue
            if window is not None:
                window.release()
            if kind == "tracks":
                latencies.append((time.perf_counter() - at) * 1000)
                if show:
                    ids = " ".join(str(t["id"]) for t in message["tracks"])
                    typer.echo(f"frame {frame:6d}  {len(message['tracks']):3d} tracks  [{ids}]  "
                               f"{latencies[-1]:.1f} ms (model {message['processing_ms']:.1f})")
        if kind in ("dropped", "error"):
            typer.echo(json.dumps(message), err=True)
        now = time.perf_counter()
        if now - last_report > 1.0 and latencies:
            last_report = now
            typer.echo(f"-- {counts['tracks'] / (now - started):.1f} fps, latency p50 "
                       f"{np.percentile(latencies, 50):.1f} ms, dropped {counts['dropped']}", err=True)
    await sender
    elapsed = time.perf_counter() - started
    return {"frames": counts["tracks"], "dropped": counts["dropped"], "errors": counts["error"],
            "fps": counts["tracks"] / elapsed,
            "p50_ms": float(np.percentile(latencies, 50)) if latencies else float("nan"),
            "p99_ms": float(np.percentile(latencies, 99)) if latencies else float("nan")}


def register(app: typer.Typer) -> None:
    @app.command()
    def stream(source: Path = typer.Argument(..., help="A video, a folder of JPEG/PNG frames, or a DETS.csv "
                                                       "of your own detections (as for track-dets)."),
               url: str = typer.Option("ws://127.0.0.1:8000", help="The service, ws:// or wss://."),
               key: str = typer.Option(..., envvar="P3D_KEY", help="API key (or P3D_KEY)."),
               model_version: int = typer.Option(None, help="ModelVersion id detecting objects in the frames."),
               fx: float = typer.Option(None, help="Focal length in pixels (default: 1.2 x image width)."),
               cx: float = typer.Option(None, help="Principal point x (default: the image centre)."),
               cy: float = typer.Option(None, help="Principal point y (default: the image centre)."),
               config: str = typer.Option("default", help="Tracker preset (default, kitti, kitti-mono) or a JSON file."),
               set_: list[str] = typer.Option([], "--set", help="Tracker setting key=value (repeatable)."),
               fps: float = typer.Option(0.0, help="Send rate; 0: the video's rate, or as fast as the service "
                                                   "takes frames for folders and DETS.csv."),
               save: bool = typer.Option(False, help="Save the stream as a TrackRun."),
               classes: str = typer.Option("", help="Class names by index for the saved run, e.g. Car,Pedestrian "
                                                    "(default: the model's, or a DETS.csv's class column)."),
               resume: str = typer.Option(None, help="Resume token of an interrupted stream: continue it, with "
                                                     "the same track ids, from the frame after its last answer."),
               quiet: bool = typer.Option(False, help="Only print the live statistics.")) -> None:
        """Stream frames to the service, print every frame's tracks with live fps and latency."""
        import dataclasses

        import cv2

        from model.formats.errors import FormatError
        from server.cli.track import tracker_config

        options = dataclasses.asdict(tracker_config(config, None, set_))
        start: dict[str, Any] = {"options": options, "save": save, "name": source.name, "resume": resume,
                                 "classes": [c.strip() for c in classes.split(",") if c.strip()]}
        rate = fps
        if source.suffix.lower() in (".csv", ".txt"):
            if model_version is not None:
                raise typer.BadParameter("a DETS.csv brings its own detections: drop --model-version")
            try:
                start["columns"], named, frames = dets_frames(source)
                if named and start["classes"]:
                    raise typer.BadParameter("the DETS.csv's class column names its classes: drop --classes")
                start["classes"] = start["classes"] or named
            except FormatError as error:
                raise typer.BadParameter(str(error)) from None
        else:
            if model_version is None:
                raise typer.BadParameter("images need --model-version (or stream a DETS.csv)")
            images = _images(source)
            first = next(images)
            height, width = cv2.imdecode(np.frombuffer(first[0], np.uint8), cv2.IMREAD_COLOR).shape[:2]
            f = fx or 1.2 * width
            start |= {"model_version": model_version, "intrinsics": {
                "fx": f, "fy": f, "cx": width / 2 if cx is None else cx, "cy": height / 2 if cy is None else cy,
                "width": width, "height": height}}
            frames = ((i, data) for i, (data, _) in enumerate(itertools.chain([first], images)))
            rate = fps or first[1]  # a folder yields rate 0.0: as fast as the service takes frames

        async def go() -> dict[str, float]:
            client = await StreamClient.connect(url, key, start)
            typer.echo(f"stream {client.started['stream_id']}  resume token {client.started['resume_token']}",
                       err=True)
            todo = ((f, payload) for f, payload in frames if f >= client.started["next_frame"])
            try:
                return await stream_source(client, todo, rate, not quiet)
            finally:
                await client.close()

        try:
            stats = asyncio.run(go())
        except ConnectionRefusedError as error:
            raise typer.BadParameter(f"the service refused the stream: {error}") from None
        typer.echo(json.dumps(stats))

    @app.command("stream-worker")
    def stream_worker(streams: int = typer.Option(4, help="Streams this worker serves at once (threads)."),
                      loglevel: str = typer.Option("INFO", help="Celery log level.")) -> None:
        """Run a Celery worker serving live streams from the stream queue (put it where the GPUs are)."""
        from server.config import get_settings, stream_settings
        from worker.celery_app import get_celery
        from worker.stream import register_task

        if get_settings().embedded:
            raise typer.BadParameter("P3D_BROKER_URL is not set: `p3dtrack serve` serves streams itself then")
        app_ = get_celery()
        register_task(app_)
        app_.worker_main(["worker", f"--loglevel={loglevel}", f"--concurrency={streams}", "--pool=threads",
                          "-Q", stream_settings().queue, "--without-gossip", "--without-mingle"])
