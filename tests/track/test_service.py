"""The `track` and `evaluate` jobs and the runs API, through the real app, runner, SQLite and storage."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from fastapi.testclient import TestClient


@pytest.fixture(params=["sqlite", "postgres"])
def client(request: pytest.FixtureRequest) -> Iterator[TestClient]:
    """The app on the embedded default (SQLite) and on the production database (PostgreSQL)."""
    from server.app import create_app

    request.getfixturevalue("embedded_env" if request.param == "sqlite" else "postgres_env")
    with TestClient(create_app()) as test_client:
        yield test_client


def _upload_kitti(client: TestClient, headers: dict, root: Path, zip_dir) -> dict:
    archive = zip_dir(root, root.parent / "clip.zip")
    with open(archive, "rb") as handle:
        response = client.post("/v1/clips", headers=headers, files={"file": (archive.name, handle)})
    assert response.status_code == 201, response.text
    return response.json()


def _team_id(client: TestClient, headers: dict) -> int:
    return client.get("/v1/team", headers=headers).json()["id"]


def _perfect_run(team_id: int, clip_id: int, labels) -> int:
    """A TrackRun whose boxes are the ground truth itself, with 3D centres 1% too far; frame 3's boxes are
    marked as filled in a gap."""
    from server.db.models import TrackBox, TrackRun
    from server.db.session import session_scope

    with session_scope() as session:
        run = TrackRun(team_id=team_id, clip_id=clip_id, source="upload", config={})
        session.add(run)
        session.flush()
        for o in labels:
            x, y, z = o.center_3d
            session.add(TrackBox(run_id=run.id, frame=o.frame, track_id=o.track_id + 7, cls="Car", score=0.9,
                                 x1=o.bbox[0], y1=o.bbox[1], x2=o.bbox[2], y2=o.bbox[3], cx=x, cy=y, cz=1.01 * z,
                                 interpolated=o.frame == 3))
        return run.id


def test_runs_api_exports_and_evaluate_job(client: TestClient, make_team, run_job, tiny_kitti, zip_dir,
                                           tmp_path: Path) -> None:
    from model.formats.kitti import read_labels

    api_client, auth_headers = client, {"Authorization": f"Bearer {make_team('runs')}"}

    root = tiny_kitti(tmp_path / "kitti", frames=6)
    labels = read_labels(root / "training" / "label_02" / "0000.txt")
    clip = _upload_kitti(api_client, auth_headers, root, zip_dir)
    run_id = _perfect_run(_team_id(api_client, auth_headers), clip["id"], labels)

    runs = api_client.get("/v1/runs", headers=auth_headers).json()
    assert [r["id"] for r in runs] == [run_id]
    boxes = api_client.get(f"/v1/runs/{run_id}/tracks?frame_from=2&frame_to=3", headers=auth_headers).json()
    assert [b["frame"] for b in boxes] == [2, 3] and boxes[0]["track_id"] == 8
    assert [b["interpolated"] for b in boxes] == [False, True]
    assert api_client.get(f"/v1/runs/{run_id}/tracks?frame_from=3&frame_to=2", headers=auth_headers).status_code == 422

    mot = api_client.get(f"/v1/runs/{run_id}/export?format=mot", headers=auth_headers).text.splitlines()
    assert len(mot) == 6 and mot[0].startswith("1,8,10.00,20.00,20.00,20.00,")
    kitti_lines = api_client.get(f"/v1/runs/{run_id}/export?format=kitti", headers=auth_headers).text.splitlines()
    assert kitti_lines[0].split()[:3] == ["0", "8", "Car"] and len(kitti_lines[0].split()) == 18
    exported = json.loads(api_client.get(f"/v1/runs/{run_id}/export?format=json", headers=auth_headers).text)
    assert exported[0]["center_cam"][2] == labels[0].center_3d[2] * 1.01
    assert [b["frame"] for b in exported if b["interpolated"]] == [3]

    second = _perfect_run(_team_id(api_client, auth_headers), clip["id"], labels[:2])
    bundle = api_client.get("/v1/runs/export", headers=auth_headers, params={"run_id": [run_id, second], "format": "mot"})
    assert bundle.status_code == 200 and bundle.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(bundle.content)) as archive:
        manifest = json.loads(archive.read("runs.json"))
        files = {m["run_id"]: archive.read(m["file"]).decode().splitlines() for m in manifest}
    assert [(m["run_id"], m["clip_id"], m["clip_name"]) for m in manifest] == [
        (run_id, clip["id"], clip["name"]), (second, clip["id"], clip["name"])]
    assert files[run_id] == mot and len(files[second]) == 2  # each run's file is its own export
    assert [r["id"] for r in api_client.get("/v1/runs", headers=auth_headers, params={"offset": 1}).json()] == [run_id]
    by_clip = api_client.get("/v1/runs/export", headers=auth_headers, params={"clip_id": clip["id"]})  # the list's filters
    with zipfile.ZipFile(io.BytesIO(by_clip.content)) as archive:
        assert sorted(m["run_id"] for m in json.loads(archive.read("runs.json"))) == sorted([run_id, second])
    none = api_client.get("/v1/runs/export", headers=auth_headers, params={"model_version_id": 999})
    with zipfile.ZipFile(io.BytesIO(none.content)) as archive:
        assert json.loads(archive.read("runs.json")) == []
    assert api_client.get("/v1/runs", headers=auth_headers, params={"model_version_id": 999}).json() == []

    other = {"Authorization": f"Bearer {make_team('other')}"}
    for path in (f"/v1/runs/{run_id}", f"/v1/runs/{run_id}/tracks", f"/v1/runs/{run_id}/export?format=mot",
                 f"/v1/runs/export?run_id={run_id}"):
        assert api_client.get(path, headers=other).status_code == 404
    assert api_client.get("/v1/runs", headers=other).json() == []
    assert api_client.get("/v1/runs", headers=other, params={"run_id": run_id}).json() == []  # named, still the team's
    named = api_client.get("/v1/runs", headers=auth_headers, params={"run_id": [run_id, 10**9]}).json()
    assert [r["id"] for r in named] == [run_id]
    from server.db.models import TrackRun
    from server.db.session import session_scope

    other_id = _team_id(api_client, other)
    with session_scope() as session:  # more runs than a page lists: the zip, streamed, holds them all
        session.add_all(TrackRun(team_id=other_id, source="upload", config={}) for _ in range(1001))
    with api_client.stream("GET", "/v1/runs/export", headers=other) as every:
        assert every.status_code == 200 and "content-length" not in every.headers
        with zipfile.ZipFile(io.BytesIO(every.read())) as archive:
            assert len(json.loads(archive.read("runs.json"))) == 1001 and len(archive.namelist()) == 1002
    page = api_client.get("/v1/runs", headers=other, params={"limit": 1000, "offset": 1})
    assert len(page.json()) == 1000 and page.headers["x-total-count"] == "1001"  # the whole list's

    job = run_job(api_client, auth_headers, "evaluate", {"run_id": run_id})
    assert job["state"] == "succeeded", job.get("error")
    assert job["result"]["HOTA"] > 0.99 and job["result"]["MOTA"] == 1.0 and job["result"]["IDSW"] == 0
    assert job["result"]["depth_abs_rel"] == pytest.approx(0.01) and job["result"]["depth_count"] == 6
    metrics = api_client.get(f"/v1/runs/{run_id}", headers=auth_headers).json()["metrics"]
    assert abs(metrics["depth"]["all"]["abs_rel"] - 0.01) < 1e-6 and metrics["depth"]["all"]["count"] == 6
    assert metrics["depth"]["static"]["count"] + metrics["depth"]["moving"]["count"] == 6
    assert metrics["depth"]["untruncated"]["count"] + metrics["depth"]["truncated"]["count"] == 6

    mot_job = run_job(api_client, auth_headers, "evaluate", {"run_id": run_id, "protocol": "mot"})
    assert mot_job["state"] == "succeeded", mot_job.get("error")
    assert mot_job["result"]["MOTA"] == 1.0 and mot_job["result"]["IDF1"] == 1.0

    refused = api_client.post("/v1/jobs", headers=other, json={"kind": "evaluate", "params": {"run_id": run_id}})
    assert refused.status_code == 404

    # Several runs scored together (a model over many clips): each its own figures, and the combined ones.
    together = run_job(api_client, auth_headers, "evaluate", {"run_ids": [run_id, second]})
    assert together["state"] == "succeeded", together.get("error")
    result = together["result"]
    assert result["runs"][str(second)]["MOTA"] == pytest.approx(2 / 6)  # 2 of the clip's 6 boxes
    assert result["runs"][str(run_id)]["MOTA"] == 1.0 and result["MOTA"] == pytest.approx(8 / 12)
    assert result["depth_count"] == 8 and result["depth_abs_rel"] == pytest.approx(0.01)
    stored = api_client.get(f"/v1/runs/{second}", headers=auth_headers).json()["metrics"]
    assert stored["tracking"]["MOTA"] == pytest.approx(2 / 6) and stored["depth"]["all"]["count"] == 2
    for params in ({"run_id": run_id, "run_ids": [second]}, {}, {"run_ids": [second, second]}):
        response = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "evaluate", "params": params})
        assert response.status_code == 422, params
    response = api_client.post("/v1/jobs", headers=other, json={"kind": "evaluate", "params": {"run_ids": [second]}})
    assert response.status_code == 404


def test_a_runs_exports_upload_back_as_the_clips_annotations(api_client: TestClient, auth_headers: dict, tiny_kitti,
                                                              zip_dir, tmp_path: Path) -> None:
    """Annotation teams pre-label with the tracker, correct the tracks in their own tool and upload them
    back: every export format of a run reads as annotations, box for box."""
    from model.formats.kitti import read_labels

    root = tiny_kitti(tmp_path / "kitti", frames=6)
    labels = read_labels(root / "training" / "label_02" / "0000.txt")
    clip = _upload_kitti(api_client, auth_headers, root, zip_dir)
    run_id = _perfect_run(_team_id(api_client, auth_headers), clip["id"], labels)
    expected = [(o.frame, o.track_id + 7, *o.bbox) for o in labels]
    for fmt, name in (("kitti", "0000.txt"), ("mot", "gt.txt"), ("json", "tracks.json"), ("cvat", "task-mot.zip")):
        exported = api_client.get(f"/v1/runs/{run_id}/export", headers=auth_headers, params={"format": fmt}).content
        put = api_client.put(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers, files={"file": (name, exported)})
        assert put.status_code == 200 and put.json()["count"] == len(labels), (fmt, put.text)
        stored = api_client.get(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers).json()
        got = [(a["frame"], a["track_id"], *(round(a[k], 2) for k in ("x1", "y1", "x2", "y2"))) for a in stored]
        assert got == expected, fmt
    assert {a["cls"] for a in stored} == {"Car"}  # CVAT's MOT 1.1 keeps the class, through its labels.txt
    with zipfile.ZipFile(io.BytesIO(exported)) as archive:
        assert archive.read("gt/labels.txt") == b"Car\n"
        assert archive.read("gt/gt.txt").decode().splitlines()[0] == "1,8,10,20,20,20,1,1,1"
    bad = b'[{"frame": 0, "track_id": 1, "cls": "Car", "box": [1, 2, 3], "score": 0.9}]'
    put = api_client.put(f"/v1/clips/{clip['id']}/annotations", headers=auth_headers, files={"file": ("t.json", bad)})
    assert put.status_code == 422 and "box must be [x1, y1, x2, y2]" in put.text and "t.json:1" in put.text


def test_render_job_draws_a_runs_tracks_as_a_video(api_client: TestClient, auth_headers: dict, run_job, tiny_kitti,
                                                   zip_dir, tmp_path: Path) -> None:
    import cv2
    import numpy as np

    from model.formats.kitti import read_labels
    from model.viz.data import track_colors
    from server.db.models import TrackRun
    from server.db.session import session_scope

    root = tiny_kitti(tmp_path / "kitti", frames=6)
    labels = read_labels(root / "training" / "label_02" / "0000.txt")
    clip = _upload_kitti(api_client, auth_headers, root, zip_dir)
    run_id = _perfect_run(_team_id(api_client, auth_headers), clip["id"], labels)
    job = run_job(api_client, auth_headers, "render", {"run_id": run_id})
    assert job["state"] == "succeeded", job.get("error")
    name = f"run-{run_id}.webm"
    assert (job["result"]["files"], job["result"]["frames"], job["result"]["width"]) == ([name], 6, 96)
    video = api_client.get(f"/v1/jobs/{job['id']}/files/{name}", headers=auth_headers)
    assert video.status_code == 200 and video.headers["content-type"] == "video/webm"
    (tmp_path / name).write_bytes(video.content)
    capture = cv2.VideoCapture(str(tmp_path / name))
    frames = [image for ok, image in iter(capture.read, (False, None)) if ok]
    capture.release()
    assert len(frames) == 6 and frames[0].shape == (64, 96, 3)
    x1, y1, _x2, y2 = (round(v) for v in labels[0].bbox)  # the box's left edge, in the track's colour (BGR)
    edge = frames[0][(y1 + y2) // 2, x1].astype(int)
    assert np.abs(edge - track_colors(np.array([labels[0].track_id + 7]))[0][::-1].astype(int)).max() < 60, edge
    assert api_client.get(f"/v1/jobs/{job['id']}/files/other.webm", headers=auth_headers).status_code == 404
    with session_scope() as session:  # a run without a clip: nothing to draw on
        bare = TrackRun(team_id=_team_id(api_client, auth_headers), source="upload", config={})
        session.add(bare)
        session.flush()
        bare_id = bare.id
    failed = run_job(api_client, auth_headers, "render", {"run_id": bare_id})
    assert failed["state"] == "failed" and "has no clip" in failed["error"]


def test_a_clips_own_detections_are_tracked_without_a_model(api_client: TestClient, auth_headers: dict, run_job,
                                                           tiny_kitti, zip_dir, tmp_path: Path) -> None:
    from model.formats.kitti import read_labels

    root = tiny_kitti(tmp_path / "kitti", frames=6)
    labels = read_labels(root / "training" / "label_02" / "0000.txt")
    clip = _upload_kitti(api_client, auth_headers, root, zip_dir)
    url = f"/v1/clips/{clip['id']}/detections"
    failed = run_job(api_client, auth_headers, "track", {"clip_id": clip["id"]})  # neither detections nor a model
    assert failed["state"] == "failed" and f"PUT /v1/clips/{clip['id']}/detections" in failed["error"]
    dets = "frame,x1,y1,x2,y2,score,class,X,Y,Z\n" + "".join(  # the detector's class names its tracks
        f"{o.frame},{o.bbox[0]},{o.bbox[1]},{o.bbox[2]},{o.bbox[3]},0.9,Van,{o.center_3d[0]},{o.center_3d[1]},{o.center_3d[2]}\n"
        for o in labels)
    put = api_client.put(url, headers=auth_headers, files={"file": ("dets.csv", dets.encode())})
    assert put.status_code == 200, put.text
    assert put.json() == {"clip_id": clip["id"], "count": len(labels), "frames": 6, "classes": ["Van"]}
    assert api_client.get(f"/v1/clips/{clip['id']}", headers=auth_headers).json()["meta"]["detections"]["count"] == 6
    for bad, line, field in ((dets + "9,1,1,5,5,0.5,Van,0,0,10\n", 8, "frame"), ("frame,x1,y1\n", 1, None),
                             (dets + "2,1,1,5,5,0.5, ,0,0,10\n", 8, "class")):
        refused = api_client.put(url, headers=auth_headers, files={"file": ("dets.csv", bad.encode())})
        assert refused.status_code == 422, refused.text
        assert (refused.json()["detail"]["line"], refused.json()["detail"]["field"]) == (line, field)
    assert api_client.get(url, headers=auth_headers).text == dets  # the refused files changed nothing

    job = run_job(api_client, auth_headers, "track", {"clip_id": clip["id"], "backfill": True})
    assert job["state"] == "succeeded", job.get("error")
    boxes = api_client.get(f"/v1/runs/{job['result']['run_id']}/tracks", headers=auth_headers).json()
    assert job["result"]["tracks"] == 1 and len(boxes) == 6 and {b["cls"] for b in boxes} == {"Van"}
    assert [round(b["x1"], 2) for b in boxes] == [round(o.bbox[0], 2) for o in labels]
    assert all(b["cz"] is not None for b in boxes)  # the detections' 3D centres, through the 3D Kalman filter
    assert api_client.delete(url, headers=auth_headers).status_code == 204
    assert api_client.get(url, headers=auth_headers).status_code == 404
    assert "detections" not in api_client.get(f"/v1/clips/{clip['id']}", headers=auth_headers).json()["meta"]


def test_track_job_with_a_model_version(api_client: TestClient, auth_headers: dict, run_job, tiny_kitti, zip_dir,
                                        tmp_path: Path) -> None:
    from model.nets import NetConfig, P3DTrackModel, save_checkpoint
    from server.db.models import ModelVersion
    from server.db.session import session_scope
    from server.storage import get_storage

    torch.manual_seed(0)
    torch.set_num_threads(1)
    clip = _upload_kitti(api_client, auth_headers, tiny_kitti(tmp_path / "kitti", frames=4), zip_dir)
    ckpt = save_checkpoint(tmp_path / "tiny.pt", P3DTrackModel(NetConfig.tiny()))
    get_storage().put_file("models/tiny/checkpoint.pt", ckpt)
    with session_scope() as session:
        version = ModelVersion(team_id=_team_id(api_client, auth_headers), name="tiny",
                               checkpoint_key="models/tiny/checkpoint.pt", config={})
        session.add(version)
        session.flush()
        version_id = version.id
    params = {"clip_id": clip["id"], "model_version_id": version_id, "preset": "kitti", "fill_gaps": 2, "backfill": True,
              "settings": {"high_score": 0.0, "low_score": 0.0}}
    job = run_job(api_client, auth_headers, "track", params, timeout=120)
    assert job["state"] == "succeeded", job.get("error")
    run = api_client.get(f"/v1/runs/{job['result']['run_id']}", headers=auth_headers).json()
    assert run["clip_id"] == clip["id"] and run["model_version_id"] == version_id and run["config"]["alpha"] == 0.3
    boxes = api_client.get(f"/v1/runs/{run['id']}/tracks", headers=auth_headers).json()
    assert len(boxes) == job["result"]["boxes"]
    assert sum(b["interpolated"] for b in boxes) == job["result"]["interpolated"]

    from typer.testing import CliRunner

    from server.cli import app

    out = CliRunner().invoke(app, ["track", str(clip["id"]), "--model", str(version_id), "--team",
                                   str(_team_id(api_client, auth_headers)), "--config", "kitti", "--set", "low_score=0",
                                   "--set", "high_score=0"])
    assert out.exit_code == 0, out.output
    cli_run = json.loads(out.output)["run_id"]
    assert cli_run != run["id"] and api_client.get(f"/v1/runs/{cli_run}", headers=auth_headers).status_code == 200

    for change, word in (({"settings": {"alhpa": 1}}, "alhpa"), ({"settings": {"alpha": 2.0}}, "alpha"),
                         ({"settings": {"motion": "kf4d"}}, "motion"), ({"fill_gaps": -1}, "fill_gaps")):
        bad = api_client.post("/v1/jobs", headers=auth_headers, json={"kind": "track", "params": {**params, **change}})
        assert bad.status_code == 422 and word in bad.text, bad.text


def _erring_run(client: TestClient, headers: dict, tiny_kitti, zip_dir, tmp_path: Path) -> tuple[list, int]:
    """A clip of one car over 6 frames, and a run that misses it in frame 2, takes it back under another id
    (6 for 5) in frame 3 and adds a box on nothing (track 9) in frame 4: the labels and the run's id."""
    from model.formats.kitti import read_labels
    from server.db.models import TrackBox, TrackRun
    from server.db.session import session_scope

    root = tiny_kitti(tmp_path / "kitti", frames=6)
    labels = read_labels(root / "training" / "label_02" / "0000.txt")
    clip = _upload_kitti(client, headers, root, zip_dir)
    with session_scope() as session:
        run = TrackRun(team_id=_team_id(client, headers), clip_id=clip["id"], source="upload", config={})
        session.add(run)
        session.flush()
        boxes = [(o.frame, 5 if o.frame < 2 else 6, o.bbox) for o in labels if o.frame != 2] + [(4, 9, (60.0, 10.0, 90.0, 50.0))]
        session.add_all(TrackBox(run_id=run.id, frame=f, track_id=t, cls="Car", score=0.9, x1=b[0], y1=b[1], x2=b[2], y2=b[3])
                        for f, t, b in boxes)
        return labels, run.id


