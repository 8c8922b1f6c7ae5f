"""The tracker on constructed scenes: what the 3D term, max-age, the stages and the gates must do."""

from __future__ import annotations

import numpy as np
import pytest

from model.track import ABLATIONS, Tracker, make_config, track_sequence
from model.types import Detections


def dets(boxes, scores=None, centers=None, embeddings=None) -> Detections:
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    return Detections(boxes, np.full(len(boxes), 0.9) if scores is None else scores,
                      centers=None if centers is None else np.asarray(centers, float).reshape(-1, 3),
                      embeddings=None if embeddings is None else np.asarray(embeddings, np.float32))


def box_at(u: float, size: float = 60.0) -> list[float]:
    return [u - size / 2, 200 - size / 2, u + size / 2, 200 + size / 2]


def crossing_scene(frames: int = 30) -> dict[int, Detections]:
    """A near object (z = 10 m) coming from the left and a far one (z = 25 m) from the right; their
    boxes meet, identical (same size, same place), at frame 15, then each turns back. Only depth
    tells them apart: constant-velocity box motion predicts that they pass each other."""
    out = {}
    for f in range(frames):
        ua, ub = 450 - 10 * abs(15 - f), 450 + 10 * abs(15 - f)
        out[f] = dets([box_at(ua), box_at(ub)], centers=[[(ua - 450) / 50, 0, 10.0], [(ub - 450) / 50, 0, 25.0]])
    return out


def ids_by_depth(states) -> dict[float, set[int]]:
    out: dict[float, set[int]] = {}
    for s in states:
        out.setdefault(round(s.center_cam[2] / 5) * 5, set()).add(s.track_id)
    return out


def test_crossing_objects_with_identical_boxes_keep_their_ids():
    states, _ = track_sequence(Tracker(make_config("default")), crossing_scene(), 30)
    by_depth = ids_by_depth(states)
    assert sorted(by_depth) == [10, 25]
    assert len(by_depth[10]) == 1 and len(by_depth[25]) == 1 and by_depth[10] != by_depth[25]


def test_boxes_alone_cannot_tell_the_crossing_objects_apart():
    """The same scene without 3D centres swaps the ids at the meeting: the scene needs the 3D term."""
    scene = {f: Detections(d.boxes, d.scores) for f, d in crossing_scene().items()}
    states, _ = track_sequence(Tracker(make_config("default")), scene, 30)
    left_before = {s.track_id for s in states if s.frame < 10 and s.box[0] < 400}
    left_after = {s.track_id for s in states if s.frame > 20 and s.box[0] < 400}
    assert left_before != left_after


@pytest.mark.parametrize("with_3d", [True, False])
def test_a_long_occlusion_within_max_age_keeps_the_id(with_3d: bool):
    scene = {}
    for f in list(range(10)) + list(range(35, 45)):  # unseen for 25 frames, max_age = 30
        u = 300 + 2 * f
        scene[f] = dets([box_at(u)], centers=[[(u - 450) / 50, 0, 15.0]] if with_3d else None)
    states, _ = track_sequence(Tracker(make_config("default")), scene, 45)
    assert {s.track_id for s in states} == {1}
    assert {s.frame for s in states} == set(scene)


def test_an_occlusion_beyond_max_age_starts_a_new_track():
    scene = {f: dets([box_at(300)], centers=[[-3, 0, 15.0]]) for f in list(range(5)) + list(range(40, 45))}
    states, _ = track_sequence(Tracker(make_config("default", max_age=30)), scene, 45)
    assert len({s.track_id for s in states}) == 2


@pytest.mark.parametrize("tentative_max_age, first_reported", [(0, 7), (1, 6)])
def test_a_new_object_missed_once_before_it_is_confirmed_keeps_its_matches_with_tentative_max_age(
        tentative_max_age: int, first_reported: int):
    """Seen from frame 3, missed at frame 4: at 0 its tracklet ends and a new one needs three more matches
    (min_hits 3: reported from frame 7); at 1 it survives the miss and its third match is frame 6."""
    scene = {f: dets([box_at(300 + 2 * f)], centers=[[(300 + 2 * f - 450) / 50, 0, 15.0]])
             for f in [3] + list(range(5, 12))}
    states, _ = track_sequence(Tracker(make_config("default", tentative_max_age=tentative_max_age)), scene, 12)
    assert min(s.frame for s in states) == first_reported
    assert {s.frame for s in states} == set(range(first_reported, 12))


