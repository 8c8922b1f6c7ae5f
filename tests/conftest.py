"""Fixtures shared by every test area. They use the real services of the machine, never mocks.

Services (PostgreSQL at 127.0.0.1:5432 as user postgres, Redis at 127.0.0.1:6379): when one is
missing its tests are skipped with the reason, unless P3D_REQUIRE_SERVICES=1 (CI), where they fail.

- `embedded_env`: the embedded default in `tmp_path`: a migrated SQLite file (a copy of the
  session's `migrated_sqlite`), local storage, the in-process job runner. Returns the `Settings`.
- `pg_url` (session): a fresh database `p3d_test_<random>` on the local PostgreSQL, migrated to
  head, dropped after the session. `postgres_env`: the settings pointing at it (storage in tmp_path,
  embedded runner), for tests that want the production database; `postgres_module_env`: the same
  for a whole module.
- `redis_url` (session): a Redis URL on db `P3D_TEST_REDIS_DB` (default 11); `celery_queue` is a
  queue name of this session alone, so parallel sessions never take each other's jobs.
- `configure(**env)`: set `P3D_*` variables for one test and reset the cached settings, storage and
  Celery app (use it to switch paths inside a test).
- `api_client`: a FastAPI `TestClient` of the app (lifespan running) on `embedded_env`;
  `team_key` / `auth_headers`: a new team's API key and its `Authorization` header;
  `make_team(name)` makes more teams (returns the key).
- `run_job(client, headers, kind, params, timeout=60)`: submit a job and poll it to a final
  state; returns the job's JSON. `wait_job(client, headers, job_id, timeout=60)`: only the polling.
- `tiny_video(path, frames=6, size=(64, 48))`: writes an mp4 with OpenCV; `tiny_kitti(root, frames=5)`:
  writes a KITTI tracking split (image_02, calib, poses, label_02 of sequence 0000) with
  `model.formats.kitti`, one car per frame moving right; `zip_dir(folder, path)`: zips a folder.
- `webhook_receiver()`: a context manager: a real HTTP server on a free local port that records each POST
  (`Receiver.got`, `.wait(n)`) and answers `Receiver.status`.
"""

from __future__ import annotations

import os
import secrets
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

    from server.config import Settings

PG_ADMIN_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
FINAL = ("succeeded", "failed", "cancelled")


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """The host kind ends every run's log (`-q` too): training tests pass on one kind of CPU and fail on
    another (their kernels differ; bench/runs.md, "A thirty-first run"), and a log should say which ran it."""
    from model.train.synthetic import environment

    env = environment()
    terminalreporter.write_line(f"host: {env['cpu']} ({env['cpu_id']}, cache {env['cpu_cache']}), torch CPU "
                                f"capability {env['torch_cpu_capability']}, {os.cpu_count()} cores")


def service_missing(name: str, error: Exception) -> None:
    """Skip (developer machine without the service) or fail (CI promised it) with a clear reason."""
    message = f"{name} is not reachable ({type(error).__name__}: {error})"
    if os.environ.get("P3D_REQUIRE_SERVICES") == "1":
        pytest.fail(f"{message}; P3D_REQUIRE_SERVICES=1 demands it", pytrace=False)
    pytest.skip(f"{message}; start it or run via .ci/run")


def reset_caches() -> None:
    from server.config import get_settings
    from server.storage import get_storage
    from worker.celery_app import celery_for

    get_settings.cache_clear()
    get_storage.cache_clear()
    celery_for.cache_clear()


