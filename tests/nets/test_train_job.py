"""The `train` job through the real runner, on real PostgreSQL and local storage."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sqlalchemy import select

from server.config import Settings


@pytest.fixture(scope="module")
def stored_clip(postgres_module_env: Settings, tiny_kitti: tuple[Path, Path]) -> tuple[int, int, int]:
    """(team id, clip id, pseudolabel job id): the tiny clip and its pseudo labels in the database."""
    from model.formats.pseudolabels import read_pseudo_labels
    from server.config import get_settings
    from server.db.models import Job, PseudoLabel, Team
    from server.db.session import session_scope
    from server.ingest import stage_kitti, store_clip
    from server.storage import get_storage

    root, pseudo = tiny_kitti
    staged = stage_kitti(root, "tiny.zip", get_settings(), "0000")
    with session_scope() as session:
        team = Team(name="nets")
        session.add(team)
        session.flush()
        clip = store_clip(session, get_storage(), team, staged)
        label_job = Job(team_id=team.id, kind="pseudolabel", state="succeeded", params={"clip_id": clip.id},
                        clip_id=clip.id)
        session.add(label_job)
        session.flush()
        session.add_all(PseudoLabel(clip_id=clip.id, job_id=label_job.id, frame=f, track_id=t, x=float(xyz[0]),
                                    y=float(xyz[1]), z=float(xyz[2]), wx=0.0, wy=0.0, wz=0.0)
                        for (f, t), xyz in read_pseudo_labels(pseudo).items())
        return team.id, clip.id, label_job.id


def _submit(team_id: int, params: dict) -> int:
    from server.db.models import Job
    from server.db.session import session_scope

    with session_scope() as session:
        job = Job(team_id=team_id, kind="train", params=params)
        session.add(job)
        session.flush()
        return job.id


def _get(team_id: int, path: str) -> tuple[int, dict]:
    """GET `path` through the API as the team (a key made for it), without the app's own runner: the tests
    run each job themselves."""
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.auth import issue_key
    from server.db.models import Team
    from server.db.session import session_scope

    with session_scope() as session:
        key = issue_key(session, session.get(Team, team_id))[1]
    with TestClient(create_app(run_embedded_worker=False)) as client:
        response = client.get(path, headers={"Authorization": f"Bearer {key}"})
    return response.status_code, response.json()


def test_train_job_registers_a_loadable_model(stored_clip: tuple[int, int, int], tmp_path: Path) -> None:
    from model.nets import load_model
    from server.db.models import Job, ModelVersion
    from server.db.session import session_scope
    from server.storage import get_storage
    from worker.jobs import registry, train
    from worker.runner import execute_job

    assert registry()["train"] is train
    team_id, clip_id, label_job = stored_clip
    job_id = _submit(team_id, {"clip_ids": [clip_id], "net": "tiny", "name": "tiny-run",
                               "stages": ["det", "3drl", "assoc"], "overrides": {"max_steps": 2}})
    assert execute_job(job_id) == "succeeded"
    with session_scope() as session:
        job = session.get(Job, job_id)
        mv = session.scalar(select(ModelVersion).where(ModelVersion.job_id == job_id))
        assert (job.state, job.progress, job.stage) == ("succeeded", 1.0, "done")
        assert job.result["model_version_id"] == mv.id and job.result["steps"] == 6
        assert mv.name == "tiny-run" and mv.team_id == team_id and mv.config["train"]["max_steps"] == 2
        assert set(mv.metrics["losses"]) == {"det", "3drl", "assoc"} and mv.metrics["losses"]["3drl"]["3d"] > 0
        key = mv.checkpoint_key
    storage = get_storage()
    model = load_model(storage.download(key, tmp_path / "model.pt"))
    assert model.config.classes == ("Car", "Pedestrian", "Cyclist")
    assert storage.list(train.resume_prefix(job_id)) == []

    # the "+ GNN" ablation's network from it: no 3DRL, the same detector, a GNN trained on appearance alone
    ablation = _submit(team_id, {"clip_ids": [clip_id], "net": "tiny", "stages": ["gnn"], "with_3d": False,
                                 "init_model_version_id": mv.id, "overrides": {"max_steps": 2}})
    assert execute_job(ablation) == "succeeded"
    with session_scope() as session:
        no3d_key = session.scalar(select(ModelVersion).where(ModelVersion.job_id == ablation)).checkpoint_key
    no3d = load_model(storage.download(no3d_key, tmp_path / "no3d.pt"))
    assert no3d.rep3d is None and no3d.association.gnn is not None
    assert all(v.equal(no3d.state_dict()[k]) for k, v in model.state_dict().items() if k.startswith("backbone."))

    code, curves = _get(team_id, f"/v1/jobs/{job_id}/curves")  # the training curves, the job's and its model's
    assert code == 200 and [c["stage"] for c in curves["stages"]] == ["det", "3drl", "assoc"]
    assert all(c["steps"] == [1, 2] and len(c["series"]["total"]) == 2 for c in curves["stages"])
    assert "3d" in curves["stages"][1]["series"] and _get(team_id, f"/v1/models/{mv.id}/curves") == (200, curves)
    code, refused = _get(team_id, f"/v1/jobs/{label_job}/curves")
    assert code == 422 and "only train jobs" in refused["detail"]["error"]


def test_retried_train_job_resumes_from_its_checkpoint(stored_clip: tuple[int, int, int], tiny_kitti: tuple[Path, Path],
                                                        tmp_path: Path) -> None:
    from model.train import TrainConfig, clip_from_kitti
    from model.train import train as train_model
    from server.db.models import ModelVersion
    from server.db.session import session_scope
    from server.storage import get_storage
    from worker.jobs import train
    from worker.runner import execute_job

    team_id, clip_id, label_job = stored_clip
    job_id = _submit(team_id, {"clip_ids": [clip_id], "pseudolabel_job_ids": [label_job], "net": "tiny",
                               "stages": ["det", "3drl"], "overrides": {"max_steps": 2}})
    root, pseudo = tiny_kitti
    clip = clip_from_kitti(root, "0000", ("Car", "Pedestrian", "Cyclist"), pseudo)
    storage = get_storage()
    # an attempt that died after the det stage: its checkpoint is where the job keeps it
    train_model([clip], TrainConfig.tiny(stages=("det",), max_steps=2), tmp_path / "died")
    for name in ("checkpoint.pt", "log.jsonl"):
        storage.put_file(train.resume_prefix(job_id) + name, tmp_path / "died" / name)
    code, curves = _get(team_id, f"/v1/jobs/{job_id}/curves")  # as far as it got: its last checkpoint's log
    assert code == 200 and [(c["stage"], c["steps"]) for c in curves["stages"]] == [("det", [1, 2])]
    assert execute_job(job_id) == "succeeded"
    with session_scope() as session:
        mv = session.scalar(select(ModelVersion).where(ModelVersion.job_id == job_id))
        log_key = f"models/{mv.id}/log.jsonl"
    stages = [json.loads(line)["stage"] for line in storage.get_bytes(log_key).decode().splitlines()]
    assert stages == ["det", "det", "3drl", "3drl"]  # the log goes on where the attempt that died left it


def test_bad_training_options_fail_the_job_clearly(stored_clip: tuple[int, int, int]) -> None:
    from server.db.models import Job, ModelVersion
    from server.db.session import session_scope
    from worker.runner import execute_job

    team_id, clip_id, _ = stored_clip
    job_id = _submit(team_id, {"clip_ids": [clip_id], "net": "tiny", "overrides": {"lr": "fast"}})
    assert execute_job(job_id) == "failed"
    with session_scope() as session:
        job = session.get(Job, job_id)
        assert "training option lr: expected float" in job.error
        assert session.scalar(select(ModelVersion).where(ModelVersion.job_id == job_id)) is None
