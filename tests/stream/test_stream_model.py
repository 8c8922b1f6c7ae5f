"""Model mode: JPEG/PNG frames through a (tiny, random) P3DTrack model on the stream worker, and the
`p3dtrack stream` client."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from model.formats.errors import FormatError
from server.api.schemas_streams import FLAG_JSON, encode_frame
from server.cli import app as cli
from tests.stream.helpers import answers, connect, frames_answered, rows

SIZE = (96, 128)  # height, width


def _png(frame: int) -> bytes:
    image = np.full((*SIZE, 3), 60, np.uint8)
    cv2.rectangle(image, (10 + 4 * frame, 30), (40 + 4 * frame, 70), (220, 40, 40), -1)
    return cv2.imencode(".png", image)[1].tobytes()


def test_image_frames_are_tracked_and_bad_images_are_reported(service, model_version, run) -> None:
    torch.set_num_threads(1)
    intrinsics = {"fx": 100.0, "fy": 100.0, "cx": 64.0, "cy": 48.0, "width": SIZE[1], "height": SIZE[0]}

    async def main() -> tuple[list[dict], str]:
        client = await connect(service.url, service.key, model_version=model_version, intrinsics=intrinsics,
                               queue_size=16)
        await client.send_image(0, 0.0, _png(0))
        await client.send_image(1, 0.1, b"\x89PNG garbage")
        await client.send_image(2, 0.2, cv2.imencode(".jpg", np.zeros((10, 10, 3), np.uint8))[1].tobytes())
        await client.send_detections(3, 0.3, rows(3, 1))
        pose = np.eye(4)
        pose[:3, 3] = (1.0, 0.0, 2.0)
        for f in (4, 5):
            await client.send_image(f, f / 10, _png(f), pose)
        await client.end()
        messages = await answers(client)
        try:
            await connect(service.url, service.other_key, model_version=model_version)
        except ConnectionRefusedError as error:
            return messages, str(error)
        return messages, ""

    messages, other_team = run(main())
    tracks = [m for m in messages if m["type"] == "tracks"]
    errors = {m["frame"]: m["code"] for m in messages if m["type"] == "error"}
    assert [m["frame"] for m in tracks] == [0, 4, 5]
    assert errors == {1: "undecodable_image", 2: "undecodable_image", 3: "bad_message"}
    assert all(m["processing_ms"] > 0 for m in tracks)
    with_world = [t for m in tracks[1:] for t in m["tracks"]]
    assert all(t["center_world"] is not None and t["center_cam"] is not None for t in with_world)
    assert other_team.startswith("unknown_model")


def test_image_frames_may_not_claim_internal_header_flags(service, model_version, run) -> None:
    """Only the pose flag is the client's to set: a frame claiming the internal JSON flag is a bad header."""
    torch.set_num_threads(1)
    intrinsics = {"fx": 100.0, "fy": 100.0, "cx": 64.0, "cy": 48.0, "width": SIZE[1], "height": SIZE[0]}

    async def main() -> list[dict]:
        client = await connect(service.url, service.key, model_version=model_version, intrinsics=intrinsics)
        body = json.dumps({"type": "frame", "frame": 0, "detections": rows(0, 1)}).encode()
        await client.ws.send(encode_frame(0, 0.0, body, flags=FLAG_JSON))
        await client.send_image(1, 0.1, _png(1))
        await client.end()
        return await answers(client)

    messages = run(main())
    assert [(m["type"], m.get("code"), m.get("frame")) for m in messages if m["type"] in ("error", "tracks")] == [
        ("error", "bad_header", 0), ("tracks", None, 1)]


def test_the_cli_streams_a_dets_csv_and_prints_tracks(service, tmp_path) -> None:
    lines = ["frame,x1,y1,x2,y2,score,X,Y,Z"]
    for f in range(6):
        lines += [",".join(str(v) for v in [f, *row]) for row in rows(f, 2)]
    dets = tmp_path / "dets.csv"
    dets.write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(cli, ["stream", str(dets), "--url", service.url, "--key", service.key])
    assert result.exit_code == 0, result.output
    printed = [line for line in result.stdout.splitlines() if line.startswith("frame")]
    assert len(printed) == 6 and all("[1 2]" in line for line in printed)
    stats = json.loads(result.stdout.splitlines()[-1])
    assert stats["frames"] == 6 and stats["dropped"] == 0 and stats["p50_ms"] > 0
    refused = CliRunner().invoke(cli, ["stream", str(dets), "--url", service.url, "--key", "p3d_no_key"])
    assert refused.exit_code != 0 and "unauthorized" in refused.output


