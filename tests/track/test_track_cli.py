"""`p3dtrack track-dets` and `p3dtrack eval` end to end, and clear errors for malformed detection files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from model.formats.errors import FormatError
from model.formats.kitti import read_labels, write_poses
from model.track.io import read_dets_csv
from server.cli import app

HEADER = "frame,x1,y1,x2,y2,score,X,Y,Z,e0,e1\n"


def write_dets(path: Path, frames: int = 8) -> Path:
    rows = [f"{f},{100 + 5 * f},100,{160 + 5 * f},160,0.9,{-2 + 0.1 * f},0.5,15,1,0\n" for f in range(frames)]
    path.write_text(HEADER + "".join(rows))
    return path


@pytest.mark.parametrize(("body", "where"), [
    ("frame,x1,y1,x2,score\n", "dets.csv:1: header must start with"),
    (HEADER + "0,1,2,30,40,0.9,0,0,10,1\n", "dets.csv:2: expected 11 columns, got 10"),
    (HEADER + "0,1,2,30,40,0.9,0,0,10,1,0\n1,1,2,abc,40,0.9,0,0,10,1,0\n", "dets.csv:3: field 'x2': expected a number"),
    (HEADER + "0,50,2,30,40,0.9,0,0,10,1,0\n", "dets.csv:2: field 'x2'"),
    (HEADER + "0.5,1,2,30,40,0.9,0,0,10,1,0\n", "dets.csv:2: field 'frame'"),
    (HEADER + "0,1,2,30,40,0.9,0,0,-3,1,0\n", "dets.csv:2: field 'Z': Z must be positive"),
    ("frame,x1,y1,x2,y2,score,X,Y\n", "dets.csv:1: field 'X'"),
    ("frame,x1,y1,x2,y2,score,e0,e2\n", "dets.csv:1: field 'e2'"),
    ("frame,x1,y1,x2,y2,score,class\n0,1,2,3,4,0.9,\n", "dets.csv:2: field 'class'"),
    ("frame,x1,y1,x2,y2,score,class\n0,1,2,3,4,0.9\n", "dets.csv:2"),
    (HEADER, "no detections"),
])
def test_malformed_detection_files_name_line_and_field(tmp_path: Path, body: str, where: str):
    path = tmp_path / "dets.csv"
    path.write_text(body)
    with pytest.raises(FormatError) as info:
        read_dets_csv(path)
    assert where in str(info.value)


def test_track_dets_writes_kitti_and_mot(tmp_path: Path):
    dets = write_dets(tmp_path / "dets.csv")
    by_frame, frames, _ = read_dets_csv(dets)
    assert frames == 8 and by_frame[3].centers.shape == (1, 3) and by_frame[3].embeddings.shape == (1, 2)
    poses = np.tile(np.eye(4), (8, 1, 1))
    write_poses(tmp_path / "poses.txt", poses)
    runner = CliRunner()
    out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "out.txt"), "--format",
                              "kitti", "--poses", str(tmp_path / "poses.txt"), "--config", "kitti"])
    assert out.exit_code == 0, out.output
    rows = read_labels(tmp_path / "out.txt", with_score=True)
    assert [r.frame for r in rows] == list(range(8)) and {r.track_id for r in rows} == {1}
    assert (tmp_path / "out.txt").read_text().split()[:17] == \
        ["0", "1", "Car", "0.00", "0", "-10.000000", "100.00", "100.00", "160.00", "160.00", "-1.000000", "-1.000000", "-1.000000", "-1000.000000", "-1000.000000", "-1000.000000", "-10.000000"]
    out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "out_mot.txt"),
                              "--format", "mot", "--set", "min_hits=1", "--ablation", "baseline"])
    assert out.exit_code == 0, out.output
    first = (tmp_path / "out_mot.txt").read_text().splitlines()[0].split(",")
    assert first[:6] == ["1", "1", "100.00", "100.00", "60.00", "60.00"]

    res_dir, gt_dir = tmp_path / "res", tmp_path / "gt"
    res_dir.mkdir()
    gt_dir.mkdir()
    (res_dir / "0000.txt").write_text((tmp_path / "out.txt").read_text())
    (gt_dir / "0000.txt").write_text("".join(
        f"{f} 3 Car 0 0 -10 {100 + 5 * f} 100 {160 + 5 * f} 160 1.5 1.6 3.9 0 1 15 0\n" for f in range(8)))
    out = runner.invoke(app, ["eval", "--gt", str(gt_dir), "--res", str(res_dir), "--protocol", "kitti",
                              "--json", str(tmp_path / "scores.json")])
    assert out.exit_code == 0, out.output
    assert "COMBINED" in out.output and "IDSW_reborn" in out.output
    scores = json.loads((tmp_path / "scores.json").read_text())["tracking"]["COMBINED"]
    assert scores["HOTA"] == pytest.approx(1.0) and scores["MOTA"] == 1.0 and scores["IDSW"] == 0
    assert scores["IDSW_reborn"] == scores["IDSW_swapped"] == 0

    out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "res.json"), "--format",
                              "json", "--config", "kitti"])
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["eval", "--gt", str(gt_dir / "0000.txt"), "--res", str(tmp_path / "res.json"),
                              "--poses", str(tmp_path / "poses.txt"), "--json", str(tmp_path / "scores.json")])
    assert out.exit_code == 0, out.output
    report = json.loads((tmp_path / "scores.json").read_text())
    assert report["tracking"]["COMBINED"]["HOTA"] == pytest.approx(1.0)
    depth = report["depth"]["res"]
    assert depth["all"]["count"] == 8 and depth["all"]["abs_rel"] < 1e-3
    assert depth["static"]["count"] == 8 and depth["moving"]["count"] == 0 and depth["moving"]["abs_rel"] is None
    assert depth["untruncated"]["count"] == 8 and depth["truncated"]["count"] == 0


def test_track_dets_reports_bad_input_and_exits_2(tmp_path: Path):
    bad = tmp_path / "dets.csv"
    bad.write_text(HEADER + "0,1,2,30,40,high,0,0,10,1,0\n")
    out = CliRunner().invoke(app, ["track-dets", "--dets", str(bad), "--out", str(tmp_path / "o.txt")])
    assert out.exit_code == 2 and "dets.csv:2: field 'score'" in out.output
    assert not (tmp_path / "o.txt").exists()
    dets = write_dets(tmp_path / "ok.csv")
    write_poses(tmp_path / "poses.txt", np.tile(np.eye(4), (3, 1, 1)))
    out = CliRunner().invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "o.txt"),
                                   "--poses", str(tmp_path / "poses.txt")])
    assert out.exit_code == 2 and "no pose" in out.output
    out = CliRunner().invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "o.txt"),
                                   "--set", "alhpa=0.2"])
    assert out.exit_code == 2 and "alhpa" in out.output



@pytest.mark.parametrize(("protocol", "gt", "res", "where"), [
    ("kitti", "0 3 Car 0 0 -10 1 1 50 50 1.5 1.6 3.9 0 1 15 0\n", "0 1 Car 0 0 -10 1 1 50 x 1 1 1 0 0 10 0 0.9\n",
     "res.txt:1: field 'y2': expected a number, got 'x'"),
    ("kitti", "0 3 Car 0 0 -10 1 1 50 50 1.5 1.6 3.9 0 1 15 0\nI 3 Car 0 0 -10 1 1 50 50 1.5 1.6 3.9 0 1 15 0\n",
     "0 1 Car 0 0 -10 1 1 50 50 1 1 1 0 0 10 0 0.9\n", "gt.txt:2: field 'frame'"),
    ("mot", "1,1,10,10,40,40,1\n", "1,1,10,10,40,40\n1,2,10,ten,40,40\n", "res.txt:2: field 'y'"),
])
def test_eval_names_the_file_line_and_field_of_a_bad_row(tmp_path: Path, protocol: str, gt: str, res: str, where: str):
    (tmp_path / "gt.txt").write_text(gt)
    (tmp_path / "res.txt").write_text(res)
    out = CliRunner().invoke(app, ["eval", "--gt", str(tmp_path / "gt.txt"), "--res", str(tmp_path / "res.txt"),
                                   "--protocol", protocol])
    assert out.exit_code == 2 and where in out.output, out.output

def test_track_dets_fills_gaps_and_marks_them(tmp_path: Path):
    dets = write_dets(tmp_path / "dets.csv", frames=10)
    lines = dets.read_text().splitlines(keepends=True)
    dets.write_text("".join(line for line in lines if not line.startswith(("5,", "6,"))))  # missed in frames 5-6
    runner = CliRunner()
    for gaps, frames in ((0, [0, 1, 2, 3, 4, 7, 8, 9]), (2, list(range(10)))):
        out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "res.json"),
                                  "--format", "json", "--config", "kitti", "--fill-gaps", str(gaps)])
        assert out.exit_code == 0, out.output
        rows = json.loads((tmp_path / "res.json").read_text())
        assert [r["frame"] for r in rows] == frames and {r["track_id"] for r in rows} == {1}
        assert [r["frame"] for r in rows if r["interpolated"]] == ([5, 6] if gaps else [])
    assert "(2 filled in gaps)" in out.output
    assert rows[5]["box"] == pytest.approx([125.0, 100.0, 185.0, 160.0])
    assert rows[5]["center_cam"] == pytest.approx([-1.5, 0.5, 15.0], abs=0.05)
    out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "o.json"), "--fill-gaps", "-1"])
    assert out.exit_code == 2 and "--fill-gaps" in out.output


def test_track_dets_backfills_a_tracks_first_frames(tmp_path: Path):
    dets = write_dets(tmp_path / "dets.csv", frames=10)
    lines = dets.read_text().splitlines(keepends=True)
    dets.write_text("".join(line for line in lines if not line.startswith(("0,", "1,"))))  # the car comes in frame 2
    runner = CliRunner()
    for flag, first in (([], 4), (["--backfill"], 2)):  # min_hits 3: confirmed at its third match, frame 4
        out = runner.invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "res.json"),
                                  "--format", "json", "--config", "kitti", *flag])
        assert out.exit_code == 0, out.output
        rows = json.loads((tmp_path / "res.json").read_text())
        assert [r["frame"] for r in rows] == list(range(first, 10)) and not any(r["interpolated"] for r in rows)
    assert rows[0]["box"] == [110.0, 100.0, 170.0, 160.0]


def test_track_dets_names_tracks_by_the_class_column(tmp_path: Path):
    """A detector's class names its tracks (in KITTI and JSON results); the class is not matched on."""
    dets = tmp_path / "dets.csv"
    dets.write_text("frame,x1,y1,x2,y2,score,class\n" + "".join(
        f"{f},{100 + 5 * f},100,{160 + 5 * f},160,0.9,Pedestrian\n{f},400,90,440,200,0.8,Cyclist\n" for f in range(6)))
    read = read_dets_csv(dets)
    assert read.class_names == {0: "Pedestrian", 1: "Cyclist"} and read.by_frame[2].classes.tolist() == [0, 1]
    out = CliRunner().invoke(app, ["track-dets", "--dets", str(dets), "--out", str(tmp_path / "out.txt"), "--format", "kitti"])
    assert out.exit_code == 0, out.output
    named = {(r.track_id, r.type) for r in read_labels(tmp_path / "out.txt", with_score=True)}
    assert {cls for _, cls in named} == {"Pedestrian", "Cyclist"} and len(named) == 2


