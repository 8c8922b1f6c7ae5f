"""The command line (`serve` as one process with its embedded runner, `db`, `team`, `--help`) and the compose file."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import httpx2
import pytest
import yaml
from typer.testing import CliRunner, Result

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-c", "from server.cli import main; main()"]


def _run(args: list[str], env: dict[str, str], check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], env=env, capture_output=True, text=True, timeout=120, check=check)


def _invoke(*args: str, ok: bool = True) -> Result:
    """Run a command in this process (the settings come from `configure`)."""
    from server.cli import app

    result = CliRunner().invoke(app, list(args))
    assert (result.exit_code == 0) == ok, (args, result.output)
    return result


@pytest.fixture
def cli_env(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("P3D_")}
    return {**env, "P3D_DATA_DIR": str(tmp_path / "data")}


def test_help_everywhere(configure: Callable) -> None:
    for args in ([], ["serve"], ["worker"], ["db"], ["db", "upgrade"], ["team"], ["team", "create"], ["team", "key"],
                 ["clip"], ["clip", "add"], ["clip", "export"]):
        assert "Usage" in _invoke(*args, "--help").output, args


def test_db_upgrade_and_teams(configure: Callable, tmp_path: Path) -> None:
    configure(data_dir=tmp_path / "data")
    assert "database at head" in _invoke("db", "upgrade").output
    assert (tmp_path / "data" / "p3dtrack.sqlite").is_file()
    key = _invoke("team", "create", "lab").output.strip()
    assert key.startswith("p3d_") and len(key) > 40
    assert "exists already" in _invoke("team", "create", "lab", ok=False).output
    second = _invoke("team", "key", "lab", "--revoke-others").output.strip()
    assert second != key and "1 key(s)" in _invoke("team", "list").output
    from server.auth import team_for_key
    from server.db.session import session_scope

    with session_scope() as session:
        assert team_for_key(session, key) is None and team_for_key(session, second).name == "lab"
    assert "P3D_BROKER_URL" in _invoke("worker", ok=False).output


def test_clip_add_list_export(configure: Callable, tiny_kitti: Callable, zip_dir: Callable, tmp_path: Path) -> None:
    from model.formats import kitti
    from server.db.migrate import upgrade

    upgrade(configure(data_dir=tmp_path / "data").resolved_database_url)
    _invoke("team", "create", "cli")
    archive = zip_dir(tiny_kitti(tmp_path / "k", frames=3), tmp_path / "k.zip")
    added = _invoke("clip", "add", str(archive), "--team", "cli", "--name", "drive")
    clip_id = added.stdout.strip().splitlines()[-1]
    assert "drive\tkitti\t3 frames\t96x64" in _invoke("clip", "list", "--team", "cli").output
    assert _invoke("clip", "rename", clip_id, "  Harbour drive ", "--team", "cli").stdout.strip() == f"{clip_id}\tHarbour drive"
    assert _invoke("clip", "list", "--team", "cli", "--find", "HARBOUR").stdout.startswith(f"{clip_id}\tHarbour drive\t")
    assert _invoke("clip", "list", "--team", "cli", "--find", "harbour_").stdout == ""  # _ is no wildcard
    assert "no team named 'nobody'" in _invoke("clip", "list", "--team", "nobody", ok=False).output
    _invoke("team", "create", "cli-other")
    assert f"team 'cli-other' has no clip {clip_id}" in " ".join(
        _invoke("clip", "rename", clip_id, "x", "--team", "cli-other", ok=False).output.split())
    assert "at least 1 character" in _invoke("clip", "rename", clip_id, "   ", "--team", "cli", ok=False).output
    split = Path(_invoke("clip", "export", clip_id, "--out", str(tmp_path / "out")).stdout.strip())
    assert len(kitti.load_sequence(split, "0000").labels) == 3
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    failed = _invoke("clip", "add", str(tmp_path / "bad.mp4"), "--team", "cli", ok=False)
    assert "bad.mp4" in failed.output and "not a video" in failed.output


def _video_frames(path: Path) -> list:
    import cv2

    capture = cv2.VideoCapture(str(path))
    frames = [image for ok, image in iter(capture.read, (False, None)) if ok]
    capture.release()
    return frames


def test_render_draws_a_kitti_folder_and_a_stored_run(configure: Callable, tiny_kitti: Callable, zip_dir: Callable,
                                                      tmp_path: Path) -> None:
    from server.db.migrate import upgrade
    from server.db.models import Clip, TrackBox, TrackRun
    from server.db.session import session_scope

    upgrade(configure(data_dir=tmp_path / "data").resolved_database_url)
    root = tiny_kitti(tmp_path / "k", frames=3)
    _invoke("render", str(root), "--out", str(tmp_path / "labels.webm"))  # the folder's own labels
    assert [f.shape for f in _video_frames(tmp_path / "labels.webm")] == [(64, 96, 3)] * 3
    (tmp_path / "mot.txt").write_text("1,5,10,20,20,20,0.9,-1,-1,-1\n3,5,12,20,20,20,0.9,-1,-1,-1\n")
    _invoke("render", str(root), "--tracks", str(tmp_path / "mot.txt"), "--out", str(tmp_path / "mot.webm"),
            "--scale", "0.5")
    assert [f.shape for f in _video_frames(tmp_path / "mot.webm")] == [(32, 48, 3)] * 3
    (tmp_path / "far.txt").write_text("9,5,10,20,20,20,0.9,-1,-1,-1\n")
    failed = _invoke("render", str(root), "--tracks", str(tmp_path / "far.txt"), "--out", str(tmp_path / "x.webm"), ok=False)
    assert "far.txt:1" in failed.output and "frame 9 is outside the clip" in failed.output

    _invoke("team", "create", "render")
    archive = zip_dir(root, tmp_path / "k.zip")
    clip_id = int(_invoke("clip", "add", str(archive), "--team", "render").stdout.strip().splitlines()[-1])
    with session_scope() as session:
        run = TrackRun(team_id=session.get(Clip, clip_id).team_id, clip_id=clip_id, source="upload", config={})
        session.add(run)
        session.flush()
        session.add(TrackBox(run_id=run.id, frame=1, track_id=4, cls="Car", score=0.9, x1=10, y1=20, x2=40, y2=50))
        run_id = run.id
    _invoke("render", f"run:{run_id}", "--out", str(tmp_path / "run.webm"))
    assert len(_video_frames(tmp_path / "run.webm")) == 3
    assert "no run 999" in _invoke("render", "run:999", "--out", str(tmp_path / "y.webm"), ok=False).output
    assert "not a .webm file" in _invoke("render", str(root), "--out", str(tmp_path / "v.mp4"), ok=False).output


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_serve_is_one_process_with_api_and_jobs(cli_env: dict[str, str], tiny_video: Callable, tmp_path: Path) -> None:
    port = _free_port()
    log = tmp_path / "serve.log"
    with log.open("wb") as out:
        server = subprocess.Popen([*CLI, "serve", "--port", str(port), "--workers", "1"], env=cli_env, stdout=out,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 90
        while True:
            assert server.poll() is None, log.read_text()
            try:
                if httpx2.get(f"{base}/health").status_code == 200:
                    break
            except httpx2.TransportError:
                pass
            assert time.monotonic() < deadline, log.read_text()
            time.sleep(0.3)
        headers = {"Authorization": f"Bearer {_run(['team', 'create', 'served'], cli_env).stdout.strip()}"}
        with open(tiny_video(tmp_path / "v.mp4", frames=3), "rb") as handle:
            clip = httpx2.post(f"{base}/v1/clips", headers=headers, files={"file": ("v.mp4", handle)}).json()
        job = httpx2.post(f"{base}/v1/jobs", headers=headers, json={"kind": "probe", "params": {"clip_id": clip["id"]}})
        job_id = job.json()["id"]
        while (state := httpx2.get(f"{base}/v1/jobs/{job_id}", headers=headers).json()["state"]) in ("queued", "running"):
            assert time.monotonic() < deadline + 60
            time.sleep(0.2)
        assert state == "succeeded"
        assert httpx2.get(f"{base}/openapi.json").json()["info"]["title"] == "P3DTrack service"
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(30)


def test_demo_runs_the_loop_and_keeps_its_files_beside_its_database(cli_env: dict[str, str], tmp_path: Path) -> None:
    """The README's first command, at a few steps: its clips, API key and 3D scene go under P3D_DATA_DIR,
    not under the folder it was started from (a second data dir would overwrite the first one's key)."""
    started_in = tmp_path / "elsewhere"
    started_in.mkdir()
    done = subprocess.run([*CLI, "demo", "--train-clips", "1", "--frames", "12", "--steps", "2"], env=cli_env,
                          cwd=started_in, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Held-out clip" in done.stdout and "depth_abs_rel" in done.stdout
    workdir = Path(cli_env["P3D_DATA_DIR"]) / "demo"
    key = (workdir / "api-key.txt").read_text().strip()
    assert key.startswith("p3d_") and (workdir / "run1-3d.html").is_file()
    assert list(started_in.iterdir()) == []


def test_compose_file_describes_the_distributed_shape() -> None:
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"api", "worker", "postgres", "redis", "minio", "migrate"} <= set(services)
    assert services["worker"]["command"][:2] == ["p3dtrack", "worker"] and "replicas" in services["worker"]["deploy"]
    env = services["api"]["environment"]
    assert env["P3D_DATABASE_URL"].startswith("postgresql+psycopg://") and env["P3D_BROKER_URL"].startswith("redis://")
    assert env["P3D_STORAGE_BACKEND"] == "s3" and services["worker"]["environment"] == env
    assert (ROOT / "Dockerfile").read_text().count("p3dtrack") >= 2


def compose_command() -> list[str] | None:
    """`docker compose` (the v2 plugin) where the client has it, else Debian's standalone `docker-compose`."""
    docker = shutil.which("docker")
    if docker and subprocess.run([docker, "compose", "version"], capture_output=True, check=False).returncode == 0:
        return [docker, "compose"]
    standalone = shutil.which("docker-compose")
    return [standalone] if standalone else None


def test_docker_compose_config_parses() -> None:
    command = compose_command()
    if command is None:
        pytest.skip("neither `docker compose` nor `docker-compose` is installed (`make tools` installs the latter)")
    done = subprocess.run([*command, "-f", str(ROOT / "docker-compose.yml"), "config", "-q"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
