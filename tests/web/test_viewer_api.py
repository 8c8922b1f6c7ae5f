"""The 3D viewer as the API serves it: scene exports of a stored clip, and a live viser server."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import httpx2
import numpy as np
import pytest
from web_service import Service, api, kitti_zip

from model.viz.export import read_html_recording, read_recording


def test_clip_scene_exports(service: Service, clip: dict) -> None:
    with api(service) as client:
        recording = client.get(f"/v1/viewer/clips/{clip['id']}/scene.viser")
        html = client.get(f"/v1/viewer/clips/{clip['id']}/scene.html")
    assert recording.status_code == 200 and html.status_code == 200, (recording.text, html.text)
    assert html.headers["content-type"].startswith("text/html")
    names = read_recording(recording.content).node_names()
    # the car drives right (moving); the pedestrian stands still in the world while the camera drives past it
    assert {"/cameras/image_02/current", "/cameras/image_02/trajectory", "/gt/moving/markers/3",
            "/gt/static/markers/7"} <= names
    assert not any(n.startswith("/pred/") for n in names)  # a clip alone has no predicted tracks
    assert read_html_recording(html.text).node_names() == names
    images = read_recording(recording.content).updates("/cameras/image_02/current", "_image_data")
    assert len(images) >= clip["num_frames"] - 1  # the frame image (with its boxes) changes every frame


def test_live_viewer(service: Service, clip: dict) -> None:
    with api(service) as client:
        first = client.post(f"/v1/viewer/clips/{clip['id']}/live")
        again = client.post(f"/v1/viewer/clips/{clip['id']}/live")
        missing = client.post("/v1/viewer/runs/999999/live")
    assert first.status_code == 200, first.text
    assert again.json() == first.json()  # reused, not a second server
    assert missing.status_code == 404
    with api(service) as client:  # a read-only key, which browses, opens it too
        viewer = client.post("/v1/team/keys", json={"label": "browse", "read_only": True}).json()
    with api(service, viewer["key"]) as client:
        assert client.post(f"/v1/viewer/clips/{clip['id']}/live").json() == first.json()
        assert client.delete(f"/v1/team/keys/{viewer['id']}").status_code == 403
    with api(service) as client:
        client.delete(f"/v1/team/keys/{viewer['id']}")
    page = httpx2.get(first.json()["url"], timeout=30)
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_run_scene_has_predictions_pseudo_labels_and_points(service: Service, run: dict) -> None:
    with api(service) as client:
        response = client.get(f"/v1/viewer/runs/{run['id']}/scene.viser")
    assert response.status_code == 200, response.text
    recording = read_recording(response.content)
    names = recording.node_names()
    pred, gt = f"/pred/moving/markers/{run['track_id']}", f"/gt/moving/markers/{run['gt_track_id']}"
    assert {"/points", pred, gt, "/pseudo/static/markers/7"} <= names
    # camera-frame centres of the run went through the clip's poses onto the ground truth's world centres
    np.testing.assert_allclose(recording.updates(pred, "position")[-1][1], recording.updates(gt, "position")[-1][1],
                               atol=1e-3)


def test_run_scene_reads_the_stored_point_cloud(service: Service, run: dict) -> None:
    from server.db.models import TrackRun
    from server.db.session import session_scope
    from server.storage import get_storage
    from server.viewer import run_scene

    with session_scope() as session:
        data = run_scene(session, get_storage(), session.get(TrackRun, run["id"]))
    assert data.points.shape == (50, 3) and (data.point_colors[:, 0] == 200).all()
    assert set(data.tracks) == {"pred", "gt", "pseudo"}
    assert data.tracks["pred"].score.max() == pytest.approx(0.9)
    assert data.frame_image("image_02", 0).shape == (192, 320, 3)
    assert data.frame_image("image_03", 0) is None  # frames are stored for the main camera only


def test_cli_exports_a_stored_run_and_a_kitti_folder(service: Service, run: dict, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from server.cli import app

    runner = CliRunner()
    stored = runner.invoke(app, ["view", f"run:{run['id']}", "--export", str(tmp_path / "run")])
    assert stored.exit_code == 0, stored.output
    names = read_recording((tmp_path / "run.viser").read_bytes()).node_names()
    assert f"/pred/moving/markers/{run['track_id']}" in names and "/points" in names
    assert "__VISER_EMBED_DATA__" in (tmp_path / "run.html").read_text(encoding="utf-8")

    with zipfile.ZipFile(io.BytesIO(kitti_zip())) as archive:
        archive.extractall(tmp_path / "kitti")
    folder = runner.invoke(app, ["view", str(tmp_path / "kitti"), "--export", str(tmp_path / "folder")])
    assert folder.exit_code == 0, folder.output
    assert "/gt/static/markers/7" in read_recording((tmp_path / "folder.viser").read_bytes()).node_names()

    unknown = runner.invoke(app, ["view", "run:999999"])
    assert unknown.exit_code != 0 and "no TrackRun 999999" in unknown.output


def test_pages_are_served_and_nothing_outside_them(service: Service) -> None:
    with httpx2.Client(base_url=service.url, timeout=30) as client:
        assert client.get("/").headers["location"] == "/web/clips.html"
        page = client.get("/web/clips.html")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert client.get("/web/app.js").headers["content-type"].startswith(("text/javascript", "application/javascript"))
        assert client.get("/web/%2e%2e/%2e%2e/pyproject.toml").status_code == 404
        assert client.get("/web/nope.html").status_code == 404
        icon = client.get("/favicon.ico")  # every browser asks for it first
        assert icon.status_code == 200 and icon.headers["content-type"] == "image/svg+xml" and b"<svg" in icon.content
