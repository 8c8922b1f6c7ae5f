"""The KITTI and MOTChallenge evaluation protocols, delegated to TrackEval's own dataset classes.

Files are laid out in a scratch folder the way TrackEval expects them, then TrackEval reads and
preprocesses each sequence (KITTI: DontCare regions, Van as distractor of Car, occluded or
truncated ground truth ignored, results under 25 px dropped; MOTChallenge: distractor classes and
zero-marked ground truth). The result is TrackEval's per-sequence dict, which every metric here takes.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from model.formats.errors import FormatError
from model.formats.kitti import LABEL_FIELDS, parse_float, parse_int
from model.formats.mot import row_fields

Protocol = Literal["kitti", "mot"]
TRACKER = "tracker"


@dataclass
class SequenceFiles:
    """One sequence to score: its ground truth, the tracker's result and its length in frames."""

    name: str
    gt: Path
    result: Path
    num_frames: int


def last_frame(path: Path, protocol: Protocol) -> int:
    """The last 0-based frame of a KITTI or MOTChallenge (1-based) file, every row checked on the way:
    TrackEval fails on a short or non-numeric row with a bare index or float error, so name the line
    and the field instead."""
    kitti = protocol == "kitti"
    last = 0
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        if not raw.strip():
            continue
        tokens = raw.split() if kitti else [t.strip() for t in raw.split(",")]
        needed, names = (17, (*LABEL_FIELDS, "score")) if kitti else (6, row_fields(len(tokens)))
        if len(tokens) < needed:
            raise FormatError(path, f"expected at least {needed} columns, got {len(tokens)}", lineno)
        for name, token in zip(names, tokens):
            if name != "type":
                parse_float(path, lineno, name, token)
        last = max(last, parse_int(path, lineno, "frame", tokens[0]))
    return last - (not kitti)


def preprocess(sequences: list[SequenceFiles], protocol: Protocol, cls: str | None = None) -> dict[str, dict]:
    """TrackEval's preprocessed data per sequence for one class (KITTI: car or pedestrian)."""
    import trackeval

    for seq in sequences:
        last_frame(seq.gt, protocol)
        last_frame(seq.result, protocol)
    scratch = Path(tempfile.mkdtemp(prefix="p3d-eval-"))
    try:
        gt_root, res_root = scratch / "gt", scratch / "trackers" / TRACKER / "data"
        res_root.mkdir(parents=True)
        for seq in sequences:
            shutil.copyfile(seq.result, res_root / f"{seq.name}.txt")
        common = {"GT_FOLDER": str(gt_root), "TRACKERS_FOLDER": str(scratch / "trackers"),
                  "TRACKERS_TO_EVAL": [TRACKER], "PRINT_CONFIG": False, "OUTPUT_FOLDER": str(scratch / "out")}
        if protocol == "kitti":
            (gt_root / "label_02").mkdir(parents=True)
            for seq in sequences:
                shutil.copyfile(seq.gt, gt_root / "label_02" / f"{seq.name}.txt")
            (gt_root / "evaluate_tracking.seqmap.training").write_text(
                "".join(f"{s.name} empty 000000 {s.num_frames:06d}\n" for s in sequences))
            cls = cls or "car"
            dataset = trackeval.datasets.Kitti2DBox(dict(common, CLASSES_TO_EVAL=[cls], SPLIT_TO_EVAL="training"))
        else:
            for seq in sequences:
                (gt_root / seq.name / "gt").mkdir(parents=True)
                shutil.copyfile(seq.gt, gt_root / seq.name / "gt" / "gt.txt")
            cls = cls or "pedestrian"
            benchmark = "MOT17" if _has_classes(sequences) else "MOT15"
            dataset = trackeval.datasets.MotChallenge2DBox(dict(
                common, BENCHMARK=benchmark, SKIP_SPLIT_FOL=True, CLASSES_TO_EVAL=[cls],
                SEQ_INFO={s.name: s.num_frames for s in sequences}))
        return {seq.name: dataset.get_preprocessed_seq_data(dataset.get_raw_seq_data(TRACKER, seq.name), cls)
                for seq in sequences}
    except trackeval.utils.TrackEvalException as exc:
        raise FormatError(scratch.name, f"TrackEval rejected the input: {exc}") from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _has_classes(sequences: list[SequenceFiles]) -> bool:
    """MOT16/17/20 ground truth carries a class column (8th, positive); MOT15-style files have -1 there."""
    for seq in sequences:
        for raw in seq.gt.read_text().splitlines():
            cols = raw.split(",")
            if len(cols) >= 8:
                return float(cols[7]) > 0
    return False
