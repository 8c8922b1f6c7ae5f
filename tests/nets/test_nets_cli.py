"""`p3dtrack train` and `p3dtrack infer` end to end on the tiny clip, and their error messages."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from server.cli import app


def test_train_then_infer(tiny_kitti: tuple[Path, Path], tmp_path: Path) -> None:
    root, pseudo = tiny_kitti
    runner = CliRunner()
    done = runner.invoke(app, ["train", str(root), "--seq", "0000", "--pseudo", str(pseudo), "--out",
                               str(tmp_path / "run"), "--tiny", "--stages", "det,3drl", "--set", "max_steps=1"])
    assert done.exit_code == 0, done.output
    assert "2 steps ->" in done.output and (tmp_path / "run" / "model.pt").is_file()
    for source, extra in ((root, ["--seq", "0000"]), (root / "image_02" / "0000", [])):
        out = tmp_path / "dets.jsonl"
        done = runner.invoke(app, ["infer", str(source), *extra, "--checkpoint", str(tmp_path / "run" / "model.pt"),
                                   "--out", str(out), "--threshold", "0", "--features"])
        assert done.exit_code == 0, done.output
        frames = [json.loads(line) for line in out.read_text().splitlines()]
        assert [f["name"] for f in frames] == ["000000", "000001", "000002", "000003"]
        first = frames[0]
        assert len(first["boxes"]) == len(first["centers"]) == len(first["embeddings"]) == len(first["feat3d"]) > 0
        assert len(first["center_errors"]) == len(first["boxes"]) and min(first["center_errors"]) > 0
        assert set(first["classes"]) <= {"Car", "Pedestrian", "Cyclist"}


def test_cli_errors_are_clear(tiny_kitti: tuple[Path, Path], tmp_path: Path) -> None:
    root, _ = tiny_kitti
    runner = CliRunner()
    done = runner.invoke(app, ["train", str(root), "--seq", "0000", "--out", str(tmp_path), "--tiny",
                               "--set", "lr=fast"])
    assert done.exit_code == 2 and "training option lr: expected float, got 'fast'" in done.output
    bad = tmp_path / "pseudo.txt"
    bad.write_text("0 0 1.0 2.0 3.0\n1 0 1.0 oops 3.0\n")
    done = runner.invoke(app, ["train", str(root), "--seq", "0000", "--pseudo", str(bad), "--out", str(tmp_path),
                               "--tiny"])
    assert done.exit_code == 2 and "pseudo.txt:2: field 'y': expected a number" in done.output
    not_a_model = tmp_path / "model.pt"
    not_a_model.write_text("hello")
    done = runner.invoke(app, ["infer", str(root), "--seq", "0000", "--checkpoint", str(not_a_model),
                               "--out", str(tmp_path / "d.jsonl")])
    assert done.exit_code == 2 and "model.pt: not a readable PyTorch checkpoint" in done.output