def test_an_evaluated_run_lists_its_errors_frame_by_frame(api_client: TestClient, auth_headers: dict, run_job,
                                                          tiny_kitti, zip_dir, tmp_path: Path) -> None:
    """A run that misses the car in frame 2, takes it back under another id in frame 3 and adds a box on
    nothing in frame 4: GET /v1/runs/{id}/errors lists that miss, that switch and that false positive, as the
    evaluation counts them (FN, IDSW, FP), under either protocol."""
    labels, run_id = _erring_run(api_client, auth_headers, tiny_kitti, zip_dir, tmp_path)
    url = f"/v1/runs/{run_id}/errors"
    assert "submit an evaluate job" in api_client.get(url, headers=auth_headers).json()["detail"]
    for protocol in ("kitti", "mot"):
        job = run_job(api_client, auth_headers, "evaluate", {"run_id": run_id, "protocol": protocol})
        assert job["state"] == "succeeded", job.get("error")
        errors = api_client.get(url, headers=auth_headers).json()
        assert (errors["protocol"], errors["job_id"], errors["counts"]) == (protocol, job["id"], {"FN": 1, "FP": 1, "IDSW": 1})
        tracking = api_client.get(f"/v1/runs/{run_id}", headers=auth_headers).json()["metrics"]["tracking"]
        assert (tracking["FN"], tracking["FP"], tracking["IDSW"]) == (1, 1, 1)
        car = {o.frame: [round(v, 2) for v in o.bbox] for o in labels}
        assert errors["frames"] == [
            {"frame": 2, "misses": [{"track_id": 1, "box": car[2]}], "false_positives": [], "switches": []},
            {"frame": 3, "misses": [], "false_positives": [],
             "switches": [{"track_id": 6, "box": car[3], "kind": "reborn", "gap": 1}]},
            {"frame": 4, "misses": [], "false_positives": [{"track_id": 9, "box": [60.0, 10.0, 90.0, 50.0]}], "switches": []}]
        assert api_client.get(f"/v1/jobs/{job['id']}/files/{job['result']['files'][0]}", headers=auth_headers).json() == errors


