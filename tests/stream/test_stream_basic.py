"""Ordering, isolation, bad frames and access control over a real server, Redis and PostgreSQL."""

from __future__ import annotations

import asyncio
import contextlib
import json

import httpx2
import pytest
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import ConnectionClosed

from server.api.schemas_streams import encode_frame
from tests.stream.helpers import INTRINSICS, answers, connect, frames_answered, rows


def test_concurrent_streams_are_ordered_and_isolated(service, run) -> None:
    async def one(objects: int) -> list[dict]:
        client = await connect(service.url, service.key, queue_size=64)
        for f in range(12):
            await client.send_detections(f, f / 10, rows(f, objects))
        await client.end()
        return await answers(client)

    async def main() -> list[list[dict]]:
        return await asyncio.gather(*(one(n) for n in (1, 2, 3, 4)))

    for objects, messages in zip((1, 2, 3, 4), run(main())):
        tracks = [m for m in messages if m["type"] == "tracks"]
        assert [m["frame"] for m in tracks] == list(range(12)), "one answer per frame, in order"
        assert messages[-1] == {"type": "ended", "frames": 12, "dropped": 0, "run_id": None}
        # each stream has its own tracker: ids 1..objects, stable over the frames, in x order
        for m in tracks:
            assert [t["id"] for t in sorted(m["tracks"], key=lambda t: t["box"][0])] == list(range(1, objects + 1))
            assert m["processing_ms"] >= 0 and m["queue_ms"] >= 0
        assert tracks[-1]["tracks"][0]["center_cam"][2] == pytest.approx(10.0, abs=0.5)


def test_bad_frames_in_the_middle_leave_the_stream_working(service, run) -> None:
    async def main() -> list[dict]:
        client = await connect(service.url, service.key, queue_size=64)
        for f in range(3):
            await client.send_detections(f, 0.0, rows(f, 2))
        await client.ws.send(b"JUNK")  # too short for a header
        await client.ws.send(encode_frame(3, 0.0, b"not an image"))  # images to a bring-your-own stream
        await client.send_detections(2, 0.0, rows(2, 2))  # frame index going backwards
        await client.ws.send(json.dumps({"type": "frame", "frame": 4, "detections": [[1, 2, 3]]}))
        await client.ws.send(json.dumps({"type": "frame", "frame": 5, "detections": [[9, 9, 1, 1, 0.9, 0, 0, 5]]}))
        await client.ws.send("{nope")
        for f in range(6, 9):
            await client.send_detections(f, 0.0, rows(f, 2))
        await client.end()
        return await answers(client)

    messages = run(main())
    errors = {(e["code"], e["frame"]): e for m in messages if (e := m)["type"] == "error"}
    assert sorted(errors, key=str) == sorted([("bad_header", None), ("bad_message", 3), ("frame_backwards", 2),
                                              ("bad_detections", 4), ("bad_detections", 5), ("bad_message", None)],
                                             key=str)
    assert not any(e["fatal"] for e in errors.values())
    assert "frame 4:1: field 'y2': 3 columns" in errors["bad_detections", 4]["reason"]
    assert "frame 5:1: field 'x2': x2 is left of x1" in errors["bad_detections", 5]["reason"]
    tracks = [m for m in messages if m["type"] == "tracks"]
    assert [m["frame"] for m in tracks] == [0, 1, 2, 6, 7, 8]
    assert all(sorted(t["id"] for t in m["tracks"]) == [1, 2] for m in tracks), "ids survive the bad frames"
    assert messages[-1]["type"] == "ended" and messages[-1]["frames"] == 6


def _refusal(url: str, headers: dict | None, first: list[str | bytes]) -> dict:
    async def main() -> dict:
        async with ws_connect(url + "/v1/streams", additional_headers=headers) as ws:
            with contextlib.suppress(ConnectionClosed):  # the server may refuse before reading them all
                for message in first:
                    await ws.send(message)
            return json.loads(await ws.recv())

    return asyncio.run(main())


def test_a_refusal_before_the_client_speaks_arrives_as_message_and_close_reason(service) -> None:
    """A client still sending its opening messages when the server refuses (a bad key in the header) sees the
    connection closed: the close frame carries the same reason (policy violation, 1008)."""
    async def main() -> tuple[dict, ConnectionClosed]:
        async with ws_connect(service.url + "/v1/streams", additional_headers={"Authorization": "Bearer p3d_x"}) as ws:
            await asyncio.sleep(0.5)  # the server refuses and closes meanwhile
            message = json.loads(await ws.recv())
            with pytest.raises(ConnectionClosed) as closed:
                await ws.recv()
            return message, closed.value

    message, closed = asyncio.run(main())
    assert message["code"] == "unauthorized" and message["fatal"]
    assert closed.rcvd.code == 1008 and closed.rcvd.reason == "unauthorized: unknown or revoked API key"


