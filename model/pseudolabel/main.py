"""Pseudo 3D object labels from Structure-from-Motion (P3DTrack, Sec. 4.1, Alg. 1).

    features -> pairs -> matching (+ verification) -> triangulation (known poses) or mapping
    -> clustering (intra-, inter-frame) -> assignment to tracks -> targets per frame

Every stage writes its result into the output folder (features.npz, matches.npz,
sfm_points.npz, then labels.txt, points.ply, report.json), so a run can be inspected.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from model.formats.pseudolabels import format_pseudo_labels
from model.geometry import camera_centres
from model.pseudolabel import assign as assign_stage
from model.pseudolabel import clustering as clustering_stage
from model.pseudolabel import features as features_stage
from model.pseudolabel import matching as matching_stage
from model.pseudolabel import pairs as pairs_stage
from model.pseudolabel import scale as scale_stage
from model.pseudolabel import triangulation as triangulation_stage
from model.pseudolabel.clip import Clip

Progress = Callable[[float, str], None]


class ClipRefused(ValueError):
    """The clip cannot be reconstructed (e.g. the camera hardly moves); the message says why."""


@dataclass
class PseudoLabelConfig:
    features: features_stage.FeatureConfig = field(default_factory=features_stage.FeatureConfig)
    pairs: pairs_stage.PairsConfig = field(default_factory=pairs_stage.PairsConfig)
    matching: matching_stage.MatchingConfig = field(default_factory=matching_stage.MatchingConfig)
    triangulation: triangulation_stage.TriangulationConfig = field(
        default_factory=triangulation_stage.TriangulationConfig)
    clustering: clustering_stage.ClusteringConfig = field(default_factory=clustering_stage.ClusteringConfig)
    assign: assign_stage.AssignConfig = field(default_factory=assign_stage.AssignConfig)
    min_ego_motion: float = 1.0  # metres the camera must travel (known poses) to triangulate anything
    camera_height: float | None = None  # metres above the ground: the scale cue for clips without poses


@dataclass
class PseudoLabels:
    labels: list[assign_stage.Label]
    tracks: list[assign_stage.TrackLabel]
    points: triangulation_stage.Points
    clusters: list[np.ndarray]
    relative_scale: bool
    report: dict


def check_ego_motion(world_from_rig: np.ndarray, min_ego_motion: float) -> float:
    """The camera's largest displacement from its first position; refuses clips below the threshold."""
    centres = camera_centres(world_from_rig)
    travelled = float(np.linalg.norm(centres - centres[0], axis=1).max()) if len(centres) else 0.0
    if travelled < min_ego_motion:
        raise ClipRefused(f"ego-motion too small to reconstruct: the camera moves {travelled:.2f} m, "
                          f"at least {min_ego_motion:.2f} m is needed (min_ego_motion)")
    return travelled


def write_labels(path: Path, labels: list[assign_stage.Label]) -> None:
    """One line per labelled (frame, track): `frame track_id x y z`, camera frame, metres."""
    path.write_text(format_pseudo_labels([(lab.frame, lab.track_id, *lab.camera) for lab in labels]))


def write_ply(path: Path, points: triangulation_stage.Points, clusters: list[np.ndarray],
              tracks: list[assign_stage.TrackLabel]) -> None:
    """World-frame points; `track` is the track a point's cluster went to (-1: background or unassigned)."""
    from plyfile import PlyData, PlyElement

    track = np.full(len(points.xyz), -1, np.int32)
    for t in tracks:
        track[clusters[t.cluster]] = t.track_id
    palette = (np.random.default_rng(0).random((max([t.track_id for t in tracks], default=0) + 2, 3)) * 200 + 55)
    colour = np.where(track[:, None] >= 0, palette[np.maximum(track, 0)], 128).astype(np.uint8)
    vertex = np.empty(len(points.xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u1"), ("green", "u1"),
                                              ("blue", "u1"), ("track", "i4")])
    vertex["x"], vertex["y"], vertex["z"] = points.xyz.T
    vertex["red"], vertex["green"], vertex["blue"] = colour.T
    vertex["track"] = track
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))


