"""Webhooks: every job end a team's webhook asks for reaches a real HTTP endpoint, signed; failures show."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from fastapi.testclient import TestClient

from server.webhooks import SIGNATURE_HEADER, sign


def _clip(client: TestClient, headers: dict, video: Path) -> int:
    with open(video, "rb") as handle:
        return client.post("/v1/clips", headers=headers, files={"file": (video.name, handle)}).json()["id"]


def test_webhooks_hear_the_job_ends_they_ask_for_signed(api_client: TestClient, auth_headers: dict, run_job: Callable,
                                                        tiny_video: Callable, tmp_path: Path,
                                                        webhook_receiver: Callable) -> None:
    with webhook_receiver() as rx:
        every = api_client.post("/v1/team/webhooks", headers=auth_headers, json={"url": f"{rx.url}/every"})
        failures = api_client.post("/v1/team/webhooks", headers=auth_headers,
                                   json={"url": f"{rx.url}/failures", "events": ["job.failed"]})
        assert every.status_code == failures.status_code == 201, every.text
        assert every.json()["events"] == ["job.succeeded", "job.failed", "job.cancelled"]
        secrets = {"/every": every.json()["secret"], "/failures": failures.json()["secret"]}
        listed = api_client.get("/v1/team/webhooks", headers=auth_headers).json()
        assert [h["id"] for h in listed] == [failures.json()["id"], every.json()["id"]] and "secret" not in listed[0]

        clip = _clip(api_client, auth_headers, tiny_video(tmp_path / "v.mp4"))
        probed = run_job(api_client, auth_headers, "probe", {"clip_id": clip})
        failed = run_job(api_client, auth_headers, "train", {"clip_ids": [clip]})  # the clip has no labels
        slow = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "probe", "params": {
            "clip_id": clip, "frame_delay_s": 2.0}}).json()
        assert api_client.delete(f"/v1/jobs/{slow['id']}", headers=auth_headers).json()["state"] == "cancelled"

        got = rx.wait(4)
        heard = sorted((path, json.loads(body)["event"], json.loads(body)["job"]["id"]) for path, _, body in got)
        assert heard == sorted([("/every", "job.succeeded", probed["id"]), ("/every", "job.failed", failed["id"]),
                                ("/every", "job.cancelled", slow["id"]), ("/failures", "job.failed", failed["id"])])
        for path, headers, body in got:
            assert headers[SIGNATURE_HEADER] == sign(secrets[path], body) and headers["X-P3DTrack-Event"] in body.decode()
        sent = next(json.loads(body)["job"] for path, _, body in got if path == "/every" and b"job.failed" in body)
        assert sent == api_client.get(f"/v1/jobs/{failed['id']}", headers=auth_headers).json()  # the job as the API gives it
        time.sleep(0.2)  # the last outcome is written after the endpoint answered
        hook = next(h for h in api_client.get("/v1/team/webhooks", headers=auth_headers).json() if h["id"] == every.json()["id"])
        assert (hook["last_status"], hook["last_error"]) == (200, None) and hook["last_event"].startswith("job.")

        rx.status = 500  # the test route sends a ping once and says what came back
        tested = api_client.post(f"/v1/team/webhooks/{every.json()['id']}/test", headers=auth_headers).json()
        assert (tested["last_event"], tested["last_status"]) == ("ping", 500) and tested["last_error"].startswith("HTTP 500")
        assert json.loads(rx.got[-1][2])["webhook"]["id"] == every.json()["id"]
    gone = api_client.post(f"/v1/team/webhooks/{every.json()['id']}/test", headers=auth_headers).json()
    assert gone["last_status"] is None and "Connect" in gone["last_error"]  # nothing listens there now


def test_a_bad_webhook_is_refused_naming_the_field(api_client: TestClient, auth_headers: dict,
                                                   make_team: Callable[[str], str]) -> None:
    other_team_headers = {"Authorization": f"Bearer {make_team('other')}"}
    for body, field_name in (({"url": "ftp://example.org/hook"}, "url"), ({"url": "not a url"}, "url"),
                             ({"url": "https://example.org/hook", "events": ["job.started"]}, "events"),
                             ({"url": "https://example.org/hook", "events": []}, "events")):
        refused = api_client.post("/v1/team/webhooks", headers=auth_headers, json=body)
        assert refused.status_code == 422 and refused.json()["detail"][0]["loc"][1] == field_name, refused.text
    made = api_client.post("/v1/team/webhooks", headers=auth_headers, json={"url": "https://example.org/hook"}).json()
    assert api_client.delete(f"/v1/team/webhooks/{made['id']}", headers=other_team_headers).status_code == 404
    assert api_client.post(f"/v1/team/webhooks/{made['id']}/test", headers=other_team_headers).status_code == 404
    assert api_client.delete(f"/v1/team/webhooks/{made['id']}", headers=auth_headers).status_code == 204
    assert api_client.get("/v1/team/webhooks", headers=auth_headers).json() == []
