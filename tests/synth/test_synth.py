"""The synthetic clips: exact, self-consistent ground truth that the project's own readers load."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from typer.testing import CliRunner

from model.formats import kitti, mot
from model.synth import generate, load_camera, preset
from model.synth.generate import occlusion_level
from server.cli import app

SEQ = "0000"


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The `small` preset: 20 frames of 320x96."""
    return generate(preset("small", seed=7), tmp_path_factory.mktemp("synth") / "small")


def box_corners(obj: kitti.KittiObject) -> np.ndarray:
    """The 8 corners of a KITTI label's 3D box in the camera frame (the devkit's convention)."""
    h, w, length = obj.dims
    x = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2
    y = np.array([0, 0, 0, 0, -1, -1, -1, -1]) * h
    z = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * w / 2
    c, s = math.cos(obj.rotation_y), math.sin(obj.rotation_y)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return (rot @ np.stack([x, y, z])).T + np.array(obj.location)


def project(p2: np.ndarray, points: np.ndarray) -> np.ndarray:
    uvw = np.c_[points, np.ones(len(points))] @ p2.T
    return uvw[:, :2] / uvw[:, 2:]


def iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    config = preset("small", frames=4, seed=11)
    done: list[float] = []
    generate(config, tmp_path / "a", progress=done.append)
    assert done == [0.25, 0.5, 0.75, 1.0]
    generate(config, tmp_path / "b", workers=2)  # parallel rendering writes the same bytes
    generate(preset("small", frames=4, seed=12), tmp_path / "c")
    a, b, c = (tree_bytes(tmp_path / name) for name in "abc")
    assert a.keys() == b.keys() and len(a) > 10
    assert a == b
    assert a["training/image_02/0000/000000.png"] != c["training/image_02/0000/000000.png"]
    generate(preset("small", frames=2, seed=11), tmp_path / "a")  # a shorter re-render leaves no stale frames
    assert kitti.load_sequence(tmp_path / "a", SEQ, require_labels=True).num_frames == 2
    assert len(list((tmp_path / "a" / "mot" / "train" / f"SYN-{SEQ}" / "img1").iterdir())) == 2


def test_outputs_load_with_project_readers(clip: Path) -> None:
    seq = kitti.load_sequence(clip.parent, SEQ, require_labels=True)
    assert seq.num_frames == 20 and seq.image_size == (320, 96)
    assert np.allclose(seq.p2, seq.K @ np.eye(3, 4))
    assert seq.poses is not None and seq.poses.shape == (20, 4, 4)
    assert {o.type for o in seq.labels} <= {"Car", "Van", "Pedestrian"} and len(seq.labels) > 50
    mot_seq = mot.load_sequence(clip.parent / "mot" / "train" / f"SYN-{SEQ}")
    assert (mot_seq.num_frames, mot_seq.image_size, mot_seq.frame_rate) == (20, (320, 96), 10)
    assert len(mot_seq.image_paths) == 20 and len(mot_seq.gt) == len(seq.labels)
    by_key = {(o.frame + 1, o.track_id + 1): o for o in seq.labels}
    for row in mot_seq.gt:
        x1, y1, x2, y2 = by_key[(row.frame, row.track_id)].bbox
        assert np.allclose(row.box, (x1, y1, x2, y2), atol=0.01)
    assert mot_seq.image_paths[0].read_bytes() == seq.image_paths[0].read_bytes()
    video = cv2.VideoCapture(str(clip.parent / "video" / f"{SEQ}.mp4"))
    frames = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, first = video.read()
    assert ok and first.shape == (96, 320, 3) and frames == 20


def test_projected_3d_boxes_match_2d_boxes(clip: Path) -> None:
    seq = kitti.load_sequence(clip.parent, SEQ, require_labels=True)
    width, height = seq.image_size
    checked = 0
    for obj in seq.labels:
        uv = project(seq.p2, box_corners(obj))
        projected = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
        big = min(obj.bbox[2] - obj.bbox[0], obj.bbox[3] - obj.bbox[1]) >= 15  # pixel rounding stays small
        if obj.occluded == 0 and obj.truncated == 0.0 and big:
            assert iou(projected, obj.bbox) >= 0.9, obj
            checked += 1
        elif obj.truncated == 0.0:  # the visible part lies inside the projection
            slack = 1.5  # the fill takes pixels whose centre is within about a pixel of the outline
            assert obj.bbox[0] >= projected[0] - slack and obj.bbox[2] <= projected[2] + slack, obj
            assert obj.bbox[1] >= projected[1] - slack and obj.bbox[3] <= projected[3] + slack, obj
        assert 0 <= obj.bbox[0] <= obj.bbox[2] <= width - 1 and 0 <= obj.bbox[1] <= obj.bbox[3] <= height - 1
    assert checked >= 10