def run(clip: Clip, out_dir: Path, config: PseudoLabelConfig | None = None,
        progress: Progress | None = None) -> PseudoLabels:
    """Label the static tracks of `clip`; writes labels.txt, points.ply and report.json into `out_dir`."""
    config = config or PseudoLabelConfig()
    out_dir.mkdir(parents=True, exist_ok=True)
    report_progress = progress or (lambda fraction, stage: None)
    seconds: dict[str, float] = {}
    start = time.perf_counter()

    def lap(stage: str) -> None:
        nonlocal start
        seconds[stage] = round(time.perf_counter() - start, 3)
        start = time.perf_counter()

    known = clip.poses is not None
    travelled = check_ego_motion(clip.poses, config.min_ego_motion) if known else None
    Ks = [clip.K_of(i) for i in range(clip.num_images)]
    sizes = [clip.sizes[int(c)] for c in clip.cameras]
    world_from_camera = clip.camera_poses(clip.poses) if known else None

    report_progress(0.0, "features")
    boxes = [np.array([b.box for b in image_boxes]).reshape(-1, 4) for image_boxes in clip.boxes]
    feats = features_stage.main(clip.image_paths, out_dir / features_stage.FILE, config.features, boxes)
    lap("features")
    report_progress(0.3, "matching")
    pairs = pairs_stage.main(clip.frames, config.pairs, clip.cameras)
    matches = matching_stage.main(feats, pairs, Ks, sizes, world_from_camera, config.features.kind,
                                  out_dir / matching_stage.FILE, config.matching, config.features.torch_threads)
    if not matches:
        raise ClipRefused("no image pair has enough verified matches: too little texture or overlap")
    lap("matching")
    report_progress(0.5, "triangulation" if known else "mapping")
    names = [f"{i:06d}_{p.name}" for i, p in enumerate(clip.image_paths)]
    try:
        points = triangulation_stage.main(out_dir, Ks, sizes, names, world_from_camera, config.triangulation)
    except triangulation_stage.SfmError as exc:
        raise ClipRefused(str(exc)) from exc
    scale = None
    if not known:
        points = scale_stage.to_first_camera(points)
        if config.camera_height is not None:
            try:
                points, scale = scale_stage.scale_by_camera_height(points, config.camera_height)
            except ValueError as exc:
                raise ClipRefused(str(exc)) from exc
    lap("triangulation" if known else "mapping")
    report_progress(0.8, "clustering")
    clusters = clustering_stage.main(clip, points, config.clustering)
    lap("clustering")
    report_progress(0.9, "assignment")
    relative = not known and scale is None
    ground = scale_stage.estimate_ground(points)
    # class sizes are metres: no completion of hidden sides and no size test in a relative-scale reconstruction
    assign_config = config.assign if not relative else replace(config.assign, complete_hidden=False,
                                                               max_size_ratio=None)
    tracks = assign_stage.assign(clip, points, clusters, assign_config, ground)
    labels = assign_stage.labels(clip, points, tracks, config.assign.min_depth)
    lap("assignment")

    write_labels(out_dir / "labels.txt", labels)
    write_ply(out_dir / "points.ply", points, clusters, tracks)
    all_tracks = assign_stage.track_ids(clip)
    report = {
        "images": clip.num_images,
        "registered_images": int(points.registered.sum()),
        "feature": config.features.kind,
        "relative_scale": relative,
        "scale_from_camera_height": scale,
        "ego_motion_m": travelled,
        "matched_pairs": len(matches),
        "points": len(points.xyz),
        "mean_reprojection_error": float(points.error.mean()) if len(points.error) else None,
        "clusters": len(clusters),
        "cluster_sizes": [len(c) for c in clusters],
        "tracks": len(all_tracks),
        "tracks_with_cluster": len(tracks),
        "tracks_labelled": sum(t.static for t in tracks),
        "coverage": sum(t.static for t in tracks) / max(len(all_tracks), 1),
        "labels": len(labels),
        "ground_camera_height": None if ground is None else round(ground[2], 3),
        "per_track": [{"track_id": t.track_id, "num_points": t.num_points, "consistency": round(t.consistency, 3),
                       "low_height": None if t.low_height is None else round(t.low_height, 3),
                       "size_ratio": None if t.size_ratio is None else round(t.size_ratio, 3),
                       "static": t.static, "world": [round(float(v), 3) for v in t.world]} for t in tracks],
        "seconds": seconds,
        "seconds_total": round(sum(seconds.values()), 3),
        "config": asdict(config),
    }
    (out_dir / "report.json").write_text(json.dumps(report, indent=2))
    report_progress(1.0, "done")
    return PseudoLabels(labels, tracks, points, clusters, relative, report)
