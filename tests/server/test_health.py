"""`/health` (the process serves) and `/health/ready` (it reaches its database, storage, broker and the
streams' Redis), on the embedded default, on PostgreSQL with a real Redis, and with both unreachable."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fastapi.testclient import TestClient

from server.config import Settings


def _ready(expected_code: int) -> dict:
    from server.app import create_app

    with TestClient(create_app(run_embedded_worker=False)) as client:
        assert client.get("/health").json() == {"status": "ok"}
        response = client.get("/health/ready")
    assert response.status_code == expected_code, response.text
    return response.json()


def test_ready_on_the_embedded_default(embedded_env: Settings) -> None:
    assert _ready(200) == {"status": "ok", "database": "ok", "storage": "ok", "broker": "embedded",
                           "streams": "embedded"}


def test_ready_on_postgresql_with_redis(pg_url: str, redis_url: str, configure: Callable[..., Settings],
                                        tmp_path: Path) -> None:
    configure(data_dir=tmp_path / "data", database_url=pg_url, broker_url=redis_url)
    assert _ready(200) == {"status": "ok", "database": "ok", "storage": "ok", "broker": "ok", "streams": "ok"}


def test_unready_names_what_it_cannot_reach(configure: Callable[..., Settings], tmp_path: Path) -> None:
    configure(data_dir=tmp_path / "data", database_url="postgresql+psycopg://postgres@127.0.0.1:5432/p3d_no_such_db",
              broker_url="redis://127.0.0.1:1/0")
    states = _ready(503)
    assert states["status"] == "unavailable" and states["storage"] == "ok"
    assert states["database"].startswith("error") and "p3d_no_such_db" in states["database"]
    assert states["broker"].startswith("error") and states["streams"].startswith("error")
