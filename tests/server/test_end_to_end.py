"""End to end in both shapes (embedded; PostgreSQL + Redis + a Celery worker process), worker loss, auth."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.config import Settings

CLI = [sys.executable, "-c", "from server.cli import main; main()"]


def _env(settings: Settings, **extra: str) -> dict[str, str]:
    """This test's P3D_* settings (set by `configure`) for a child process."""
    assert os.environ["P3D_DATABASE_URL"] == settings.database_url
    return {**os.environ, **extra}


class Worker:
    """A `p3dtrack worker` process in its own process group (so a kill takes the whole worker)."""

    def __init__(self, settings: Settings, log: Path, **extra: str):
        self.log = log
        self.process = subprocess.Popen([*CLI, "worker", "--pool", "solo", "--loglevel", "INFO"],
                                        env=_env(settings, **extra), stdout=log.open("ab"),
                                        stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 90
        while b"ready." not in log.read_bytes():
            assert self.process.poll() is None, log.read_text()
            assert time.monotonic() < deadline, f"worker did not start:\n{log.read_text()}"
            time.sleep(0.2)

    def kill(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(30)

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def production_env(pg_url: str, redis_url: str, celery_queue: str, tmp_path: Path,
                   configure: Callable[..., Settings]) -> Settings:
    return configure(database_url=pg_url, broker_url=redis_url, celery_queue=celery_queue,
                     data_dir=tmp_path / "data", celery_visibility_timeout_s=4, job_heartbeat_s=1)


@pytest.fixture
def production_client(production_env: Settings) -> Iterator[TestClient]:
    from server.app import create_app

    with TestClient(create_app()) as client:
        yield client


def _team_via_cli(settings: Settings, name: str) -> dict[str, str]:
    done = subprocess.run([*CLI, "team", "create", name], env=_env(settings), capture_output=True, text=True,
                          timeout=120, check=True)
    return {"Authorization": f"Bearer {done.stdout.strip()}"}


def _upload(client: TestClient, headers: dict, path: Path) -> dict:
    with open(path, "rb") as handle:
        response = client.post("/v1/clips", headers=headers, files={"file": (path.name, handle)})
    assert response.status_code == 201, response.text
    return response.json()


def _upload_watch_and_read(client: TestClient, headers: dict, tiny_video: Callable, tiny_kitti: Callable,
                           zip_dir: Callable, wait_job: Callable, tmp_path: Path) -> None:
    """Upload a generated video and a KITTI sequence, probe both (one job per clip, in one request), watch
    the first job's progress stream."""
    video = _upload(client, headers, tiny_video(tmp_path / "v.mp4", frames=5))
    sequence = _upload(client, headers, zip_dir(tiny_kitti(tmp_path / "k", frames=4), tmp_path / "k.zip"))
    assert sequence["num_annotations"] == 4 and sequence["has_poses"]
    jobs = client.post("/v1/jobs/batch", headers=headers, json={
        "kind": "probe", "params": {"frame_delay_s": 0.25}, "clip_ids": [video["id"], sequence["id"]]}).json()
    with client.stream("GET", f"/v1/jobs/{jobs[0]['id']}/events", headers=headers,
                       params={"interval_s": 0.05}) as stream:
        events = [json.loads(line[6:]) for line in stream.iter_lines() if line.startswith("data: ")]
    assert events[-1]["state"] == "succeeded"
    assert any(0 < e["progress"] < 1 and e["state"] == "running" for e in events)
    results = [wait_job(client, headers, job["id"], timeout=60) for job in jobs]
    assert [r["state"] for r in results] == ["succeeded", "succeeded"], results
    assert results[0]["result"]["num_frames"] == 5
    # the stage log: one entry per stage, not per frame, each with when it began
    stages = results[0]["stages"]
    assert [s["stage"] for s in stages] == ["starting", "reading frame 5/5"], stages  # the stage's last text
    assert stages[0]["at"] <= stages[1]["at"] <= results[0]["finished_at"] and stages[1]["progress"] == 0.2
    assert (results[1]["result"]["num_frames"], results[1]["result"]["num_annotations"]) == (4, 4)


def test_end_to_end_embedded(api_client: TestClient, auth_headers: dict, tiny_video: Callable, tiny_kitti: Callable,
                             zip_dir: Callable, wait_job: Callable, tmp_path: Path) -> None:
    _upload_watch_and_read(api_client, auth_headers, tiny_video, tiny_kitti, zip_dir, wait_job, tmp_path)


def test_end_to_end_on_postgres_redis_and_a_celery_worker(production_env: Settings, production_client: TestClient,
                                                          tiny_video: Callable, tiny_kitti: Callable,
                                                          zip_dir: Callable, wait_job: Callable,
                                                          tmp_path: Path) -> None:
    headers = _team_via_cli(production_env, f"e2e-{tmp_path.name}")
    worker = Worker(production_env, tmp_path / "worker.log")
    try:
        _upload_watch_and_read(production_client, headers, tiny_video, tiny_kitti, zip_dir, wait_job, tmp_path)
    finally:
        worker.stop()


def test_job_survives_a_killed_worker(production_env: Settings, production_client: TestClient,
                                      tiny_video: Callable, wait_job: Callable, tmp_path: Path) -> None:
    headers = _team_via_cli(production_env, f"kill-{tmp_path.name}")
    clip = _upload(production_client, headers, tiny_video(tmp_path / "v.mp4", frames=4))
    first = Worker(production_env, tmp_path / "first.log")
    job_id = production_client.post("/v1/jobs", headers=headers, json={
        "kind": "probe", "params": {"clip_id": clip["id"], "frame_delay_s": 1.0}}).json()["id"]
    deadline = time.monotonic() + 60
    while production_client.get(f"/v1/jobs/{job_id}", headers=headers).json()["progress"] <= 0:
        assert time.monotonic() < deadline, first.log.read_text()
        time.sleep(0.1)
    first.kill()
    assert production_client.get(f"/v1/jobs/{job_id}", headers=headers).json()["state"] == "running"
    second = Worker(production_env, tmp_path / "second.log")
    try:
        job = wait_job(production_client, headers, job_id, timeout=90)
    finally:
        second.stop()
    assert (job["state"], job["attempts"]) == ("succeeded", 2), job
    assert [s["stage"] for s in job["stages"]] == ["starting", "reading frame 4/4"]  # the last attempt's


def test_teams_see_only_their_own_rows(postgres_env: Settings, make_team: Callable, tiny_video: Callable,
                                       run_job: Callable, tmp_path: Path) -> None:
    from server.app import create_app

    with TestClient(create_app()) as client:
        alice = {"Authorization": f"Bearer {make_team('alice')}"}
        bob = {"Authorization": f"Bearer {make_team('bob')}"}
        clip = _upload(client, alice, tiny_video(tmp_path / "v.mp4", frames=3))
        job = run_job(client, alice, "probe", {"clip_id": clip["id"]})
        assert job["state"] == "succeeded"
        cid, jid = clip["id"], job["id"]
        for method, url in [("GET", f"/v1/clips/{cid}"), ("GET", f"/v1/clips/{cid}/frames/0"),
                            ("GET", f"/v1/clips/{cid}/annotations"), ("GET", f"/v1/clips/{cid}/export"),
                            ("DELETE", f"/v1/clips/{cid}"), ("GET", f"/v1/jobs/{jid}"),
                            ("GET", f"/v1/jobs/{jid}/events"), ("DELETE", f"/v1/jobs/{jid}")]:
            assert client.request(method, url, headers=bob).status_code == 404, url
        assert client.get("/v1/clips", headers=bob).json() == []
        assert client.get("/v1/jobs", headers=bob).json() == []
        stolen = client.post("/v1/jobs", headers=bob, json={"kind": "probe", "params": {"clip_id": cid}})
        assert stolen.status_code == 404
        for headers in ({}, {"Authorization": "Bearer p3d_nope_nope"}, {"Authorization": "Basic abc"}):
            assert client.get("/v1/clips", headers=headers).status_code == 401
        assert client.get("/health").status_code == 200 and client.get("/docs").status_code == 200
        assert client.get(f"/v1/clips/{cid}", headers=alice).status_code == 200


def test_unreachable_broker_fails_the_job_visibly(pg_url: str, configure: Callable[..., Settings], make_team: Callable,
                                                  tiny_video: Callable, tmp_path: Path) -> None:
    from server.app import create_app

    configure(database_url=pg_url, broker_url="redis://127.0.0.1:1/0", data_dir=tmp_path / "data")
    with TestClient(create_app()) as client:
        headers = {"Authorization": f"Bearer {make_team('nobroker')}"}
        clip = _upload(client, headers, tiny_video(tmp_path / "v.mp4", frames=2))
        response = client.post("/v1/jobs", headers=headers, json={"kind": "probe", "params": {"clip_id": clip["id"]}})
        assert response.status_code == 503
        job = client.get(f"/v1/jobs/{response.json()['detail']['job_id']}", headers=headers).json()
        assert job["state"] == "failed" and "could not queue" in job["error"]
        second = _upload(client, headers, tiny_video(tmp_path / "w.mp4", frames=2))
        response = client.post("/v1/jobs/batch", headers=headers, json={"kind": "probe", "clip_ids": [clip["id"], second["id"]]})
        assert response.status_code == 503
        failed = [client.get(f"/v1/jobs/{i}", headers=headers).json() for i in response.json()["detail"]["failed_job_ids"]]
        assert [(j["clip_id"], j["state"]) for j in failed] == [(clip["id"], "failed"), (second["id"], "failed")]