def test_low_score_detections_continue_tracks_but_never_start_them():
    scene = {f: dets([box_at(300 + 3 * f), box_at(700)], scores=np.array([0.9 if f < 5 else 0.3, 0.3]))
             for f in range(12)}
    states, _ = track_sequence(Tracker(make_config("default")), scene, 12)
    assert {s.track_id for s in states} == {1}
    assert {s.frame for s in states} == set(range(12))
    off, _ = track_sequence(Tracker(make_config("default", low_score_stage=False)), scene, 12)
    assert {s.frame for s in off} == set(range(5))


def test_low_score_boxes_off_the_predicted_box_are_not_matched_with_low_iou():
    """ByteTrack's second stage: a low-score box must overlap the tracklet's predicted box (here IoU 0.41)."""
    scene = {f: dets([box_at(300 + 3 * f + (25 if f >= 5 else 0))], scores=np.array([0.9 if f < 5 else 0.3]))
             for f in range(12)}
    loose, _ = track_sequence(Tracker(make_config("default")), scene, 12)
    assert {s.frame for s in loose} == set(range(12))
    strict, _ = track_sequence(Tracker(make_config("default", low_iou=0.5)), scene, 12)
    assert {s.frame for s in strict} == set(range(5))


def test_pairs_below_the_appearance_gate_are_never_matched():
    e1, e2 = np.eye(4)[0], np.eye(4)[1]
    scene = {f: dets([box_at(300)], embeddings=[e1 if f < 5 else e2]) for f in range(10)}
    states, _ = track_sequence(Tracker(make_config("default")), scene, 10)
    assert len({s.track_id for s in states}) == 2
    similar = np.array([0.8, 0.6, 0, 0]) / np.linalg.norm([0.8, 0.6])  # cosine 0.8 with e1
    scene = {f: dets([box_at(300)], embeddings=[e1 if f < 5 else similar]) for f in range(10)}
    states, _ = track_sequence(Tracker(make_config("default")), scene, 10)
    assert {s.track_id for s in states} == {1}


def test_world_frame_tracking_removes_ego_motion():
    """A parked car seen from a camera driving forward 1.5 m per frame: static in the world frame."""
    scene, poses = {}, []
    for f in range(20):
        pose = np.eye(4)
        pose[2, 3] = 1.5 * f
        poses.append(pose)
        z = 40.0 - 1.5 * f
        u = 450 + 700 * 2.0 / z
        scene[f] = dets([box_at(u, 1500 / z)], centers=[[2.0, 0.0, z]])
    states, _ = track_sequence(Tracker(make_config("default")), scene, 20, np.stack(poses))
    assert {s.track_id for s in states} == {1}
    world = np.array([s.center_world for s in states])
    assert np.abs(world - [2.0, 0.0, 40.0]).max() < 0.05
    assert np.allclose([s.center_cam[2] for s in states], [40.0 - 1.5 * s.frame for s in states], atol=0.05)


@pytest.mark.parametrize("ablation", list(ABLATIONS))
def test_every_ablation_runs(ablation: str):
    rng = np.random.default_rng(0)
    emb = rng.normal(size=(2, 8))
    scene = {}
    for f, d in crossing_scene(12).items():
        scene[f] = Detections(d.boxes, d.scores, centers=d.centers, embeddings=emb + 0.05 * rng.normal(size=emb.shape))
    states, _ = track_sequence(Tracker(make_config("kitti", ablation)), scene, 12)
    assert len({s.track_id for s in states}) >= 2 and len(states) >= 20


def test_unknown_settings_are_refused():
    with pytest.raises(ValueError, match="alhpa"):
        make_config("default", alhpa=0.3)
    with pytest.raises(ValueError, match="preset"):
        make_config("mot99")
    with pytest.raises(ValueError, match="low_score"):
        make_config("default", low_score=0.7)
    with pytest.raises(ValueError, match="motion"):
        make_config("default", motion="kf4d")
    with pytest.raises(ValueError, match="tentative_max_age"):
        make_config("default", tentative_max_age=-1)
    with pytest.raises(ValueError, match=r"tentative_max_age \(31\) is above max_age \(30\)"):
        make_config("default", tentative_max_age=31)
    with pytest.raises(ValueError, match="recent_iou must lie in 0..1"):
        make_config("default", recent_iou=1.5)


