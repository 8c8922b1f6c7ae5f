"""Jobs through the embedded runner: validation, progress stream, cancellation, failure, recovery."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from fastapi.testclient import TestClient

from server.config import Settings
from server.db.models import Job, TrackRun, utcnow
from server.db.session import session_scope
from server.storage import get_storage


def _clip(client: TestClient, headers: dict, video: Path) -> int:
    with open(video, "rb") as handle:
        response = client.post("/v1/clips", headers=headers, files={"file": (video.name, handle)})
    assert response.status_code == 201, response.text
    return response.json()["id"]


def test_probe_job_runs_and_stores_its_artefact(api_client: TestClient, auth_headers: dict, run_job: Callable,
                                                tiny_video: Callable, tmp_path: Path) -> None:
    clip_id = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=6, size=(64, 48)))
    job = run_job(api_client, auth_headers, "probe", {"clip_id": clip_id, "max_thumbnails": 3})
    assert job["state"] == "succeeded", job
    assert (job["progress"], job["attempts"], job["clip_id"]) == (1.0, 1, clip_id)
    result = job["result"]
    assert (result["num_frames"], result["width"], result["height"]) == (6, 64, 48)
    assert get_storage().get_bytes(result["thumbnail_key"])[:2] == b"\xff\xd8"
    listed = api_client.get("/v1/jobs", headers=auth_headers, params={"state": "succeeded", "kind": "probe"}).json()
    assert [j["id"] for j in listed] == [job["id"]]
    failed = api_client.get("/v1/jobs", headers=auth_headers, params={"state": "failed"})
    assert failed.json() == [] and failed.headers["x-total-count"] == "0"
    assert api_client.get("/v1/jobs", headers=auth_headers, params={"state": "done"}).status_code == 422


def test_params_are_validated(api_client: TestClient, auth_headers: dict) -> None:
    response = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": {"clip": 1}})
    assert response.status_code == 422 and response.json()["detail"][0]["field"] == "clip_id"
    response = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "teleport", "params": {}})
    assert response.status_code == 422 and "unknown job kind" in response.json()["detail"]["error"]
    response = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": {"clip_id": 999}})
    assert response.status_code == 404
    response = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "train", "params": {"clip_ids": [999]}})
    assert response.status_code == 404 and "Clip 999 not found" in response.text  # ids in lists are checked too
    kinds = {k["kind"] for k in api_client.get("/v1/jobs/kinds", headers=auth_headers).json()}
    assert "probe" in kinds


def test_one_job_per_clip(api_client: TestClient, auth_headers: dict, make_team: Callable, tiny_video: Callable,
                          wait_job: Callable, tmp_path: Path) -> None:
    clips = [_clip(api_client, auth_headers, tiny_video(tmp_path / f"v{i}.mp4", frames=3 + i)) for i in range(2)]
    response = api_client.post("/v1/jobs/batch", headers=auth_headers,
                               json={"kind": "probe", "params": {"max_thumbnails": 2}, "clip_ids": clips})
    assert response.status_code == 201, response.text
    jobs = [wait_job(api_client, auth_headers, j["id"]) for j in response.json()]
    assert [(j["clip_id"], j["state"], j["params"]["max_thumbnails"]) for j in jobs] == [
        (clips[0], "succeeded", 2), (clips[1], "succeeded", 2)]
    assert [j["result"]["num_frames"] for j in jobs] == [3, 4]

    other = {"Authorization": f"Bearer {make_team('other')}"}
    foreign = _clip(api_client, other, tiny_video(tmp_path / "f.mp4", frames=2))
    refused = {
        404: {"kind": "probe", "clip_ids": [clips[0], foreign]},
        422: {"kind": "probe", "clip_ids": [clips[0], clips[0]]},
    }
    for code, body in refused.items():
        assert api_client.post("/v1/jobs/batch", headers=auth_headers, json=body).status_code == code, body
    fields = [({"kind": "train", "clip_ids": clips}, "kind"),
              ({"kind": "probe", "params": {"clip_id": clips[0]}, "clip_ids": clips}, "params.clip_id"),
              ({"kind": "probe", "params": {"max_thumbnails": 0}, "clip_ids": clips}, "max_thumbnails")]
    for body, field in fields:
        detail = api_client.post("/v1/jobs/batch", headers=auth_headers, json=body).json()["detail"]
        assert (detail[0] if isinstance(detail, list) else detail)["field"] == field, detail
    assert len(api_client.get("/v1/jobs", headers=auth_headers).json()) == 2  # a refused batch submits none


def test_several_jobs_cancel_at_once(api_client: TestClient, auth_headers: dict, make_team: Callable,
                                     tiny_video: Callable, run_job: Callable, wait_job: Callable, tmp_path: Path) -> None:
    clip = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=4))
    done = run_job(api_client, auth_headers, "probe", {"clip_id": clip})
    slow = [api_client.post("/v1/jobs", headers=auth_headers, json={
        "kind": "probe", "params": {"clip_id": clip, "frame_delay_s": 2.0}}).json()["id"] for _ in range(2)]
    other = {"Authorization": f"Bearer {make_team('other')}"}
    refused = api_client.post("/v1/jobs/cancel", headers=other, json={"job_ids": slow})
    assert refused.status_code == 404
    assert {api_client.get(f"/v1/jobs/{i}", headers=auth_headers).json()["state"] for i in slow} <= {"queued", "running"}
    cancelled = api_client.post("/v1/jobs/cancel", headers=auth_headers, json={"job_ids": [done["id"], *slow]})
    assert [j["state"] for j in cancelled.json()] == ["succeeded", "cancelled", "cancelled"]  # a finished job stays
    assert [wait_job(api_client, auth_headers, i)["state"] for i in slow] == ["cancelled", "cancelled"]


def test_train_jobs_label_choice_is_checked_at_submission(api_client: TestClient, auth_headers: dict,
                                                          make_team: Callable, tiny_video: Callable,
                                                          run_job: Callable, tmp_path: Path) -> None:
    clip = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=2))
    response = api_client.post("/v1/jobs", headers=auth_headers,
                               json={"kind": "train", "params": {"clip_ids": [clip], "pseudolabel_job_ids": [None, None]}})
    assert response.status_code == 422 and "2 jobs for 1 clips" in response.text
    other = {"Authorization": f"Bearer {make_team('other')}"}
    foreign = run_job(api_client, other, "probe", {"clip_id": _clip(api_client, other, tiny_video(tmp_path / "f.mp4"))})
    response = api_client.post("/v1/jobs", headers=auth_headers,
                               json={"kind": "train", "params": {"clip_ids": [clip], "pseudolabel_job_ids": [foreign["id"]]}})
    assert response.status_code == 404 and f"Job {foreign['id']} not found" in response.text


def test_progress_stream_and_cancel(api_client: TestClient, auth_headers: dict, tiny_video: Callable,
                                    wait_job: Callable, tmp_path: Path) -> None:
    clip_id = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=6))
    params = {"clip_id": clip_id, "frame_delay_s": 0.05}
    job_id = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": params}).json()["id"]
    events = []
    with api_client.stream("GET", f"/v1/jobs/{job_id}/events", headers=auth_headers,
                           params={"interval_s": 0.05}) as stream:
        assert stream.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in stream.iter_lines():
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                events.append((name, json.loads(line[6:])))
    assert events[-1][0] == "done" and events[-1][1]["state"] == "succeeded"
    progress = [data["progress"] for name, data in events if name == "progress"]
    assert len(progress) >= 2 and progress == sorted(progress)

    slow = {"clip_id": clip_id, "frame_delay_s": 2.0}
    job_id = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": slow}).json()["id"]
    deadline = time.monotonic() + 30
    while api_client.get(f"/v1/jobs/{job_id}", headers=auth_headers).json()["state"] != "running":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert api_client.delete(f"/v1/jobs/{job_id}", headers=auth_headers).json()["state"] == "cancelled"
    job = wait_job(api_client, auth_headers, job_id)
    assert job["state"] == "cancelled" and job["result"] is None
    time.sleep(2.5)  # the body stops at its next progress report; it must not overwrite the cancellation
    assert api_client.get(f"/v1/jobs/{job_id}", headers=auth_headers).json()["state"] == "cancelled"
    assert get_storage().list(f"jobs/{job_id}/") == []


def test_what_a_running_job_uses_is_not_deleted_under_it(api_client: TestClient, auth_headers: dict,
                                                        tiny_video: Callable, wait_job: Callable, tmp_path: Path) -> None:
    """A clip a job reads (itself, or through a run it scores) and a run a job writes are refused with the
    job named; once it ends, they go."""
    clip_id = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=6))
    slow = {"clip_id": clip_id, "frame_delay_s": 5.0}  # 30 s: still running when cancelled on a loaded machine
    probe_id = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": slow}).json()["id"]
    with session_scope() as session:  # a run, and an evaluate job scoring it on another worker (its row)
        team_id = session.get(Job, probe_id).team_id
        scored = TrackRun(team_id=team_id, clip_id=clip_id)
        session.add(scored)
        session.flush()
        evaluate = Job(team_id=team_id, kind="evaluate", state="running", params={"run_ids": [scored.id]})
        session.add(evaluate)
        session.flush()
        run_id, evaluate_id = scored.id, evaluate.id
    for path, job_id in ((f"/v1/clips/{clip_id}", probe_id), (f"/v1/runs/{run_id}", evaluate_id)):
        refused = api_client.delete(path, headers=auth_headers)
        assert refused.status_code == 409, refused.text
        assert f"job {job_id} (" in refused.json()["detail"] and "cancel it" in refused.json()["detail"]
        assert api_client.get(path, headers=auth_headers).status_code == 200
    cancelled = api_client.delete(f"/v1/jobs/{probe_id}", headers=auth_headers)
    assert cancelled.status_code == 200 and cancelled.json()["state"] == "cancelled", cancelled.text
    assert wait_job(api_client, auth_headers, probe_id)["state"] == "cancelled"
    refused = api_client.delete(f"/v1/clips/{clip_id}", headers=auth_headers)  # the evaluate job reads it too
    assert refused.status_code == 409 and f"evaluate job {evaluate_id} (running)" in refused.json()["detail"]
    with session_scope() as session:
        session.get(Job, evaluate_id).state = "succeeded"
    for path in (f"/v1/runs/{run_id}", f"/v1/clips/{clip_id}"):
        assert api_client.delete(path, headers=auth_headers).status_code == 204
        assert api_client.get(path, headers=auth_headers).status_code == 404


def test_job_failure_is_reported(api_client: TestClient, auth_headers: dict, run_job: Callable,
                                 tiny_video: Callable, tmp_path: Path) -> None:
    clip_id = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4", frames=3))
    get_storage().put_bytes(f"clips/{clip_id}/frames/image_02/000001.png", b"not an image")
    job = run_job(api_client, auth_headers, "probe", {"clip_id": clip_id})
    assert job["state"] == "failed" and "frame 1" in job["error"]


def test_restart_reruns_orphaned_jobs_from_a_clean_state(embedded_env: Settings, make_team: Callable,
                                                         tiny_video: Callable, wait_job: Callable,
                                                         tmp_path: Path) -> None:
    """A process that died mid-job left it `running` with partial outputs; the next start reruns it."""
    from server.app import create_app

    with TestClient(create_app()) as client:
        headers = {"Authorization": f"Bearer {make_team('crash')}"}
        clip_id = _clip(client, headers, tiny_video(tmp_path / "v.mp4", frames=3))
        team_id = client.get("/v1/team", headers=headers).json()["id"]
    with session_scope() as session:
        orphan = Job(team_id=team_id, kind="probe", params={"clip_id": clip_id}, state="running", attempts=1,
                     clip_id=clip_id, heartbeat_at=utcnow())
        hopeless = Job(team_id=team_id, kind="probe", params={"clip_id": clip_id}, state="running", attempts=3)
        session.add_all([orphan, hopeless])
        session.flush()
        session.add(TrackRun(team_id=team_id, job_id=orphan.id, source="job"))
        orphan_id, hopeless_id = orphan.id, hopeless.id
    get_storage().put_bytes(f"jobs/{orphan_id}/stale.bin", b"half written")
    with TestClient(create_app()) as client:
        rerun = wait_job(client, headers, orphan_id)
        gave_up = wait_job(client, headers, hopeless_id)
    assert (rerun["state"], rerun["attempts"]) == ("succeeded", 2)
    assert get_storage().list(f"jobs/{orphan_id}/") == [f"jobs/{orphan_id}/thumbnails.jpg"]
    with session_scope() as session:
        assert session.query(TrackRun).filter_by(job_id=orphan_id).count() == 0
    assert gave_up["state"] == "failed" and "gave up after 3 attempts" in gave_up["error"]


def test_a_redelivered_job_is_left_to_its_live_worker(embedded_env: Settings, make_team: Callable) -> None:
    from datetime import timedelta

    from server.auth import team_for_key
    from worker.runner import LIVE, execute_job

    with session_scope() as session:
        team = team_for_key(session, make_team("live"))
        job = Job(team_id=team.id, kind="probe", params={"clip_id": 12345}, state="running", attempts=1,
                  heartbeat_at=utcnow())
        session.add(job)
        session.flush()
        job_id = job.id
    assert execute_job(job_id) == LIVE
    with session_scope() as session:
        job = session.get(Job, job_id)
        assert (job.state, job.attempts) == ("running", 1)
        job.heartbeat_at = utcnow() - timedelta(seconds=3 * embedded_env.job_heartbeat_s + 1)
    assert execute_job(job_id) == "failed"  # stale: rerun (and this clip does not exist)
    with session_scope() as session:
        job = session.get(Job, job_id)
        assert job.attempts == 2 and "clip 12345 not found" in job.error


def test_a_clip_lists_every_job_on_it(api_client: TestClient, auth_headers: dict, run_job: Callable,
                                      tiny_video: Callable, tmp_path: Path) -> None:
    """`?clip_id=` finds a train job among its clips and a render of one of the clip's runs, not only the jobs
    whose one clip it is; deleting the clip (once they have ended) unlinks them."""
    first, second = (_clip(api_client, auth_headers, tiny_video(tmp_path / f"{n}.mp4")) for n in "ab")
    probe = run_job(api_client, auth_headers, "probe", {"clip_id": first})
    train = run_job(api_client, auth_headers, "train", {"clip_ids": [first, second]})
    with session_scope() as session:
        run = TrackRun(team_id=session.get(Job, probe["id"]).team_id, clip_id=second, source="upload")
        session.add(run)
        session.flush()
        run_id = run.id
    render = run_job(api_client, auth_headers, "render", {"run_id": run_id})

    def listed(clip_id: int) -> list[int]:
        response = api_client.get(f"/v1/jobs?clip_id={clip_id}", headers=auth_headers)
        assert response.headers["x-total-count"] == str(len(response.json()))
        return [job["id"] for job in response.json()]

    assert (train["state"], render["state"]) == ("failed", "succeeded")  # no labels; a run without boxes draws frames
    assert listed(first) == [train["id"], probe["id"]]
    assert listed(second) == [render["id"], train["id"]]
    assert api_client.delete(f"/v1/clips/{second}", headers=auth_headers).status_code == 204
    assert listed(second) == [] and listed(first) == [train["id"], probe["id"]]
