"""Shapes, parameter counts, the detect/association API and the GNN's equations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from model.nets import NetConfig, P3DTrackModel
from model.nets.association import ObjectFeatures, association_scores, encode_3d
from model.nets.gnn import CrossFrameGNN
from model.nets.model import DEPTH_FOCAL
from model.types import Detections


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_full_model_parameter_counts() -> None:
    """Paper: 24.42 M (full) vs 22.65 M (baseline); both counts exclude the separate ReID ResNet-50."""
    full = P3DTrackModel(NetConfig.full())
    base = P3DTrackModel(NetConfig.full(with_3d=False, gnn_layers=0))
    assert _count(full.backbone) == 18_571_440  # DLA-34 (15.27 M) + DLA-up + IDA-up
    assert _count(full.backbone.base) == 15_270_832
    assert abs(full.detector_parameters() / 1e6 - 24.42) < 0.1
    assert abs(base.detector_parameters() / 1e6 - 22.65) < 0.5
    assert 23.0e6 < _count(full.reid) < 26.0e6  # ResNet-50 trunk 23.5 M + FC 2048 -> 512
    assert base.rep3d is None and base.association.gnn is None
    assert P3DTrackModel(NetConfig.tiny(with_3d=False)).association.gnn is not None  # GNN on appearance alone


def test_with_or_without_3d_the_detector_and_reid_start_from_the_same_weights() -> None:
    """The baseline network is compared with the full one: only the 3D parts may start apart."""
    networks = []
    for with_3d in (True, False):
        torch.manual_seed(0)
        networks.append(P3DTrackModel(NetConfig.tiny(with_3d=with_3d)).state_dict())
    full, base = networks
    shared = [k for k in base if k.startswith(("backbone.", "heads.", "reid."))]
    assert any(k.startswith("reid.") for k in shared)
    for key in shared:
        assert torch.equal(full[key], base[key]), key


def test_tiny_forward_shapes() -> None:
    cfg = NetConfig.tiny()
    model = P3DTrackModel(cfg).eval()
    with torch.no_grad():
        out = model(torch.zeros(2, 3, 64, 192))
    assert out["hm"].shape == (2, cfg.num_classes, 16, 48)
    assert out["ltrb"].shape == (2, 4, 16, 48) and out["offset"].shape == (2, 2, 16, 48)
    assert out["depth"].shape == out["depth_logvar"].shape == (2, 1, 16, 48)
    assert out["feat"].shape == (2, cfg.channels[2], 16, 48)
    index = torch.tensor([[0, 5, 700]] * 2)
    points = torch.rand(2, 3, 2) * torch.tensor([192.0, 64.0])
    camera, extent = model.image_geometry(None, 192, 64)
    centers, logvar = model.centers_at(out, index, points, camera.expand(2, 4), extent.expand(2, 4))
    assert centers.shape == (2, 3, 3) and logvar.shape == (2, 3)


def test_3drl_centres_lie_on_the_camera_ray_and_ignore_the_image_scale() -> None:
    """Untrained (the MLP's last layer is zero), a centre is on the ray of its 2D centre, at the depth head's
    depth for its camera's focal length; resized (camera, points and boxes scaled, the image shifted on the
    canvas, the depth map as near as the objects look), a trained one's centres stay where they are, as the
    training's random resize needs."""
    torch.manual_seed(0)
    model = P3DTrackModel(NetConfig.tiny()).eval()
    with torch.no_grad():
        out = model(torch.randn(1, 3, 64, 192))
    index = torch.tensor([[0, 5, 700]])
    points = torch.tensor([[[10.0, 20.0], [50.5, 3.0], [150.0, 60.0]]])
    camera, extent = torch.tensor([[180.0, 170.0, 96.0, 30.0]]), torch.tensor([[0.0, 0.0, 192.0, 64.0]])
    with torch.no_grad():
        c = model.centers_at(out, index, points, camera, extent)[0][0].numpy()
    np.testing.assert_allclose(np.stack([180 * c[:, 0] / c[:, 2] + 96, 170 * c[:, 1] / c[:, 2] + 30], 1),
                               points[0].numpy(), atol=1e-3)
    np.testing.assert_allclose(c[:, 2], out["depth"].reshape(-1)[index[0]].exp().numpy() * 170 / DEPTH_FOCAL,
                               rtol=1e-4)

    torch.nn.init.normal_(model.rep3d.mlp[-1].weight, std=0.1)
    scale, shift = 1.5, torch.tensor([7.0, 3.0])
    with torch.no_grad():
        before = model.centers_at(out, index, points, camera, extent)
        after = model.centers_at({**out, "ltrb": out["ltrb"] + np.log(scale), "depth": out["depth"] - np.log(scale)},
                                 index, points * scale + shift,
                                 camera * scale + torch.cat([torch.zeros(2), shift]),
                                 extent * scale + shift.repeat(2))
    np.testing.assert_allclose(after[0].numpy(), before[0].numpy(), rtol=1e-4)
    np.testing.assert_allclose(after[1].numpy(), before[1].numpy(), rtol=1e-4, atol=1e-5)
    assert not np.allclose(before[0].numpy(), c, rtol=1e-2)  # the randomised layer moved the centres


def test_3d_loss_leaves_the_depth_head_to_its_own_loss() -> None:
    """The 3DRL reads the depth head detached: L3D through it made the truncated cars' depth worse (bench/runs.md,
    "A twenty-ninth run"), so the head learns from the depth loss alone and the MLP's correction from L3D."""
    model = P3DTrackModel(NetConfig.tiny())
    out = model(torch.randn(1, 3, 64, 192))
    camera, extent = model.image_geometry(None, 192, 64)
    centers, _ = model.centers_at(out, torch.tensor([[0, 5, 700]]), torch.rand(1, 3, 2) * 60, camera, extent)
    centers[..., 2].sum().backward()
    assert all(p.grad is None for p in model.heads.depth.parameters())
    assert model.rep3d.mlp[-1].bias.grad[2] != 0