@pytest.fixture
def configure(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[..., Settings]]:
    def apply(**env: object) -> Settings:
        for key, value in env.items():
            monkeypatch.setenv(f"P3D_{key.upper()}", str(value))
        reset_caches()
        from server.config import get_settings

        return get_settings()

    for key in list(os.environ):
        if key.startswith("P3D_") and key != "P3D_REQUIRE_SERVICES":
            monkeypatch.delenv(key)
    yield apply
    monkeypatch.undo()
    reset_caches()


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite file migrated to head once per session; each embedded test starts from a copy."""
    from server.db.migrate import upgrade

    path = tmp_path_factory.mktemp("sqlite-template") / "p3dtrack.sqlite"
    upgrade(f"sqlite:///{path}")
    return path


@pytest.fixture
def embedded_env(tmp_path: Path, configure: Callable[..., Settings], migrated_sqlite: Path) -> Settings:
    settings = configure(data_dir=tmp_path / "data", database_url="", broker_url="", embedded_workers=2)
    (tmp_path / "data").mkdir(exist_ok=True)
    shutil.copyfile(migrated_sqlite, tmp_path / "data" / "p3dtrack.sqlite")
    return settings


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    from sqlalchemy import create_engine, text

    admin = create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    name = f"p3d_test_{secrets.token_hex(4)}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except Exception as error:  # noqa: BLE001 (any connection failure means: no PostgreSQL)
        admin.dispose()
        service_missing("PostgreSQL at 127.0.0.1:5432", error)
    url = f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    from server.db.migrate import upgrade
    from server.db.session import engine_for

    upgrade(url)
    yield url
    engine_for(url).dispose()
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


@pytest.fixture
def postgres_env(pg_url: str, tmp_path: Path, configure: Callable[..., Settings]) -> Settings:
    return configure(data_dir=tmp_path / "data", database_url=pg_url, broker_url="", embedded_workers=2)


@pytest.fixture(scope="module")
def postgres_module_env(pg_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Settings]:
    """`postgres_env` kept for a whole module, for tests that share an expensive setup (a stored clip, SfM)."""
    data = tmp_path_factory.mktemp("service")
    patch = pytest.MonkeyPatch()
    for key, value in {"DATABASE_URL": pg_url, "DATA_DIR": data, "STORAGE_DIR": data / "storage", "BROKER_URL": ""}.items():
        patch.setenv(f"P3D_{key}", str(value))
    reset_caches()
    from server.config import get_settings

    yield get_settings()
    patch.undo()
    reset_caches()


@pytest.fixture(scope="session")
def redis_url() -> str:
    import redis

    url = f"redis://127.0.0.1:6379/{os.environ.get('P3D_TEST_REDIS_DB', '11')}"
    try:
        redis.Redis.from_url(url, socket_connect_timeout=2).ping()
    except Exception as error:  # noqa: BLE001 (any failure means: no Redis)
        service_missing("Redis at 127.0.0.1:6379", error)
    return url


@pytest.fixture(scope="session")
def celery_queue(redis_url: str) -> Iterator[str]:
    import redis

    queue = f"p3d_test_{secrets.token_hex(4)}"
    yield queue
    client = redis.Redis.from_url(redis_url)
    client.delete(queue, *client.keys(f"*{queue}*"))
    for tag, message in client.hgetall("unacked").items():  # deliveries a killed test worker left behind
        if queue.encode() in message:
            client.hdel("unacked", tag)
            client.zrem("unacked_index", tag)


@pytest.fixture
def make_team() -> Callable[[str], str]:
    from server.auth import create_team
    from server.db.session import session_scope

    def make(name: str) -> str:
        with session_scope() as session:
            return create_team(session, f"{name}-{secrets.token_hex(3)}")[1]

    return make


@pytest.fixture
def api_client(embedded_env: Settings) -> Iterator[TestClient]:
    from fastapi.testclient import TestClient

    from server.app import create_app

    with TestClient(create_app()) as client:
        yield client


@pytest.fixture
def team_key(api_client: TestClient, make_team: Callable[[str], str]) -> str:
    return make_team("team")


@pytest.fixture
def auth_headers(team_key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {team_key}"}


def wait_for_job(client: TestClient, headers: dict[str, str], job_id: int, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        job = client.get(f"/v1/jobs/{job_id}", headers=headers).json()
        if job["state"] in FINAL:
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {job['state']} after {timeout}s: {job}")
        time.sleep(0.1)


@pytest.fixture
def wait_job() -> Callable[..., dict]:
    return wait_for_job


@pytest.fixture
def run_job() -> Callable[..., dict]:
    def run(client: TestClient, headers: dict[str, str], kind: str, params: dict, timeout: float = 60.0) -> dict:
        response = client.post("/v1/jobs", headers=headers, json={"kind": kind, "params": params})
        assert response.status_code == 201, response.text
        return wait_for_job(client, headers, response.json()["id"], timeout)

    return run


def write_tiny_video(path: Path, frames: int = 6, size: tuple[int, int] = (64, 48)) -> Path:
    import cv2
    import numpy as np

    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, size)
    for i in range(frames):
        image = np.full((size[1], size[0], 3), 20 + 30 * i % 230, np.uint8)
        cv2.rectangle(image, (4 + 3 * i, 8), (20 + 3 * i, 30), (0, 0, 255), -1)
        writer.write(image)
    writer.release()
    return path


def write_tiny_kitti(root: Path, frames: int = 5, size: tuple[int, int] = (96, 64)) -> Path:
    import cv2
    import numpy as np

    from model.formats import kitti

    split = root / "training"
    for sub in ("image_02/0000", "calib", "poses", "label_02"):
        (split / sub).mkdir(parents=True, exist_ok=True)
    p2 = np.array([[80.0, 0, size[0] / 2, 0], [0, 80.0, size[1] / 2, 0], [0, 0, 1, 0]])
    kitti.write_calib(split / "calib" / "0000.txt", p2)
    poses = np.tile(np.eye(4), (frames, 1, 1))
    poses[:, 2, 3] = np.arange(frames) * 0.5
    kitti.write_poses(split / "poses" / "0000.txt", poses)
    objects = []
    for f in range(frames):
        image = np.full((size[1], size[0], 3), 40 + 10 * f, np.uint8)
        x1 = 10.0 + 4 * f
        cv2.rectangle(image, (int(x1), 20), (int(x1) + 20, 40), (200, 50, 50), -1)
        cv2.imwrite(str(split / "image_02" / "0000" / f"{f:06d}.png"), image)
        objects.append(kitti.KittiObject(frame=f, track_id=1, type="Car", bbox=(x1, 20.0, x1 + 20, 40.0),
                                         dims=(1.5, 1.6, 3.9), location=(0.5 * f, 1.6, 12.0), rotation_y=0.1))
    kitti.write_labels(split / "label_02" / "0000.txt", objects)
    return root


def zip_folder(folder: Path, path: Path) -> Path:
    import zipfile

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for file in sorted(p for p in folder.rglob("*") if p.is_file()):
            archive.write(file, file.relative_to(folder).as_posix())
    return path


@pytest.fixture
def tiny_video() -> Callable[..., Path]:
    return write_tiny_video


@pytest.fixture
def tiny_kitti() -> Callable[..., Path]:
    return write_tiny_kitti


@pytest.fixture
def zip_dir() -> Callable[[Path, Path], Path]:
    return zip_folder


@dataclass
class Receiver:
    url: str
    status: int = 200
    got: list[tuple[str, dict[str, str], bytes]] = field(default_factory=list)  # path, headers, body

    def wait(self, count: int, timeout_s: float = 20.0) -> list[tuple[str, dict[str, str], bytes]]:
        deadline = time.monotonic() + timeout_s
        while len(self.got) < count and time.monotonic() < deadline:
            time.sleep(0.05)
        return list(self.got)


@contextmanager
def receive_webhooks() -> Iterator[Receiver]:
    """A real HTTP server on a free local port that records each POST and answers `status`."""
    rx = Receiver("")

    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:
            body = self.rfile.read(int(self.headers["Content-Length"]))
            rx.got.append((self.path, dict(self.headers), body))
            self.send_response(rx.status)
            self.end_headers()
            self.wfile.write(b"no thanks" if rx.status >= 400 else b"ok")

        def log_message(self, *args: object) -> None:
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    rx.url = f"http://127.0.0.1:{server.server_port}"
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield rx
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture
def webhook_receiver() -> Callable[[], AbstractContextManager[Receiver]]:
    return receive_webhooks