def test_a_reviewer_corrects_a_runs_tracks(api_client: TestClient, auth_headers: dict, run_job, make_team, tiny_kitti,
                                           zip_dir, tmp_path: Path) -> None:
    """Split, merge, class and delete edits change the run's boxes atomically; what cannot apply is refused,
    naming its field, and changes nothing; the errors they fix are gone at the next evaluation."""
    _, original = _erring_run(api_client, auth_headers, tiny_kitti, zip_dir, tmp_path)
    copied = api_client.post(f"/v1/runs/{original}/copy", headers=auth_headers)  # the tracker's output stays as it is
    assert copied.status_code == 201 and copied.json()["config"]["copied_from"] == original, copied.text
    run_id = copied.json()["id"]
    url = f"/v1/runs/{run_id}/edits"

    def tracks() -> dict[int, list[tuple[int, str]]]:
        boxes = api_client.get(f"/v1/runs/{run_id}/tracks", headers=auth_headers).json()
        return {t: [(b["frame"], b["cls"]) for b in boxes if b["track_id"] == t] for t in sorted({b["track_id"] for b in boxes})}

    assert run_job(api_client, auth_headers, "evaluate", {"run_id": run_id})["result"]["IDSW"] == 1
    before = tracks()
    assert before == {t: [(b["frame"], b["cls"]) for b in api_client.get(f"/v1/runs/{original}/tracks", headers=auth_headers).json()
                          if b["track_id"] == t] for t in (5, 6, 9)}
    for edit, status, field in (({"op": "merge", "track_id": 9, "into": 6}, 409, "into"),  # both in frame 4
                                ({"op": "merge", "track_id": 6, "into": 6}, 422, "into"),
                                ({"op": "split", "track_id": 6, "from_frame": 3}, 422, "from_frame"),  # its first frame
                                ({"op": "delete", "track_id": 6, "frame_from": 0, "frame_to": 1}, 422, "frame_from"),
                                ({"op": "delete", "track_id": 7}, 404, "track_id")):
        refused = api_client.post(url, headers=auth_headers, json=edit)
        assert refused.status_code == status and refused.json()["detail"]["field"] == field, refused.text
    assert "frame(s) 4" in api_client.post(url, headers=auth_headers, json={"op": "merge", "track_id": 9, "into": 6}).text
    assert tracks() == before and api_client.get(f"/v1/runs/{run_id}", headers=auth_headers).json()["metrics"] is not None

    split = api_client.post(url, headers=auth_headers, json={"op": "split", "track_id": 6, "from_frame": 5}).json()
    assert split == {"run_id": run_id, "op": "split", "boxes": 1, "track_id": 10}  # the run's largest id + 1
    assert api_client.post(url, headers=auth_headers, json={"op": "merge", "track_id": 10, "into": 6}).json()["boxes"] == 1
    assert api_client.post(url, headers=auth_headers, json={"op": "merge", "track_id": 6, "into": 5}).json()["track_id"] == 5
    assert api_client.post(url, headers=auth_headers, json={"op": "class", "track_id": 5, "cls": "Van"}).json()["boxes"] == 5
    deleted = api_client.post(url, headers=auth_headers, json={"op": "delete", "track_id": 9}).json()
    assert (deleted["boxes"], deleted["track_id"]) == (1, None)
    assert tracks() == {5: [(f, "Van") for f in (0, 1, 3, 4, 5)]}
    run = api_client.get(f"/v1/runs/{run_id}", headers=auth_headers).json()
    assert run["metrics"] is None and [e["op"] for e in run["config"]["edits"]] == ["split", "merge", "merge", "class", "delete"]
    assert api_client.get(f"/v1/runs/{run_id}/errors", headers=auth_headers).status_code == 404  # evaluate it again
    other = {"Authorization": f"Bearer {make_team('other')}"}
    assert api_client.post(url, headers=other, json={"op": "delete", "track_id": 5}).status_code == 404
    assert api_client.post(f"/v1/runs/{original}/copy", headers=other).status_code == 404
    api_client.post(url, headers=auth_headers, json={"op": "class", "track_id": 5, "cls": "Car"})
    again = run_job(api_client, auth_headers, "evaluate", {"run_id": run_id})
    assert api_client.get(f"/v1/runs/{run_id}/errors", headers=auth_headers).json()["counts"] == {"FN": 1, "FP": 0, "IDSW": 0}
    assert again["result"]["IDSW"] == 0
    assert len(api_client.get(f"/v1/runs/{original}/tracks", headers=auth_headers).json()) == 6  # untouched