def test_detect_returns_detections_with_3d_and_features() -> None:
    cfg = NetConfig.tiny(score_threshold=0.0, max_detections=7)
    model = P3DTrackModel(cfg)
    image = (np.random.default_rng(0).random((50, 100, 3)) * 255).astype(np.uint8)  # not a multiple of 32
    dets = model.detect(image)
    assert isinstance(dets, Detections) and 0 < len(dets) <= 7
    assert dets.boxes.shape == (len(dets), 4) and dets.centers.shape == (len(dets), 3)
    assert dets.embeddings.shape == (len(dets), cfg.reid_dim) and dets.feat3d.shape == (len(dets), cfg.feat3d_dim)
    assert (dets.boxes[:, 0::2] <= 100).all() and (dets.boxes[:, 1::2] <= 50).all() and (dets.boxes >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(dets.embeddings, axis=1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(encode_3d(model, dets.centers), dets.feat3d, rtol=1e-5, atol=1e-6)
    assert model.training  # detect restores the mode it found
    K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]])
    long_focus = K.copy()
    long_focus[[0, 1], [0, 1]] *= 2
    near, far = model.detect(image, K=K), model.detect(image, K=long_focus)
    np.testing.assert_allclose(far.centers[:, 2], 2 * near.centers[:, 2], rtol=1e-4)  # twice the focal length
    np.testing.assert_allclose(far.centers[:, :2], near.centers[:, :2], rtol=1e-3, atol=1e-4)
    with pytest.raises(ValueError, match="intrinsics K"):
        model.detect(image, K=np.eye(2))


def test_association_scores_shapes_and_cap() -> None:
    model = P3DTrackModel(NetConfig.tiny(match_cap=6))
    rng = np.random.default_rng(1)
    tracks = ObjectFeatures(rng.normal(size=(2, 16)), encode_3d(model, rng.normal(size=(2, 3))))
    dets = ObjectFeatures(rng.normal(size=(3, 16)), encode_3d(model, rng.normal(size=(3, 3))))
    scores = association_scores(model, tracks, dets)
    assert scores.appearance_sim.shape == scores.matching.shape == (2, 3)
    assert (scores.matching >= 0).all() and (scores.matching.sum(1) <= 1 + 1e-5).all()
    big = ObjectFeatures(rng.normal(size=(4, 16)), encode_3d(model, rng.normal(size=(4, 3))))
    hard = association_scores(model, tracks, big).matching  # 2 x 4 > cap 6: linear assignment
    assert set(np.unique(hard)) <= {0.0, 1.0} and (hard.sum(1) <= 1).all()
    no_3d = association_scores(model, ObjectFeatures(tracks.appearance, None), dets)  # no predicted centres
    assert no_3d.matching.shape == (2, 3) and not np.allclose(no_3d.matching, scores.matching)
    np.testing.assert_allclose(no_3d.appearance_sim, scores.appearance_sim)


def test_association_matching_chooses_among_allowed_pairs_only() -> None:
    """The tracker's gates go into the matching: a track whose best pair is gated takes its allowed one, and
    rows and columns with no allowed pair stay out of the QP (all zero)."""
    model = P3DTrackModel(NetConfig.tiny(match_cap=6))
    rng = np.random.default_rng(2)
    app = rng.normal(size=(3, 16))
    tracks, dets = ObjectFeatures(app), ObjectFeatures(app[[0, 1, 2, 0]] + 0.01 * rng.normal(size=(4, 16)))
    free = association_scores(model, tracks, dets).matching  # 3 x 4 > cap: linear assignment, track 0 -> det 0
    assert free[0, 0] == 1.0
    allowed = np.array([[False, True, False, True], [False, True, False, False], [False] * 4])
    gated = association_scores(model, tracks, dets, allowed).matching  # 2 x 2 left: under the cap
    assert gated.shape == (3, 4) and (gated[~allowed] == 0).all()
    assert gated[0, 3] > 0.5 and gated[1, 1] > 0.5  # track 0's look-alike det 3, track 1's own det


def test_gnn_layer_follows_its_equations() -> None:
    torch.manual_seed(0)
    gnn = CrossFrameGNN(4, 8, 1)
    h_t, h_d = torch.randn(1, 2, 4), torch.randn(1, 3, 4)
    valid = torch.ones(1, 2, 3, dtype=torch.bool)
    out_t, out_d = gnn(h_t, h_d, valid)
    mlp = gnn.mlps[0]
    for i in range(2):
        m = sum(F.cosine_similarity(h_t[0, i], h_d[0, j], 0) * h_d[0, j] for j in range(3))
        expected = mlp(h_t[0, i] + h_t[0, i].norm() * m / m.norm())
        torch.testing.assert_close(out_t[0, i], expected)
    m = sum(F.cosine_similarity(h_d[0, 0], h_t[0, j], 0) * h_t[0, j] for j in range(2))
    torch.testing.assert_close(out_d[0, 0], mlp(h_d[0, 0] + h_d[0, 0].norm() * m / m.norm()))
    valid[0, 1, :] = False  # a padded track sends nothing
    masked_d = gnn(h_t, h_d, valid)[1]
    m = F.cosine_similarity(h_d[0, 0], h_t[0, 0], 0) * h_t[0, 0]
    torch.testing.assert_close(masked_d[0, 0], mlp(h_d[0, 0] + h_d[0, 0].norm() * m / m.norm()))