@pytest.fixture(scope="module")
def tiny_model():
    import torch

    from model.nets import NetConfig, P3DTrackModel

    torch.manual_seed(0)
    torch.set_num_threads(1)
    return P3DTrackModel(NetConfig.tiny()).eval()


@pytest.mark.parametrize("ablation", ["baseline", "+gnn", "+3d", "2d_feature+3d_kf", "alpha=0.3"])
def test_ablations_run_with_the_learned_scorer(tiny_model, ablation: str):
    """The learned scorer on the network's own feature sizes: 3D features of the Kalman-predicted
    centres through the network's fc layer, the GNN + matching (random weights: only that it runs)."""
    from model.nets.association import encode_3d
    from model.track.learned import LearnedScorer

    rng = np.random.default_rng(1)
    emb = rng.normal(size=(2, tiny_model.config.reid_dim))
    scene = {}
    for f, d in crossing_scene(8).items():
        scene[f] = Detections(d.boxes, d.scores, centers=d.centers,
                              embeddings=(emb + 0.05 * rng.normal(size=emb.shape)).astype(np.float32),
                              feat3d=encode_3d(tiny_model, d.centers))
    tracker = Tracker(make_config("default", ablation, min_hits=1, appearance_gate=0.0), LearnedScorer(tiny_model))
    states, _ = track_sequence(tracker, scene, 8)
    assert len(states) >= 8 and all(s.center_cam is not None for s in states)



def test_batched_kalman_filters_match_filterpy():
    """The batched 3D filter and the elementwise box filter give filterpy's KalmanFilter results."""
    from filterpy.kalman import KalmanFilter

    from model.track.kalman import POS_STD, VEL_STD, BatchKalman, BoxKalman, white_noise_q

    rng = np.random.default_rng(3)
    q, r = white_noise_q(0.1), np.diag([0.1, 0.2, 0.5])
    ours = BatchKalman(3)
    ours.add(np.zeros((1, 3)), r[None], np.eye(3)[None])
    ref = KalmanFilter(dim_x=6, dim_z=3)
    ref.F, ref.H, ref.Q, ref.R = ours.F, np.eye(3, 6), q, r
    ref.x, ref.P = np.zeros(6), ours.P[0].copy()
    box, ref_box = BoxKalman(), KalmanFilter(dim_x=8, dim_z=4)
    xyah = np.array([100.0, 80.0, 0.5, 40.0])
    box.add(xyah[None])
    ref_box.F, ref_box.H = np.eye(8) + np.eye(8, k=4), np.eye(4, 8)
    ref_box.x = np.concatenate([xyah, np.zeros(4)])
    ref_box.P = np.diag(np.concatenate([box.s[0, 2], box.s[0, 4]]))  # pp and vv of the prior
    for _ in range(6):
        ours.predict(q)
        ref.predict()
        z = rng.normal(size=3)
        ours.update(np.array([0]), z[None], np.linalg.inv(ours.cov + r))
        ref.update(z)
        h = box.s[0, 0, 3]
        q_std = [POS_STD * h, POS_STD * h, 1e-2, POS_STD * h, VEL_STD * h, VEL_STD * h, 1e-5, VEL_STD * h]
        box.predict()
        ref_box.predict(Q=np.diag(np.square(q_std)))
        meas = xyah + rng.normal(size=4) * [2, 2, 0.01, 1]
        var = box.innovation_var()
        r_std = [POS_STD * ref_box.x[3], POS_STD * ref_box.x[3], 1e-1, POS_STD * ref_box.x[3]]
        ref_box.update(meas, R=np.diag(np.square(r_std)))
        box.update(np.array([0]), meas[None], var)
    np.testing.assert_allclose(ours.x[0], ref.x, atol=1e-9)
    np.testing.assert_allclose(ours.P[0], ref.P, atol=1e-9)
    np.testing.assert_allclose(box.s[0, 0], ref_box.x[:4], atol=1e-9)
    np.testing.assert_allclose(box.s[0, 1], ref_box.x[4:], atol=1e-9)


