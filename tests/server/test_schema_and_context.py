"""Migrations match the ORM on both databases, and a job's `materialize_clip` gives back the uploaded sequence."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from fastapi.testclient import TestClient

from model.formats import kitti
from server.config import Settings
from server.db.models import Base
from server.db.session import engine_for


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_migrations_match_the_models_and_downgrade(backend: str, tmp_path: Path,
                                                   request: pytest.FixtureRequest) -> None:
    from server.db.migrate import downgrade, upgrade

    url = f"sqlite:///{tmp_path / 'm.sqlite'}" if backend == "sqlite" else request.getfixturevalue("pg_url")
    upgrade(url)
    with engine_for(url).connect() as conn:
        assert compare_metadata(MigrationContext.configure(conn), Base.metadata) == []
    if backend == "sqlite":
        downgrade(url, "base")
        with engine_for(url).connect() as conn:
            assert conn.exec_driver_sql("SELECT name FROM sqlite_master WHERE type='table'").scalars().all() \
                == ["alembic_version"]


@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_upgrading_keeps_the_rows(backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    """Batch migrations recreate tables on SQLite; children of a recreated table must survive."""
    from sqlalchemy import create_engine, text

    from server.db.migrate import downgrade, upgrade

    if backend == "sqlite":
        url = f"sqlite:///{tmp_path / 'keep.sqlite'}"
    else:
        base = request.getfixturevalue("pg_url").rsplit("/", 1)[0]
        admin = create_engine(f"{base}/postgres", isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{tmp_path.name[:40]}"'))
            conn.execute(text(f'CREATE DATABASE "{tmp_path.name[:40]}"'))
        url = f"{base}/{tmp_path.name[:40]}"
    upgrade(url, "0001")
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO team (id, name, created_at) VALUES (1, 't', CURRENT_TIMESTAMP)"))
        conn.execute(text("INSERT INTO clip (id, team_id, name, source_kind, num_frames, fps, width, height, status, "
                          "meta, created_at) VALUES (1, 1, 'c', 'video', 2, 10, 4, 4, 'ready', '{}', CURRENT_TIMESTAMP)"))
        conn.execute(text("INSERT INTO camera (clip_id, name, fx, fy, cx, cy, width, height, projection) "
                          "VALUES (1, 'image_02', 1, 1, 2, 2, 4, 4, '[]')"))
        conn.execute(text("INSERT INTO job (team_id, kind, state, progress, stage, attempts, params, clip_id, "
                          "created_at) VALUES (1, 'probe', 'queued', 0, 'queued', 0, '{}', 1, CURRENT_TIMESTAMP)"))
        conn.execute(text("INSERT INTO track_run (id, team_id, clip_id, source, config, created_at) "
                          "VALUES (1, 1, 1, 'job', '{}', CURRENT_TIMESTAMP)"))
        for kind, params in (("train", '{"clip_ids": [7, 1]}'), ("render", '{"run_id": 1}'), ("probe", '{"clip_id": 7}')):
            conn.execute(text("INSERT INTO job (team_id, kind, state, progress, stage, attempts, params, created_at) "
                              f"VALUES (1, '{kind}', 'queued', 0, 'queued', 0, '{params}', CURRENT_TIMESTAMP)"))
    upgrade(url)
    with engine.connect() as conn:  # 0007 links the jobs before it to the clips they work on, those still stored
        assert conn.execute(text("SELECT job_id, clip_id FROM job_clip ORDER BY job_id")).all() == [(1, 1), (2, 1), (3, 1)]
    downgrade(url, "0001")
    upgrade(url)
    with engine.connect() as conn:
        counts = [conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in ("team", "clip", "camera", "job")]
    engine.dispose()
    assert counts == [1, 1, 1, 4]
    if backend == "postgres":
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE "{tmp_path.name[:40]}" WITH (FORCE)'))
        admin.dispose()


def test_materialize_clip_writes_a_kitti_split(api_client: TestClient, auth_headers: dict, embedded_env: Settings,
                                               tiny_kitti: Callable, zip_dir: Callable, tmp_path: Path) -> None:
    from server.db.models import Job
    from server.db.session import session_scope
    from server.storage import get_storage
    from worker.context import RunnerContext
    from worker.jobs.base import JobFailed

    source = tiny_kitti(tmp_path / "k", frames=4)
    with open(zip_dir(source, tmp_path / "k.zip"), "rb") as handle:
        clip = api_client.post("/v1/clips", headers=auth_headers, files={"file": ("k.zip", handle)}).json()
    team_id = api_client.get("/v1/team", headers=auth_headers).json()["id"]
    with session_scope() as session:
        job = Job(team_id=team_id, kind="probe", params={})
        session.add(job)
        session.flush()
        job_id = job.id
    ctx = RunnerContext(job_id=job_id, team_id=team_id, workdir=tmp_path / "work", storage=get_storage())
    split = ctx.materialize_clip(clip["id"], tmp_path / "out")
    assert split == tmp_path / "out" / "training"
    seq = kitti.load_sequence(split, "0000", require_labels=True)
    original = kitti.load_sequence(source, "0000")
    assert [p.name for p in seq.image_paths] == [f"{i:06d}.png" for i in range(4)]
    assert seq.image_size == original.image_size
    assert np.allclose(seq.p2, original.p2) and np.allclose(seq.poses, original.poses)
    assert [(o.frame, o.track_id, o.type, o.bbox) for o in seq.labels] == \
        [(o.frame, o.track_id, o.type, o.bbox) for o in original.labels]
    assert (split / "image_02/0000/000003.png").read_bytes() == (source / "training/image_02/0000/000003.png").read_bytes()

    ctx.progress(0.5, "halfway")
    assert api_client.get(f"/v1/jobs/{job_id}", headers=auth_headers).json()["stage"] == "halfway"
    stranger = RunnerContext(job_id=job_id, team_id=team_id + 1000, workdir=tmp_path, storage=get_storage())
    with pytest.raises(JobFailed, match="not found"):
        stranger.materialize_clip(clip["id"], tmp_path / "other")
