"""Metric wrappers against the libraries' own reference data, and the KITTI protocol's ignore rules."""

from __future__ import annotations

from pathlib import Path

import motmetrics
import numpy as np
import pytest

from model.formats.kitti import KittiObject, write_labels
from model.metrics.evaluate import evaluate
from model.metrics.protocols import SequenceFiles

MOTMETRICS_DATA = Path(motmetrics.__file__).parent / "data"
# motmetrics' own expected values (motmetrics/tests/test_metrics.py::test_motchallenge_files):
# IDF1 IDP IDR Rcll Prcn GT MT PT ML FP FN IDSW Frag MOTA MOTP
EXPECTED = {
    "TUD-Campus": [0.557659, 0.729730, 0.451253, 0.582173, 0.941441, 8, 1, 6, 1, 13, 150, 7, 7, 0.526462, 0.277201],
    "TUD-Stadtmitte": [0.644619, 0.819760, 0.531142, 0.608997, 0.939920, 10, 5, 4, 1, 45, 452, 7, 6, 0.564014,
                       0.345904],
    "COMBINED": [0.624296, 0.799176, 0.512211, 0.602640, 0.940268, 18, 6, 10, 2, 58, 602, 14, 13, 0.555116, 0.330177],
}
COLUMNS = ["IDF1", "IDP", "IDR", "Rcll", "Prcn", "GT", "MT", "PT", "ML", "FP", "FN", "IDSW", "Frag", "MOTA", "MOTP"]


def tud_sequences() -> list[SequenceFiles]:
    seqs = []
    for name in ("TUD-Campus", "TUD-Stadtmitte"):
        gt = MOTMETRICS_DATA / name / "gt.txt"
        frames = max(int(line.split(",")[0]) for line in gt.read_text().splitlines())
        seqs.append(SequenceFiles(name, gt, MOTMETRICS_DATA / name / "test.txt", frames))
    return seqs


def test_clear_mot_and_idf1_reproduce_motmetrics_expected_values():
    scores = evaluate(tud_sequences(), "mot")
    for name, expected in EXPECTED.items():
        np.testing.assert_allclose([scores[name][c] for c in COLUMNS], expected, atol=1e-3, err_msg=name)


def test_hota_agrees_with_trackevals_own_evaluator(tmp_path: Path):
    import trackeval

    seqs = tud_sequences()
    for seq in seqs:
        (tmp_path / "gt" / seq.name / "gt").mkdir(parents=True)
        (tmp_path / "gt" / seq.name / "gt" / "gt.txt").write_text(seq.gt.read_text())
        (tmp_path / "trk" / "t" / "data").mkdir(parents=True, exist_ok=True)
        (tmp_path / "trk" / "t" / "data" / f"{seq.name}.txt").write_text(seq.result.read_text())
    config = {"GT_FOLDER": str(tmp_path / "gt"), "TRACKERS_FOLDER": str(tmp_path / "trk"), "BENCHMARK": "MOT15",
              "SKIP_SPLIT_FOL": True, "SEQ_INFO": {s.name: s.num_frames for s in seqs}, "PRINT_CONFIG": False}
    evaluator = trackeval.Evaluator({"PRINT_RESULTS": False, "PRINT_CONFIG": False, "OUTPUT_SUMMARY": False,
                                     "OUTPUT_DETAILED": False, "PLOT_CURVES": False, "TIME_PROGRESS": False})
    results, _ = evaluator.evaluate([trackeval.datasets.MotChallenge2DBox(config)], [trackeval.metrics.HOTA()])
    reference = results["MotChallenge2DBox"]["t"]
    ours = evaluate(seqs, "mot")
    for name in ("TUD-Campus", "TUD-Stadtmitte", "COMBINED"):
        ref = reference["COMBINED_SEQ" if name == "COMBINED" else name]["pedestrian"]["HOTA"]
        for field in ("HOTA", "DetA", "AssA", "LocA"):
            assert ours[name][field] == pytest.approx(float(np.mean(ref[field])), abs=1e-9), (name, field)
    assert 0.3 < ours["COMBINED"]["HOTA"] < 0.5


def car(frame: int, tid: int, box, kind: str = "Car", occluded: int = 0) -> KittiObject:
    return KittiObject(frame, tid, kind, box, 0.0, occluded)


def test_kitti_protocol_ignores_dontcare_regions_and_vans(tmp_path: Path):
    gt, res = [], []
    for f in range(5):
        gt += [car(f, 0, (100, 100, 200, 200)), car(f, 1, (400, 100, 500, 200), "Van"),
               car(f, -1, (700, 100, 900, 250), "DontCare")]
        res += [car(f, 5, (101, 100, 201, 200)), car(f, 6, (400, 100, 500, 200)), car(f, 7, (720, 110, 880, 240)),
                car(f, 8, (1000, 100, 1100, 200))]  # only the last is a false positive
    for obj in res:
        obj.score = 0.9
    write_labels(tmp_path / "gt.txt", gt)
    write_labels(tmp_path / "res.txt", res)
    scores = evaluate([SequenceFiles("0000", tmp_path / "gt.txt", tmp_path / "res.txt", 5)], "kitti", "car")
    combined = scores["COMBINED"]
    assert combined["FP"] == 5 and combined["FN"] == 0 and combined["IDSW"] == 0
    assert combined["MOTA"] == pytest.approx(0.0)


