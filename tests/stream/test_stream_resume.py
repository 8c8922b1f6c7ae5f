"""Resume after a disconnect, failover after a worker dies, saved runs, the concurrency limit."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time

import httpx2
import pytest
from sqlalchemy import func, select

from server.db.models import TrackBox, TrackRun
from server.db.session import session_scope
from tests.stream.helpers import answers, connect, frames_answered, ids, rows


def test_resume_after_disconnect_keeps_ids_and_the_saved_run(service, run) -> None:
    async def main() -> tuple:
        first = await connect(service.url, service.key, save=True)
        token = first.started["resume_token"]
        before = await frames_answered(first, range(5), 2)
        await first.close()
        for _ in range(100):  # the server notices the disconnect and detaches
            if not service.redis.exists(f"{service.prefix}stream:{first.started['stream_id']}:attached"):
                break
            await asyncio.sleep(0.05)
        refused = None
        try:
            await connect(service.url, service.other_key, resume=token)
        except ConnectionRefusedError as error:
            refused = str(error)
        second = await connect(service.url, service.key, resume=token)
        late = None
        try:
            await connect(service.url, service.key, resume=token)
        except ConnectionRefusedError as error:
            late = str(error)
        await second.send_detections(3, 0.0, rows(3, 2))  # before next_frame: refused, stream goes on
        after = await frames_answered(second, range(5, 10), 3)
        await second.end()
        ended = (await answers(second))[-1]
        return first.started, second.started, before, after, refused, late, ended

    started, resumed, before, after, refused, late, ended = run(main())
    assert refused is not None and refused.startswith("unknown_resume_token")
    assert late is not None and late.startswith("stream_busy")
    assert resumed["resumed"] and resumed["stream_id"] == started["stream_id"] and resumed["next_frame"] == 5
    assert ids(before) == [[1, 2]] * 5
    # the old tracks keep their ids; the new object gets the next one once confirmed (min_hits = 3)
    assert ids(after) == [[1, 2]] * 2 + [[1, 2, 3]] * 3
    assert any(m["type"] == "error" and m["code"] == "frame_backwards" for m in after)
    assert ended == {"type": "ended", "frames": 10, "dropped": 0, "run_id": started["run_id"]}
    with session_scope() as session:
        run_row = session.get(TrackRun, started["run_id"])
        assert run_row.source == "stream" and run_row.team_id == service.team_id
        per_frame = dict(session.execute(select(TrackBox.frame, func.count()).where(
            TrackBox.run_id == run_row.id).group_by(TrackBox.frame)).all())
    assert per_frame == {**{f: 2 for f in range(7)}, **{f: 3 for f in range(7, 10)}}, "each frame saved once"
    http = service.url.replace("ws://", "http://")
    headers = {"Authorization": f"Bearer {service.key}"}
    boxes = httpx2.get(f"{http}/v1/runs/{run_row.id}/tracks", headers=headers).json()
    assert {b["track_id"] for b in boxes} == {1, 2, 3} and boxes[0]["cz"] == pytest.approx(10.0, abs=0.5)
    exported = httpx2.get(f"{http}/v1/runs/{run_row.id}/export", params={"format": "mot"}, headers=headers)
    assert exported.status_code == 200 and len(exported.text.splitlines()) == 2 * 7 + 3 * 3
    other = httpx2.get(f"{http}/v1/runs/{run_row.id}/tracks", headers={"Authorization": f"Bearer {service.other_key}"})
    assert other.status_code == 404



def test_revoking_an_open_streams_key_ends_it_and_another_key_resumes_it(service, run, monkeypatch) -> None:
    from server.auth import issue_key
    from server.config import stream_settings
    from server.db.models import Team

    monkeypatch.setenv("P3D_STREAM_KEY_CHECK_S", "0.2")
    stream_settings.cache_clear()
    with session_scope() as session:
        row, leaked = issue_key(session, session.get(Team, service.team_id), "leaked")
        key_id = row.id
    http = service.url.replace("ws://", "http://")

    async def main() -> tuple:
        client = await connect(service.url, leaked)
        before = await frames_answered(client, range(3), 2)
        revoked = await asyncio.to_thread(httpx2.delete, f"{http}/v1/team/keys/{key_id}",
                                          headers={"Authorization": f"Bearer {service.key}"})
        after = await answers(client)  # until the server closes the socket
        resumed = await connect(service.url, service.key, resume=client.started["resume_token"])
        more = await frames_answered(resumed, range(3, 5), 2)
        await resumed.end()
        return revoked.status_code, before, after, resumed.started, more

    revoked, before, after, resumed, more = run(main())
    assert revoked == 200 and ids(before) == [[1, 2]] * 3
    assert after == [{"type": "error", "code": "unauthorized", "reason": "the stream's API key was revoked",
                      "frame": None, "fatal": True}]
    assert resumed["resumed"] and resumed["next_frame"] == 3 and ids(more) == [[1, 2]] * 2


def test_a_saved_streams_run_deleted_mid_stream_goes_and_the_stream_goes_on(service, run) -> None:
    http = service.url.replace("ws://", "http://")
    headers = {"Authorization": f"Bearer {service.key}"}

    async def main() -> tuple:
        client = await connect(service.url, service.key, save=True)
        run_id = client.started["run_id"]
        before = await frames_answered(client, range(5), 2)
        deleted = await asyncio.to_thread(httpx2.delete, f"{http}/v1/runs/{run_id}", headers=headers)
        after = await frames_answered(client, range(5, 10), 2)
        await client.end()
        return run_id, deleted.status_code, before, after, (await answers(client))[-1]

    run_id, deleted, before, after, ended = run(main())
    assert deleted == 204
    assert ids(before) == [[1, 2]] * 5 and ids(after) == [[1, 2]] * 5
    assert ended == {"type": "ended", "frames": 10, "dropped": 0, "run_id": run_id}
    assert httpx2.get(f"{http}/v1/runs/{run_id}", headers=headers).status_code == 404
    with session_scope() as session:
        assert session.scalar(select(func.count()).where(TrackBox.run_id == run_id)) == 0

def test_a_stream_whose_worker_dies_is_resumed_elsewhere(service, run, monkeypatch) -> None:
    """The first worker is a separate process, killed mid-stream; the API process re-dispatches."""
    import server.api.routes.streams as routes
    from worker.stream import dispatch

    workers: list[subprocess.Popen] = []

    def first_in_a_process(sid: str, generation: int) -> None:
        if workers:
            return dispatch(sid, generation)
        code = f"from worker.stream import run_stream; run_stream({sid!r}, {generation})"
        workers.append(subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ)))

    monkeypatch.setattr(routes, "dispatch", first_in_a_process)

    async def main() -> tuple[list[dict], list[dict], dict]:
        client = await connect(service.url, service.key)
        before = await frames_answered(client, range(4), 2)
        workers[0].send_signal(signal.SIGKILL)
        workers[0].wait()
        after = await frames_answered(client, range(4, 8), 2)
        await client.end()
        return before, after, (await answers(client))[-1]

    before, after, ended = run(main())
    assert ids(before) == [[1, 2]] * 4
    assert ids(after) == [[1, 2]] * 4, "the new worker continues from the snapshot"
    assert ended["frames"] == 8


def test_the_concurrency_limit_refuses_new_streams_clearly(service, run) -> None:
    async def main() -> str:
        clients = [await connect(service.url, service.key) for _ in range(4)]  # the fixture's limit
        try:
            await connect(service.url, service.key)
        except ConnectionRefusedError as error:
            refused = str(error)
        await clients[0].end()
        await answers(clients[0])
        deadline = time.monotonic() + 5
        while True:  # a slot is free again once the first stream has ended
            try:
                extra = await connect(service.url, service.key)
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline
                await asyncio.sleep(0.05)
        for client in [*clients[1:], extra]:
            await client.close()
        return refused

    refused = run(main())
    assert refused.startswith("too_many_streams") and "limit of 4 concurrent streams" in refused
