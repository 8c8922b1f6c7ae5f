"""Geometry helpers, depth metrics, pairs, descriptor matching and clustering on hand-made data."""

from __future__ import annotations

import numpy as np
import pytest

from model.geometry import (
    fundamental_from_poses,
    inside_boxes,
    invert_rigid,
    project,
    sampson_error,
    transform_points,
)
from model.metrics.depth import depth_metrics
from model.pseudolabel import pairs
from model.pseudolabel.assign import barycentre, cuboid_centre
from model.pseudolabel.clustering import components, largest_component
from model.pseudolabel.matching import mutual_nearest
from model.pseudolabel.scale import estimate_ground, ground_plane, scale_by_camera_height
from model.pseudolabel.triangulation import Points, SfmError
from model.pseudolabel.triangulation import main as sfm_main


def _pose(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    pose = np.eye(4)
    pose[:3, :3] = q * np.sign(np.linalg.det(q))
    pose[:3, 3] = rng.standard_normal(3)
    return pose


def test_invert_rigid_and_transform():
    rng = np.random.default_rng(0)
    poses = np.stack([_pose(rng) for _ in range(3)])
    np.testing.assert_allclose(invert_rigid(poses) @ poses, np.tile(np.eye(4), (3, 1, 1)), atol=1e-12)
    points = rng.standard_normal((5, 3))
    np.testing.assert_allclose(transform_points(invert_rigid(poses[0]), transform_points(poses[0], points)), points)


def test_projection_and_epipolar_constraint():
    rng = np.random.default_rng(1)
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    w1, w2 = np.eye(4), np.eye(4)
    w2[:3, 3] = [0.3, 0.0, 1.5]
    world = rng.uniform([-5, -2, 8], [5, 2, 30], (50, 3))
    uv1, d1 = project(transform_points(invert_rigid(w1), world), K)
    uv2, _ = project(transform_points(invert_rigid(w2), world), K)
    np.testing.assert_allclose(d1, world[:, 2])
    F = fundamental_from_poses(K, w1, K, w2)
    assert sampson_error(F, uv1, uv2).max() < 1e-8
    assert np.median(sampson_error(F, uv1, uv2 + [0.0, 3.0])) > 1.0
    behind, _ = project(np.array([[0.0, 0.0, -1.0]]), K)
    assert np.isnan(behind).all() and not inside_boxes(behind, np.array([[-1e9, -1e9, 1e9, 1e9]])).any()


def test_depth_metrics_values():
    truth = np.array([10.0, 20.0, 40.0, 100.0])
    perfect = depth_metrics(truth, truth)
    assert perfect["count"] == 3  # the 100 m truth is beyond 75 m
    assert perfect["delta1"] == 1.0 and perfect["abs_rel"] == 0.0 and perfect["rmse"] == 0.0
    far = depth_metrics(1.5 * truth, truth)
    assert far["delta1"] == 0.0 and far["delta2"] == 1.0 and far["delta3"] == 1.0
    assert far["abs_rel"] == pytest.approx(0.5) and far["rmse_log"] == pytest.approx(np.log(1.5))
    assert far["sq_rel"] == pytest.approx(0.25 * (10 + 20 + 40) / 3)
    assert depth_metrics(truth / 2, truth)["delta2"] == 0.0 and depth_metrics(truth / 2, truth)["delta3"] == 0.0
    assert np.isnan(depth_metrics([], [])["abs_rel"])
    with pytest.raises(ValueError, match="2 predictions for 3 truths"):
        depth_metrics([1.0, 2.0], [1.0, 2.0, 3.0])


def test_sequential_pairs_window():
    got = pairs.main(np.array([0, 1, 2, 3, 5]), pairs.PairsConfig(window=2))
    assert got.tolist() == [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [3, 4]]
    two_cameras = pairs.main(np.array([0, 0, 1, 1]), pairs.PairsConfig(window=0))
    assert two_cameras.tolist() == [[0, 1], [2, 3]]
    frames, cameras = np.array([0, 1, 2, 0, 1, 2]), np.array([0, 0, 0, 1, 1, 1])
    stereo = pairs.main(frames, pairs.PairsConfig(window=1, cross_camera_window=0), cameras)
    assert stereo.tolist() == [[0, 1], [0, 3], [1, 2], [1, 4], [2, 5], [3, 4], [4, 5]]
    assert len(pairs.main(frames, pairs.PairsConfig(window=1), cameras)) == 11  # + the 4 cross pairs 1 frame apart


def test_mutual_nearest_with_ratio_test():
    rng = np.random.default_rng(2)
    d1 = rng.standard_normal((40, 16)).astype(np.float32)
    perm = rng.permutation(40)
    d2 = d1[perm] + 0.01 * rng.standard_normal((40, 16)).astype(np.float32)
    d2[0] = d2[1] + 1e-4  # two near-identical candidates: ambiguous, the ratio test drops them
    matches = mutual_nearest(d1, d2, ratio=0.8)
    assert all(perm[j] == i for i, j in matches)
    assert 36 <= len(matches) <= 38 and perm[1] not in matches[:, 0]


def test_clustering_keeps_the_largest_connected_cluster():
    rng = np.random.default_rng(3)
    car = rng.uniform([0, 0, 10], [1.6, 1.5, 14], (300, 3))
    wall = rng.uniform([6, -2, 0], [6.1, 2, 30], (100, 3))
    far = rng.uniform([0, 0, 40], [1, 1, 41], (10, 3))
    xyz = np.vstack([car, wall, far])
    labels = components(xyz, 0.5)
    assert len(np.unique(labels[:300])) == 1 and len(np.unique(labels)) >= 3
    assert set(largest_component(xyz, 0.5).tolist()) == set(range(300))


def test_barycentre_weighs_the_surface_not_the_samples():
    """A parked car seen from behind: its rear face sampled 4x more densely than its (larger) side.
    The plain mean sits near the rear; the density-weighted barycentre near the middle of the seen L."""
    rng = np.random.default_rng(6)
    rear = np.c_[rng.uniform(-0.8, 0.8, 800), rng.uniform(0, 1.5, 800), np.full(800, 10.0)]
    side = np.c_[np.full(400, -0.8), rng.uniform(0, 1.5, 400), rng.uniform(10, 14, 400)]
    xyz = np.vstack([rear, side])
    area_weighted = (1.6 * 10.0 + 4.0 * 12.0) / 5.6  # depth of the seen surface's centroid
    np.testing.assert_allclose(barycentre(xyz, 0.0), xyz.mean(0))
    assert abs(barycentre(xyz, 0.0)[2] - area_weighted) > 0.7
    assert abs(barycentre(xyz, 0.5)[2] - area_weighted) < 0.25


def test_cuboid_centre_and_ground_plane():
    rng = np.random.default_rng(4)
    # an L of points: a car's rear face and its left side, seen from behind on the left
    rear = np.c_[rng.uniform(-0.8, 0.8, 100), rng.uniform(0, 1.5, 100), np.full(100, 10.0)]
    side = np.c_[np.full(100, -0.8), rng.uniform(0, 1.5, 100), rng.uniform(10, 14, 100)]
    np.testing.assert_allclose(cuboid_centre(np.vstack([rear, side])), [0.0, 0.75, 12.0], atol=0.1)
    ground = np.c_[rng.uniform(-5, 5, 300), np.full(300, 1.6), rng.uniform(0, 30, 300)]
    wall = np.c_[np.full(500, 6.0), rng.uniform(0, 1.6, 500), rng.uniform(0, 30, 500)]
    n, d = ground_plane(np.vstack([ground, wall]), 0.05, up=np.array([0.0, 1.0, 0.0]))
    assert abs(abs(n[1]) - 1.0) < 1e-3 and abs(abs(d) - 1.6) < 0.05


def test_camera_height_fixes_the_scale():
    rng = np.random.default_rng(5)
    poses = np.tile(np.eye(4), (6, 1, 1))
    poses[:, 2, 3] = np.arange(6) * 0.4  # a relative reconstruction: half of the true 0.8 m steps
    road = np.c_[rng.uniform(-4, 4, 400), np.full(400, 0.8), rng.uniform(2, 20, 400)]  # true 1.6 m below
    wall = np.c_[np.full(200, 3.5), rng.uniform(-2, 0.8, 200), rng.uniform(0, 20, 200)]
    xyz = np.vstack([road, wall])
    points = Points(xyz, np.zeros(len(xyz)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                    poses, np.ones(6, bool))
    n, d, height = estimate_ground(points)
    assert n[1] > 0.999 and d == pytest.approx(-0.8, abs=0.01) and height == pytest.approx(0.8, abs=0.01)
    scaled, factor = scale_by_camera_height(points, 1.6)
    assert factor == pytest.approx(2.0, rel=0.02)
    np.testing.assert_allclose(scaled.world_from_camera[:, 2, 3], np.arange(6) * 0.4 * factor)
    np.testing.assert_allclose(scaled.xyz, factor * xyz)


def test_sfm_subprocess_failure_is_a_clear_error(tmp_path):
    """Whatever stops the SfM subprocess (here: its inputs are missing) comes back as SfmError, not a crash."""
    K = np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]])
    with pytest.raises(SfmError, match=r"the reconstruction stopped \(exit status 1\): .*features\.npz"):
        sfm_main(tmp_path, [K], [(100, 80)], ["a.png"], np.eye(4)[None])
    assert "features.npz" in (tmp_path / "sfm.log").read_text()