@pytest.mark.parametrize("protocol", ["kitti", "mot"])
def test_eval_writes_where_a_result_errs(tmp_path: Path, protocol: str):
    """`p3dtrack eval --errors`: the frames where a result misses the car (3), switches its id (4) and adds a
    box on nothing (5), named by their tracks, counted as the evaluation counts FN, FP and IDSW."""
    def line(frame: int, track_id: int, x1: float, y1: float, x2: float, y2: float) -> str:
        if protocol == "kitti":
            return f"{frame} {track_id} Car 0 0 -10 {x1} {y1} {x2} {y2} 1.5 1.6 3.9 0 1 15 0 0.9\n"
        return f"{frame + 1},{track_id},{x1},{y1},{x2 - x1},{y2 - y1},1,-1,-1,-1\n"

    gt, res = tmp_path / "gt.txt", tmp_path / "res.txt"
    car = {f: (100 + 5 * f, 100, 160 + 5 * f, 160) for f in range(8)}
    gt.write_text("".join(line(f, 3, *car[f]) for f in range(8)))
    res.write_text("".join(line(f, 1 if f < 4 else 2, *car[f]) for f in range(8) if f != 3) + line(5, 9, 400, 50, 450, 120))
    out = CliRunner().invoke(app, ["eval", "--gt", str(gt), "--res", str(res), "--protocol", protocol, "--errors",
                                   str(tmp_path / "errors.json"), "--json", str(tmp_path / "scores.json")])
    assert out.exit_code == 0, out.output
    (name, errors), = json.loads((tmp_path / "errors.json").read_text()).items()
    scores = json.loads((tmp_path / "scores.json").read_text())["tracking"][name]
    assert errors["counts"] == {"FN": scores["FN"], "FP": scores["FP"], "IDSW": scores["IDSW"]} == {"FN": 1, "FP": 1, "IDSW": 1}
    assert [(f["frame"], [m["track_id"] for m in f["misses"]], [s["track_id"] for s in f["switches"]],
             [p["track_id"] for p in f["false_positives"]]) for f in errors["frames"]] == [(3, [3], [], []), (4, [], [2], []),
                                                                                            (5, [], [], [9])]
    assert "1 FN / 1 FP / 1 IDSW" in out.output