@pytest.mark.parametrize("seen, lost_gate_hits, same_id", [(15, 0, False), (15, 10, True), (5, 10, False)])
def test_a_car_back_after_a_gap_with_another_box_shape_keeps_its_id_when_its_tracklet_is_long(
        seen: int, lost_gate_hits: int, same_id: bool):
    """A parked car, seen for `seen` frames, is missed for 5 and comes back at the same 3D place and the same
    box centre and height, but half as wide (truncated, say): the box gate refuses the aspect ratio, unless
    a lost tracklet with enough matches is gated on its box's place and height only."""
    scene = {f: dets([box_at(450)], centers=[[0.0, 0.0, 20.0]]) for f in range(seen)}
    scene.update({f: dets([[435.0, 170.0, 465.0, 230.0]], centers=[[0.0, 0.0, 20.0]])
                  for f in range(seen + 5, seen + 10)})
    config = make_config("default", box_gate=True, min_hits=1, lost_gate_hits=lost_gate_hits)
    states, _ = track_sequence(Tracker(config), scene, seen + 10)
    ids = {s.frame: s.track_id for s in states}
    assert (ids[seen + 9] == ids[0]) == same_id


@pytest.mark.parametrize("box_gate", [False, True])
def test_box_gate_keeps_a_different_box_at_a_nearby_depth_from_taking_over_a_track(box_gate: bool):
    """Object A leaves; B appears 1 m behind it (inside the 3D gate, as a noisy monocular depth allows) with
    a box half the size, 110 px away. The 3D gate alone lets B continue A's track; the box gate does not."""
    scene = {f: dets([box_at(450)], centers=[[0.0, 0.0, 20.0]]) for f in range(10)}
    scene.update({f: dets([box_at(560, 30.0)], centers=[[0.5, 0.0, 21.0]]) for f in range(10, 14)})
    states, _ = track_sequence(Tracker(make_config("default", box_gate=box_gate, min_hits=1)), scene, 14)
    ids = {s.frame: s.track_id for s in states}
    assert (ids[13] != ids[0]) == box_gate


@pytest.mark.parametrize("setting, gap, same_id", [(0.0, 0, False), (0.5, 0, True), (0.5, 2, False)])
def test_a_car_that_looks_different_in_its_own_place_keeps_its_id_only_if_seen_a_frame_ago(
        setting: float, gap: int, same_id: bool):
    """A car's embedding turns orthogonal to its average (half hidden behind another, say) while its box
    stays where it was: the appearance gate refuses it, unless `recent_appearance_iou` lets a tracklet
    matched a frame ago keep a box overlapping its predicted one. After a gap it does not apply."""
    scene = {f: dets([box_at(450)], centers=[[0.0, 0.0, 20.0]], embeddings=[[1, 0, 0, 0]]) for f in range(10)}
    start = 10 + gap
    scene.update({f: dets([box_at(450)], centers=[[0.0, 0.0, 20.0]], embeddings=[[0, 1, 0, 0]])
                  for f in range(start, start + 3)})
    config = make_config("default", min_hits=1, recent_appearance_iou=setting)
    states, _ = track_sequence(Tracker(config), scene, start + 3)
    ids = {s.frame: s.track_id for s in states}
    assert (ids[start] == ids[0]) == same_id


@pytest.mark.parametrize("recent_iou", [0.0, 0.5])
def test_a_track_seen_a_frame_ago_keeps_its_box_when_the_gates_refuse_its_new_shape(recent_iou: float):
    """A's box widens by half (a car leaving the image, say): the box gate, converged on A's square box,
    refuses the new shape. B, lost for 10 frames with that wide box at a nearby depth, passes its widened
    gate and takes A's detection over, unless a tracklet matched a frame ago may keep a box overlapping
    its predicted one (IoU 0.67 here)."""
    wide = [420.0, 170.0, 510.0, 230.0]
    scene = {f: dets([box_at(450), wide], centers=[[0.0, 0.0, 20.0], [0.0, 0.0, 20.5]]) for f in range(10)}
    scene.update({f: dets([box_at(450)], centers=[[0.0, 0.0, 20.0]]) for f in range(10, 20)})
    scene.update({f: dets([wide], centers=[[0.0, 0.0, 20.0]]) for f in range(20, 25)})
    config = make_config("default", box_gate=True, min_hits=1, recent_iou=recent_iou)
    states, _ = track_sequence(Tracker(config), scene, 25)
    first_ids = {s.track_id for s in states if s.frame == 0}
    ids = {s.frame: s.track_id for s in states if s.frame >= 10}
    assert len(first_ids) == 2 and ids[10] == ids[19]
    assert (ids[24] == ids[19]) == (recent_iou > 0)