def test_unauthenticated_or_bad_keys_are_refused(service) -> None:
    start = json.dumps({"type": "start", "intrinsics": INTRINSICS})
    assert _refusal(service.url, None, [start])["code"] == "unauthorized"
    assert _refusal(service.url, {"Authorization": "Bearer p3d_x_y"}, [start])["code"] == "unauthorized"
    refused = _refusal(service.url, None, [json.dumps({"type": "auth", "key": service.key + "x"}), start])
    assert refused == {"type": "error", "code": "unauthorized", "reason": "unknown or revoked API key",
                       "frame": None, "fatal": True}
    viewer = httpx2.post(service.url + "/v1/team/keys", headers={"Authorization": f"Bearer {service.key}"},
                         json={"label": "browse", "read_only": True}, timeout=30).json()
    read_only = _refusal(service.url, {"Authorization": f"Bearer {viewer['key']}"}, [start])
    assert read_only["code"] == "unauthorized" and "is read-only: streaming takes a full key" in read_only["reason"]
    bad_start = _refusal(service.url, {"Authorization": f"Bearer {service.key}"},
                         [json.dumps({"type": "start", "options": {"alpha_typo": 1}})])
    assert bad_start["code"] == "bad_start" and "alpha_typo" in bad_start["reason"]
    no_preset = _refusal(service.url, {"Authorization": f"Bearer {service.key}"},
                         [json.dumps({"type": "start", "preset": "kitti-stereo"})])
    assert no_preset["code"] == "bad_start" and "field 'preset'" in no_preset["reason"]
    assert "'kitti-mono'" in no_preset["reason"]  # the presets it knows are named
    binary_start = _refusal(service.url, {"Authorization": f"Bearer {service.key}"}, [b"P3DF"])
    assert binary_start["code"] == "bad_start" and "JSON text message" in binary_start["reason"]
    unknown_model = _refusal(service.url, {"Authorization": f"Bearer {service.key}"},
                             [json.dumps({"type": "start", "model_version": 999999})])
    assert unknown_model["code"] == "unknown_model"


def test_browser_style_auth_message_works(service, run) -> None:
    async def main() -> list[dict]:
        client = await connect(service.url, service.key, header_auth=False)
        await client.send_detections(0, 0.0, rows(0, 1))
        await client.end()
        return await answers(client)

    assert [m["type"] for m in run(main())] == ["tracks", "ended"]


def test_without_redis_the_stream_is_refused_with_the_reason(service, monkeypatch) -> None:
    from server.config import stream_settings

    monkeypatch.setenv("P3D_STREAM_REDIS_URL", "redis://127.0.0.1:1/0")  # nothing listens on port 1
    stream_settings.cache_clear()
    refused = _refusal(service.url, {"Authorization": f"Bearer {service.key}"},
                       [json.dumps({"type": "start", "intrinsics": INTRINSICS})])
    stream_settings.cache_clear()
    assert refused["code"] == "worker_unavailable" and "need Redis" in refused["reason"] and refused["fatal"]


def test_the_embedded_shape_streams_without_a_redis_server(service, monkeypatch, run) -> None:
    """No P3D_STREAM_REDIS_URL and no broker: the same transport on an in-process Redis."""
    from server.config import stream_settings

    monkeypatch.setenv("P3D_STREAM_REDIS_URL", "")
    stream_settings.cache_clear()

    async def main() -> tuple[list[dict], list[dict]]:
        client = await connect(service.url, service.key)
        await frames_answered(client, range(3), 2)
        await client.close()
        await asyncio.sleep(0.3)
        resumed = await connect(service.url, service.key, resume=client.started["resume_token"])
        for f in range(3, 5):
            await resumed.send_detections(f, 0.0, rows(f, 2))
        await resumed.end()
        return await answers(resumed), [resumed.started]

    try:
        messages, (started,) = run(main())
    finally:
        stream_settings.cache_clear()
    assert started["resumed"] and started["next_frame"] == 3
    tracks = [m for m in messages if m["type"] == "tracks"]
    assert [m["frame"] for m in tracks] == [3, 4] and all(len(m["tracks"]) == 2 for m in tracks)
    assert sorted(t["id"] for t in tracks[-1]["tracks"]) == [1, 2]
    assert not service.redis.keys(f"{service.prefix}*"), "nothing went to the real Redis"