def test_a_dets_csv_class_column_names_the_saved_runs_tracks(service, tmp_path) -> None:
    """`class` names travel as indices with the start message's `classes`, and name the saved run's boxes;
    a stream's class that is not an index is refused with its frame, row and column."""
    from sqlalchemy import func, select

    from server.api.schemas_streams import DetectionsMessage
    from server.db.models import TrackBox, TrackRun
    from server.db.session import session_scope
    from worker.stream import detection_columns, parse_detections

    lines = ["frame,x1,y1,x2,y2,score,class,X,Y,Z"]
    for f in range(6):
        lines += [",".join(str(v) for v in [f, *row[:5], name, *row[5:]]) for row, name in zip(rows(f, 2), ("Van", "Cyclist"))]
    dets = tmp_path / "dets.csv"
    dets.write_text("\n".join(lines) + "\n")
    result = CliRunner().invoke(cli, ["stream", str(dets), "--url", service.url, "--key", service.key, "--save"])
    assert result.exit_code == 0, result.output
    with session_scope() as session:
        run_id = session.scalar(select(func.max(TrackRun.id)).where(TrackRun.source == "stream"))
        named = dict(session.execute(select(TrackBox.track_id, TrackBox.cls).where(TrackBox.run_id == run_id).distinct()).all())
    assert named == {1: "Van", 2: "Cyclist"}
    twice = CliRunner().invoke(cli, ["stream", str(dets), "--url", service.url, "--key", service.key, "--classes", "Car"])
    assert twice.exit_code != 0 and "drop --classes" in twice.output
    columns = ["x1", "y1", "x2", "y2", "score", "class"]
    message = DetectionsMessage(type="frame", frame=3, detections=[[1, 2, 3, 4, 0.9, 0], [1, 2, 3, 4, 0.9, 1.5]])
    with pytest.raises(FormatError, match="frame 3:2: field 'class': class must be a class index"):
        parse_detections(message, columns, detection_columns(columns))


def test_the_cli_resumes_an_interrupted_stream(service, tmp_path, run) -> None:
    lines = ["frame,x1,y1,x2,y2,score,X,Y,Z"]
    for f in range(6):
        lines += [",".join(str(v) for v in [f, *row]) for row in rows(f, 2)]
    dets = tmp_path / "dets.csv"
    dets.write_text("\n".join(lines) + "\n")

    async def interrupted() -> str:
        client = await connect(service.url, service.key)
        await frames_answered(client, range(3), 2)
        await client.close()
        return client.started["resume_token"]

    token = run(interrupted())
    for _ in range(100):  # the server notices the disconnect
        if not service.redis.keys(f"{service.prefix}stream:*:attached"):
            break
        time.sleep(0.05)
    result = CliRunner().invoke(cli, ["stream", str(dets), "--url", service.url, "--key", service.key,
                                      "--resume", token])
    assert result.exit_code == 0, result.output
    printed = [line.split()[1] for line in result.stdout.splitlines() if line.startswith("frame")]
    assert printed == ["3", "4", "5"] and all("[1 2]" in line for line in result.stdout.splitlines()[:3])


@pytest.mark.parametrize("kind", ["folder", "video"])
def test_the_cli_streams_frames_through_a_model(service, model_version, tmp_path, tiny_video, kind) -> None:
    torch.set_num_threads(1)
    if kind == "folder":
        source = tmp_path / "frames"
        source.mkdir()
        for f in range(3):
            (source / f"{f:06d}.png").write_bytes(_png(f))
    else:
        source = tiny_video(tmp_path / "clip.mp4", frames=3)
    result = CliRunner().invoke(cli, ["stream", str(source), "--url", service.url, "--key", service.key,
                                      "--model-version", str(model_version), "--quiet"])
    assert result.exit_code == 0, result.output
    stats = json.loads(result.stdout.splitlines()[-1])
    assert stats["frames"] == 3 and stats["errors"] == 0 and stats["dropped"] == 0
    no_model = CliRunner().invoke(cli, ["stream", str(source), "--url", service.url, "--key", service.key])
    assert no_model.exit_code != 0 and "--model-version" in no_model.output


def test_the_cli_names_the_line_of_a_bad_dets_csv(tmp_path) -> None:
    dets = tmp_path / "dets.csv"
    dets.write_text("frame,x1,y1,x2,y2,score\n0,1,2,3,4,0.9\n1,5,6,x,8,0.9\n")
    result = CliRunner().invoke(cli, ["stream", str(dets), "--key", "p3d_unused"])
    assert result.exit_code != 0 and "dets.csv:3" in result.output and "x2" in result.output