def test_malformed_result_files_name_the_line(tmp_path: Path):
    from model.formats.errors import FormatError

    write_labels(tmp_path / "gt.txt", [car(0, 0, (1, 1, 50, 50))])
    (tmp_path / "res.txt").write_text("0 1 Car 0 0 -10 1 1 50 50\n")
    with pytest.raises(FormatError, match=r"res.txt:1: expected at least 17 columns"):
        evaluate([SequenceFiles("0000", tmp_path / "gt.txt", tmp_path / "res.txt", 1)], "kitti")
    (tmp_path / "res.txt").write_text("0 1 Car 0 0 -10 1 1 50 50 1 1 1 0 0 10 0 0.9\n0 2 Car 0 0 -10 1 1 5O 50 1 1 1 0 0 10 0 0.9\n")
    with pytest.raises(FormatError, match=r"res.txt:2: field 'x2': expected a number, got '5O'"):
        evaluate([SequenceFiles("0000", tmp_path / "gt.txt", tmp_path / "res.txt", 1)], "kitti")
    (tmp_path / "gt.txt").write_text("1,1,10,10,40,40,1\n")
    (tmp_path / "res.txt").write_text("1,1,10,10,40,40,1\n1,2,10,10,40,nan,1\n")
    with pytest.raises(FormatError, match=r"res.txt:2: field 'h': expected a finite number"):
        evaluate([SequenceFiles("0000", tmp_path / "gt.txt", tmp_path / "res.txt", 1)], "mot")


def test_mot17_protocol_drops_distractors_and_zero_marked_boxes(tmp_path: Path):
    """A ground truth with a class column is scored with MOT17 rules: the static person (class 7) is a
    distractor (its match is no false positive, it is no object to find), the zero-marked box no object."""
    gt, res = [], []
    for f in range(1, 4):
        gt += [f"{f},1,100,100,50,120,1,1,1", f"{f},2,300,100,50,120,1,7,1", f"{f},3,500,100,50,120,0,1,1"]
        res += [f"{f},5,101,100,50,120,0.9,-1,-1,-1", f"{f},6,300,101,50,120,0.9,-1,-1,-1",
                f"{f},7,500,100,50,120,0.9,-1,-1,-1"]
    (tmp_path / "gt.txt").write_text("\n".join(gt) + "\n")
    (tmp_path / "res.txt").write_text("\n".join(res) + "\n")
    combined = evaluate([SequenceFiles("seq", tmp_path / "gt.txt", tmp_path / "res.txt", 3)], "mot")["COMBINED"]
    assert combined["GT"] == 1 and combined["FN"] == 0 and combined["FP"] == 3 and combined["IDSW"] == 0


def test_id_switches_are_sorted_by_what_became_of_the_old_track(tmp_path: Path):
    """Five objects, one of each kind of switch (two for the swap): the kinds add up to motmetrics' IDSW."""
    def box(slot: int) -> tuple[int, int, int, int]:
        return (150 * slot, 100, 150 * slot + 100, 200)

    gt, res = [], []
    for f in range(10):
        gt += [car(f, obj, box(obj)) for obj in range(5)]
        if f not in (4, 5):  # object 0 missed twice, then found by a new track: reborn
            res.append(car(f, 10 if f < 4 else 11, box(0)))
        res.append(car(f, 20 if f < 5 else 21, box(1)))  # track 20 ends, 21 takes object 1 at once: replaced
        res += [car(f, 30, box(2 if f < 5 else 3)), car(f, 40, box(3 if f < 5 else 2))]  # swapped, twice
        res.append(car(f, 50, box(4 if f < 5 else 6)))  # track 50 leaves object 4 for empty road: drifted
        if f >= 5:
            res.append(car(f, 51, box(4)))
    for obj in res:
        obj.score = 0.9
    write_labels(tmp_path / "gt.txt", gt)
    write_labels(tmp_path / "res.txt", res)
    combined = evaluate([SequenceFiles("0000", tmp_path / "gt.txt", tmp_path / "res.txt", 10)], "kitti", "car")["COMBINED"]
    kinds = {k: combined[f"IDSW_{k}"] for k in ("reborn", "replaced", "swapped", "drifted", "fresh")}
    assert combined["IDSW"] == 5
    assert kinds == {"reborn": 1, "replaced": 1, "swapped": 2, "drifted": 1, "fresh": 3}
