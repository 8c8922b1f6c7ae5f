"""The held-out evaluation: depth comparison and tracking rows, on a generated clip with known truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from model.formats.kitti import load_sequence
from model.metrics.track_depth import split_metrics
from model.track.config import make_config
from model.track.evaluation import EvalClip, depth_scores, track_clips, tracking_scores
from model.types import Detections


@pytest.fixture(scope="module")
def clip_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from model.synth import generate, preset

    out = tmp_path_factory.mktemp("heldout")
    generate(preset("kitti-like", frames=12, width=624, height=188, seed=3, write_video=False, write_mot=False,
                    write_instances=False), out)
    return out / "training"


def truth_clip(root: Path, depth_scale: float, pseudo_scale: float, truncated_scale: float | None = None) -> EvalClip:
    """Detections that are the true boxes with true centres scaled in depth (those of truncated cars by
    `truncated_scale` when given), and pseudo labels likewise."""
    seq = load_sequence(root, "0000", require_labels=True)
    by_frame = seq.labels_by_frame()
    dets, pseudo = {}, {}
    for frame in range(seq.num_frames):
        objs = [o for o in by_frame.get(frame, []) if o.type == "Car" and o.has_3d]
        scales = [truncated_scale if truncated_scale is not None and o.truncated > 0 else depth_scale for o in objs]
        centers = np.array([np.asarray(o.center_3d) * k for o, k in zip(objs, scales)]).reshape(-1, 3)
        dets[frame] = Detections(np.array([o.bbox for o in objs]).reshape(-1, 4), np.ones(len(objs)),
                                 centers=centers)
        pseudo.update({(frame, o.track_id): np.asarray(o.center_3d) * pseudo_scale for o in objs[::2]})
    return EvalClip(seq, dets, pseudo)


def test_depth_scores_compare_network_and_sfm_on_the_same_truth(clip_root: Path) -> None:
    scores = depth_scores([truth_clip(clip_root, depth_scale=1.0, pseudo_scale=1.1)])
    net, on_labelled, sfm = scores["network"]["all"], scores["network_on_sfm_labelled"]["all"], scores["sfm_labels"]["all"]
    assert net["count"] > on_labelled["count"] > 0
    assert net["abs_rel"] == pytest.approx(0.0, abs=1e-6) and net["delta1"] == 1.0
    assert sfm["abs_rel"] == pytest.approx(0.1, abs=1e-6)
    assert sfm["count"] == on_labelled["count"]
    biased = depth_scores([truth_clip(clip_root, depth_scale=0.5, pseudo_scale=1.0)])["network"]["all"]
    assert biased["abs_rel"] == pytest.approx(0.5, abs=1e-6) and biased["delta1"] == 0.0


def test_depth_scores_split_truncated_cars_from_the_rest(clip_root: Path) -> None:
    """Truncated cars (as KITTI's protocol counts them: any truncation) are scored apart from the others."""
    parts = depth_scores([truth_clip(clip_root, depth_scale=1.0, pseudo_scale=1.0, truncated_scale=0.5)])["network"]
    whole, cut = parts["untruncated"], parts["truncated"]
    assert whole["count"] > 0 and cut["count"] > 0 and whole["count"] + cut["count"] == parts["all"]["count"]
    assert whole["abs_rel"] == pytest.approx(0.0, abs=1e-6) and cut["abs_rel"] == pytest.approx(0.5, abs=1e-6)


def test_cars_beside_the_camera_are_scored_apart_from_those_ahead() -> None:
    """A 1 m error on a car 0.5 m in front of the camera is an AbsRel of 2: "all" keeps it (Eigen's metric),
    "ahead" is the mean without it."""
    truth, pred = np.array([0.5, 10.0, 20.0, 0.9999]), np.array([1.5, 10.0, 22.0, 0.9999])
    parts = split_metrics(pred, truth, None)
    assert parts["all"]["abs_rel"] == pytest.approx((2.0 + 0.0 + 0.1 + 0.0) / 4)
    assert parts["ahead"]["count"] == 2 and parts["ahead"]["abs_rel"] == pytest.approx(0.05)
    assert parts["beside"]["count"] == 2 and parts["beside"]["abs_rel"] == pytest.approx(1.0)
    assert "static" not in parts and "truncated" not in parts


def test_tracking_true_boxes_scores_near_perfect_and_rows_differ_only_in_association(clip_root: Path) -> None:
    clip = truth_clip(clip_root, 1.0, 1.0)
    full = tracking_scores([clip], None, make_config("kitti"))
    assert full["MOTA"] > 0.9 and full["IDSW"] == 0 and full["HOTA"] > 0.8
    reordered = EvalClip(clip.seq, {f: d.subset(np.arange(len(d))[::-1]) for f, d in clip.dets.items()})
    shuffled = tracking_scores([reordered], None, make_config("kitti"))
    assert shuffled["MOTA"] == pytest.approx(full["MOTA"])


def test_undetected_true_boxes_bound_what_any_association_can_report(clip_root: Path) -> None:
    """FN_undetected counts the scored true boxes no detection covers: none with the true boxes, all
    without detections, and frame by frame in between (the frames split it exactly)."""
    clip = truth_clip(clip_root, 1.0, 1.0)
    config = make_config("kitti")
    full = tracking_scores([clip], None, config)
    assert full["GT"] > 0 and full["FN_undetected"] == 0

    def dropping(frames: set[int]) -> dict[str, float]:
        dets = {f: d.subset(np.zeros(len(d), bool)) if f in frames else d for f, d in clip.dets.items()}
        return tracking_scores([EvalClip(clip.seq, dets)], None, config)

    nothing = dropping(set(clip.dets))
    assert nothing["FN_undetected"] == nothing["GT"] == nothing["FN"] == full["GT"]
    some, rest = dropping({4, 5}), dropping(set(clip.dets) - {4, 5})
    assert 0 < some["FN_undetected"] <= some["FN"]
    assert some["FN_undetected"] + rest["FN_undetected"] == full["GT"]


def test_depth_scores_of_the_tracks_centres(clip_root: Path) -> None:
    """The tracker's filtered centres are scored like the network's: on the same truth, with the SfM-labelled pairs."""
    clip = truth_clip(clip_root, depth_scale=1.0, pseudo_scale=1.0)
    tracked = track_clips([clip], None, make_config("kitti"))
    scores = depth_scores([clip], tracked)
    tracks, on_labelled = scores["tracker"]["all"], scores["tracker_on_sfm_labelled"]["all"]
    reported = sum(s.center_cam is not None for s in tracked[0])
    assert reported >= tracks["count"] > on_labelled["count"] > 0
    assert tracks["abs_rel"] < 0.02  # exact centres in, a Kalman filter of static and moving cars out
    assert "tracker" not in depth_scores([clip])


def test_clips_of_the_same_name_from_two_sets_score_together(clip_root: Path, tmp_path: Path) -> None:
    """Two clip sets made apart both name their clips 0000, 0001...: scored together, each counts once."""
    from model.synth import generate, preset

    generate(preset("kitti-like", frames=12, width=624, height=188, seed=4, write_video=False, write_mot=False,
                    write_instances=False), tmp_path)
    first, second = truth_clip(clip_root, 1.0, 1.0), truth_clip(tmp_path / "training", 1.0, 1.0)
    config = make_config("kitti")
    alone = [tracking_scores([clip], None, config) for clip in (first, second)]
    both = tracking_scores([first, second], None, config)
    assert alone[0]["GT"] != alone[1]["GT"]
    assert both["GT"] == alone[0]["GT"] + alone[1]["GT"]
    assert both["FN"] == alone[0]["FN"] + alone[1]["FN"] and both["FP"] == alone[0]["FP"] + alone[1]["FP"]