def test_static_objects_stay_put_in_the_world(clip: Path) -> None:
    seq = kitti.load_sequence(clip.parent, SEQ, require_labels=True)
    objects = json.loads((clip / "objects" / f"{SEQ}.json").read_text())
    assert any(o["moving"] for o in objects.values()) and any(not o["moving"] for o in objects.values())
    static_checked = moved = 0
    first_seen: dict[int, np.ndarray] = {}
    for obj in seq.labels:
        world = seq.poses[obj.frame] @ np.r_[obj.center_3d, 1.0]
        entry = objects[str(obj.track_id)]
        assert entry["class"] == obj.type and np.allclose(entry["dims"], obj.dims, atol=1e-5)
        if not entry["moving"]:
            assert np.allclose(world[:3], entry["world_center"], atol=1e-4), obj
            static_checked += 1
        elif obj.track_id in first_seen and np.linalg.norm(world[:3] - first_seen[obj.track_id]) > 1.0:
            moved += 1
        first_seen.setdefault(obj.track_id, world[:3])
    assert static_checked > 20 and moved > 5


def test_occlusion_levels_agree_with_id_buffer(clip: Path) -> None:
    seq = kitti.load_sequence(clip.parent, SEQ, require_labels=True)
    visibility = {(r.frame - 1, r.track_id - 1): r.visibility
                  for r in mot.read_gt(clip.parent / "mot" / "train" / f"SYN-{SEQ}" / "gt" / "gt.txt")}
    levels_seen, compared = set(), 0
    width, height = seq.image_size
    pixel_centres = np.stack(np.meshgrid(np.arange(width), np.arange(height)), -1).reshape(-1, 2)
    for frame, objs in seq.labels_by_frame().items():
        ids = cv2.imread(str(clip / "instance_02" / SEQ / f"{frame:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert ids.dtype == np.uint16
        for obj in objs:
            own = ids == obj.track_id + 1
            ys, xs = np.nonzero(own)
            assert len(xs) >= 12
            # The 2D box is the box of the visible pixels.
            assert np.allclose(obj.bbox, (max(xs.min() - 0.5, 0), max(ys.min() - 0.5, 0),
                                          min(xs.max() + 0.5, width - 1), min(ys.max() + 0.5, height - 1)))
            assert obj.occluded == occlusion_level(visibility[(frame, obj.track_id)])
            levels_seen.add(obj.occluded)
            if obj.truncated > 0 or box_corners(obj)[:, 2].min() < 0.5:
                continue
            # Independently: the share of the projected 3D box silhouette that shows this object's id.
            hull = cv2.convexHull(project(seq.p2, box_corners(obj)).astype(np.float32))[:, 0]
            inside = MplPath(hull).contains_points(pixel_centres).reshape(ids.shape)
            area = int(inside.sum())
            if area < 150:
                continue
            fraction = float(own[inside].sum()) / area
            assert abs(fraction - visibility[(frame, obj.track_id)]) < 0.08, obj
            if abs(fraction - 0.95) > 0.1 and abs(fraction - 0.5) > 0.1:
                assert occlusion_level(fraction) == obj.occluded, obj
            compared += 1
    assert compared > 20 and levels_seen == {0, 1, 2}


def test_poses_are_rigid_and_follow_the_road(clip: Path) -> None:
    poses = kitti.read_poses(clip / "poses" / f"{SEQ}.txt")
    rotations = poses[:, :3, :3]
    assert np.allclose(rotations @ rotations.transpose(0, 2, 1), np.eye(3), atol=1e-6)
    assert np.allclose(np.linalg.det(rotations), 1.0, atol=1e-6)
    assert np.allclose(poses[0], np.eye(4), atol=1e-9)
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert np.allclose(step, 8.0 / 10.0, rtol=0.1)  # ego speed / fps
    assert poses[-1, 2, 3] > 14.0  # forward along z


def test_scene_has_look_alikes_occlusion_truncation(clip: Path) -> None:
    objects = json.loads((clip / "objects" / f"{SEQ}.json").read_text())
    groups = [o["look_group"] for o in objects.values() if o["class"] != "Pedestrian"]
    assert any(groups.count(g) >= 2 for g in groups)
    labels = kitti.read_labels(clip / "label_02" / f"{SEQ}.txt")
    assert any(o.truncated > 0.1 for o in labels) and any(o.type == "Pedestrian" for o in labels)


def test_objects_leave_and_reenter_view(tmp_path: Path) -> None:
    split = generate(preset("small", frames=60, seed=2, write_mot=False, write_video=False,
                            write_instances=False), tmp_path)
    objects = json.loads((split / "objects" / f"{SEQ}.json").read_text())
    frames: dict[int, list[int]] = {}
    for obj in kitti.read_labels(split / "label_02" / f"{SEQ}.txt"):
        frames.setdefault(obj.track_id, []).append(obj.frame)
    gaps = [tid for tid, seen in frames.items() if max(seen) - min(seen) + 1 > len(seen)]
    moving = [objects[str(tid)]["moving"] for tid in gaps]
    assert any(moving) and not all(moving)


def test_surround_cameras_share_track_ids_and_world(tmp_path: Path) -> None:
    config = preset("small", frames=3, cameras=("front", "front_left", "front_right"), write_mot=False,
                    write_video=False)
    split = generate(config, tmp_path)
    rig = json.loads((split / "rig" / f"{SEQ}.json").read_text())["cameras"]
    assert [rig[c]["folder"] for c in config.cameras] == ["image_02", "image_03", "image_04"]
    forward = {cam: np.array(rig[cam]["front_from_camera"])[:3, 2] for cam in config.cameras}
    assert forward["front_left"][0] < -0.5 and forward["front_right"][0] > 0.5 and forward["front"][2] == 1.0
    views = {cam: load_camera(split, SEQ, cam) for cam in config.cameras}
    world: dict[tuple[int, int], list[np.ndarray]] = {}
    for cam, view in views.items():
        assert view.num_frames == 3 and view.labels
        front_from_cam = np.array(rig[cam]["front_from_camera"])
        assert np.allclose(view.poses, views["front"].poses @ front_from_cam, atol=1e-6)
        for obj in view.labels:
            point = (view.poses[obj.frame] @ np.r_[obj.center_3d, 1])[:3]
            world.setdefault((obj.frame, obj.track_id), []).append(point)
    shared = [points for points in world.values() if len(points) > 1]
    assert shared
    for points in shared:  # the same object, seen by two cameras, sits at one world point
        assert np.allclose(points[0], points[1:], atol=1e-3)


def test_cli_writes_clip_and_rejects_bad_size(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["synth", "--out", str(tmp_path), "--preset", "small", "--frames", "2",
                                 "--size", "160x48", "--seed", "5", "--no-video", "--pedestrians", "0",
                                 "--seq", "0007", "--sequences", "2"])
    assert result.exit_code == 0, result.output
    first, second = (kitti.load_sequence(tmp_path, name) for name in ("0007", "0008"))
    assert first.image_size == (160, 48) and first.num_frames == 2 == second.num_frames
    assert first.image_paths[0].read_bytes() != second.image_paths[0].read_bytes()  # seeds 5 and 6
    assert json.loads((tmp_path / "training" / "rig" / "0008.json").read_text())["config"]["seed"] == 6
    assert not (tmp_path / "video").exists()
    assert all(o.type != "Pedestrian" for o in first.labels + second.labels)
    bad = runner.invoke(app, ["synth", "--out", str(tmp_path / "x"), "--size", "wide"])
    assert bad.exit_code != 0 and "WIDTHxHEIGHT" in bad.output
    bad = runner.invoke(app, ["synth", "--out", str(tmp_path / "x"), "--moving", "-2"])
    assert bad.exit_code != 0 and "moving" in bad.output
    bad = runner.invoke(app, ["synth", "--out", str(tmp_path / "x"), "--cameras", "front_left"])
    assert bad.exit_code != 0 and "front" in bad.output
    assert not (tmp_path / "x").exists()


def test_camera_effects_change_pixels_not_truth(tmp_path: Path) -> None:
    config = preset("small", frames=3, seed=4, write_mot=False, write_video=False)
    plain = generate(config, tmp_path / "plain")
    effects = generate(replace(config, noise=6.0, blur=1.0, lighting=0.5), tmp_path / "effects")
    label = f"label_02/{SEQ}.txt"
    assert (plain / label).read_text() == (effects / label).read_text()
    images = [[cv2.imread(str(split / "image_02" / SEQ / f"{frame:06d}.png")).astype(np.float32)
               for frame in range(3)] for split in (plain, effects)]
    # Blur removes detail, noise adds it back as grain: the residual against the plain render is large.
    assert np.abs(images[1][0] - images[0][0]).mean() > 3.0
    gains = [images[1][f].mean() / images[0][f].mean() for f in range(3)]
    assert gains[0] == pytest.approx(1.0, abs=0.03) and gains[2] > gains[0] + 0.05  # brightness drifts


def test_stereo_camera_is_kittis_image_03(tmp_path: Path) -> None:
    """stereo_right: parallel to the front camera, 0.54 m to its right, written as image_03 with P3 in the
    front calib (as KITTI); the front camera's files are those of a clip without it."""
    base = preset("small", frames=2, write_mot=False, write_video=False, write_instances=False)
    mono = generate(base, tmp_path / "mono")
    split = generate(replace(base, cameras=("front", "stereo_right")), tmp_path / "stereo")
    for name in ("image_02/0000/000001.png", f"label_02/{SEQ}.txt", f"poses/{SEQ}.txt"):
        assert (split / name).read_bytes() == (mono / name).read_bytes()
    front = kitti.load_sequence(split, SEQ, require_labels=True)
    K, offset = kitti.intrinsics_from_p2(front.calib["P3"])
    np.testing.assert_allclose(K, front.K)
    np.testing.assert_allclose(offset, [-0.54, 0.0, 0.0], atol=1e-9)
    assert len(list((split / "image_03" / SEQ).glob("*.png"))) == 2
    right = load_camera(split, SEQ, "stereo_right")
    np.testing.assert_allclose(right.poses[:, :3, 3] - front.poses[:, :3, 3],
                               front.poses[:, :3, 0] * 0.54, atol=1e-9)  # 0.54 m along the camera's x
    with pytest.raises(ValueError, match="share an image folder"):
        preset("small", cameras=("front", "front_left", "stereo_right"))
