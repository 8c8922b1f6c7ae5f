"""Model versions brought from outside the service: `POST /v1/models` and `p3dtrack model import`."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from typer.testing import CliRunner


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from model.nets import NetConfig, P3DTrackModel, save_checkpoint

    return save_checkpoint(tmp_path_factory.mktemp("ckpt") / "model.pt", P3DTrackModel(NetConfig.tiny()), step=7,
                           metrics={"det": {"total": 1.5}})


def test_upload_registers_a_checkpoint_that_track_jobs_can_load(
        api_client: TestClient, auth_headers: dict[str, str], make_team: Callable[[str], str], checkpoint: Path) -> None:
    with checkpoint.open("rb") as f:
        r = api_client.post("/v1/models", headers=auth_headers, files={"file": ("model.pt", f)}, data={"name": "mine"})
    assert r.status_code == 201, r.text
    version = r.json()
    assert version["name"] == "mine" and version["metrics"]["steps"] == 7
    assert version["config"]["net"]["channels"] == [4, 8, 16, 16, 32, 32] and version["config"]["imported"]
    got = api_client.get(f"/v1/models/{version['id']}/checkpoint", headers=auth_headers)
    assert got.content == checkpoint.read_bytes()
    curves = api_client.get(f"/v1/models/{version['id']}/curves", headers=auth_headers)
    assert curves.status_code == 200 and curves.json() == {"stages": []}  # a checkpoint uploaded alone: no log
    other = {"Authorization": f"Bearer {make_team('other')}"}
    assert api_client.get(f"/v1/models/{version['id']}", headers=other).status_code == 404
    assert api_client.get(f"/v1/models/{version['id']}/curves", headers=other).status_code == 404


def test_a_file_that_is_not_a_checkpoint_is_refused_and_nothing_is_stored(
        api_client: TestClient, auth_headers: dict[str, str], tmp_path: Path) -> None:
    before = api_client.get("/v1/models", headers=auth_headers).json()
    r = api_client.post("/v1/models", headers=auth_headers, files={"file": ("weights.pt", b"not a checkpoint")},
                        data={"name": "bad"})
    assert r.status_code == 422
    assert r.json()["detail"]["file"] == "weights.pt" and "not a readable PyTorch checkpoint" in r.text
    assert api_client.get("/v1/models", headers=auth_headers).json() == before


def test_cli_import_records_the_recipe_metrics(embedded_env: object, checkpoint: Path, tmp_path: Path) -> None:
    from server.auth import create_team
    from server.cli import app
    from server.db.session import session_scope

    with session_scope() as session:
        create_team(session, "lab")
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"heldout": {"tracking": {"+3d": {"HOTA": 0.5}}}}))
    trained = tmp_path / "train"  # as `make checkpoint` leaves it: the training's log beside its checkpoint
    trained.mkdir()
    shutil.copy(checkpoint, trained / "model.pt")
    (trained / "log.jsonl").write_text("".join(json.dumps({"stage": "det", "step": s, "total": 3.0 / s}) + "\n"
                                               for s in (1, 2, 3)))
    runner = CliRunner()
    result = runner.invoke(app, ["model", "import", str(trained / "model.pt"), "--team", "lab", "--name", "kitti-like",
                                 "--metrics", str(metrics)])
    assert result.exit_code == 0 and "with its training log" in result.output, result.output
    listed = runner.invoke(app, ["model", "list", "--team", "lab"]).output
    assert "kitti-like" in listed and "7 steps" in listed
    from sqlalchemy import select

    from server.db.models import ModelVersion

    with session_scope() as session:
        row = session.scalar(select(ModelVersion).where(ModelVersion.name == "kitti-like"))
        assert row.metrics["recipe"]["heldout"]["tracking"]["+3d"]["HOTA"] == 0.5
        model_id = row.id
    from server.model_versions import log_key, stored_curves
    from server.storage import get_storage

    assert stored_curves(get_storage(), log_key(model_id), 200) == [
        {"stage": "det", "steps": [1, 2, 3], "series": {"total": [3.0, 1.5, 1.0]}}]
    bad = runner.invoke(app, ["model", "import", str(metrics), "--team", "lab", "--name", "x"])
    assert bad.exit_code == 2 and "metrics.json" in bad.output
    assert "no team named" in runner.invoke(app, ["model", "import", str(checkpoint), "--team", "nobody",
                                                  "--name", "x"]).output


def test_a_model_a_job_uses_is_kept_until_the_job_ends(api_client: TestClient, auth_headers: dict[str, str],
                                                       checkpoint: Path) -> None:
    """A track job running on another worker (its row, as that worker leaves it) holds the model."""
    from server.db.models import Job, ModelVersion
    from server.db.session import session_scope
    from server.storage import get_storage

    with checkpoint.open("rb") as f:
        version = api_client.post("/v1/models", headers=auth_headers, files={"file": ("model.pt", f)},
                                  data={"name": "busy"}).json()
    with session_scope() as session:
        job = Job(team_id=session.get(ModelVersion, version["id"]).team_id, kind="track", state="running",
                  params={"clip_id": 1, "model_version_id": version["id"]})
        session.add(job)
        session.flush()
        job_id = job.id
    refused = api_client.delete(f"/v1/models/{version['id']}", headers=auth_headers)
    assert refused.status_code == 409 and f"track job {job_id} (running)" in refused.json()["detail"]
    assert get_storage().list(f"models/{version['id']}/")
    with session_scope() as session:
        session.get(Job, job_id).state = "succeeded"
    assert api_client.delete(f"/v1/models/{version['id']}", headers=auth_headers).status_code == 204
    assert not get_storage().list(f"models/{version['id']}/")
