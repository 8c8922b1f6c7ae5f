"""Stage 6: clusters to tracks, the static test, and the 3D target of each labelled box.

A cluster goes to the track whose boxes hold most of its points (when only one track's
boxes hold any, that is the one). A point votes through its observations: the keypoint
that saw it lies in a box of that image; a keypoint inside several boxes votes for the
smallest, since a far object seen past a near one lies inside both boxes (reprojecting
every point into every box would hand far parked cars to the car driving ahead).

A track keeps its best-supported cluster, as one world position. The labeller cannot see
which objects move, so it asks the data: a static object's cluster projects over its box
in (nearly) every frame where the track is seen, it stands on the road, and its boxes are
no taller than its class would look at that depth; a moving object's points triangulate to
a position its boxes drift away from, or (driving along the camera's direction of travel)
to a phantom scaled away from the camera: under the road and too far for its boxes for
cars driving ahead, floating above it for oncoming ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from model.geometry import camera_centres, inside_boxes, invert_rigid, project, transform_points
from model.pseudolabel.clip import Clip
from model.pseudolabel.triangulation import Points


@dataclass
class AssignConfig:
    center: Literal["barycentre", "cuboid"] = "barycentre"
    # barycentre: metres; each point weighs 1 / its neighbours this close (the clustering's delta), so dense
    # faces do not pull the centre; 0: the plain mean
    density_radius: float = 0.5
    complete_hidden: bool = True  # cuboid: complete sides shorter than the class's typical size (CLASS_SIZES)
    min_consistency: float = 0.8  # share of the track's box centres that the cluster's projection must cover
    margin: float = 0.25  # the cluster's projection grows by this fraction of its size for the consistency test
    max_sink: float = 0.3  # camera heights: a cluster whose lowest points lie deeper under the road is a phantom
    max_float: float = 0.3  # camera heights: ... or whose lowest points float higher above it (unless out of view)
    low_percentile: float = 2.0  # "lowest points": this percentile of the cluster's heights
    test_min_depth: float = 5.0  # metres; nearer views (the camera passing the object) do not test consistency
    # the track's median box height over the height its class (CLASS_SIZES) would have at the target's depth may
    # not exceed this (boxes of static objects: at most 1.23 on the recipe's training clips; phantoms of cars
    # driving ahead: 1.30-1.94); None: no size test (a reconstruction without metric scale)
    max_size_ratio: float | None = 1.25
    min_depth: float = 0.5  # metres; no label for a frame where the target is not in front of the camera


@dataclass
class TrackLabel:
    track_id: int
    cluster: int  # index of the cluster it won
    world: np.ndarray  # (3,) target in the world frame
    num_points: int
    consistency: float  # share of the track's box centres covered by the cluster's projection
    low_height: float | None  # low_percentile height of the cluster above the road, camera heights (None: no road)
    size_ratio: float | None  # median box height over the class's height at the target's depth (None: not tested)
    static: bool


@dataclass
class Label:
    frame: int
    track_id: int
    camera: np.ndarray  # (3,) target in that frame's rig (camera) frame
    world: np.ndarray
    num_points: int


# Typical (h, w, l) per class in metres (KITTI training means, rounded): the hidden part of an object.
CLASS_SIZES: dict[str, tuple[float, float, float]] = {
    "Car": (1.53, 1.63, 3.88), "Van": (2.21, 1.90, 5.08), "Truck": (3.25, 2.59, 10.1),
    "Pedestrian": (1.76, 0.66, 0.84), "Person_sitting": (1.27, 0.59, 0.80), "Person": (1.76, 0.66, 0.84),
    "Cyclist": (1.74, 0.60, 1.76), "Tram": (3.53, 2.54, 16.1), "Misc": (1.91, 1.51, 3.58),
}


def _extend_away(lo: float, hi: float, size: float, away: float) -> tuple[float, float]:
    """Grow [lo, hi] to `size` on the side facing away from the viewer (away > 0: towards hi)."""
    if hi - lo >= size:
        return lo, hi
    return (lo, lo + size) if away > 0 else (hi - size, hi)


def cuboid_centre(xyz: np.ndarray, viewpoint: np.ndarray | None = None,
                  size: tuple[float, float, float] | None = None, step_deg: float = 1.0,
                  min_distance: float = 0.01) -> np.ndarray:
    """Centre of the circumscribed cuboid: vertical span (y) times the best ground rectangle (x-z).

    Points lie on the visible faces, often an L; the minimum-area rectangle of an L is
    ambiguous, so the rectangle's heading is the one that puts points closest to its edges
    (the closeness criterion of L-shape fitting). With a typical `size` (h, w, l) and the
    mean `viewpoint` of the cameras that saw the points, sides shorter than the class's are
    completed away from the cameras, where the unseen half of the object is (a parked car
    in a row shows only its rear).
    """
    ground = xyz[:, [0, 2]]
    angles = np.radians(np.arange(0.0, 90.0, step_deg))
    axes = np.stack([np.cos(angles), np.sin(angles)], 1)  # (A, 2): first rectangle axis per angle
    normals = np.stack([-axes[:, 1], axes[:, 0]], 1)
    along, across = ground @ axes.T, ground @ normals.T  # (N, A)

    def edge_distance(c: np.ndarray) -> np.ndarray:
        return np.minimum(c - c.min(0), c.max(0) - c)

    closeness = (1.0 / np.maximum(np.minimum(edge_distance(along), edge_distance(across)), min_distance)).sum(0)
    best = int(closeness.argmax())
    u, v = axes[best], normals[best]
    (a_lo, a_hi), (b_lo, b_hi) = (along[:, best].min(), along[:, best].max()), (across[:, best].min(),
                                                                                  across[:, best].max())
    y_lo, y_hi = xyz[:, 1].min(), xyz[:, 1].max()
    if size is not None and viewpoint is not None:
        _, w, length = size
        seen_a, seen_b = a_hi - a_lo, b_hi - b_lo
        # the longer seen side is the length if it is longer than the object is wide, else its width
        longest_is_length = max(seen_a, seen_b) > 1.2 * w
        a_is_length = (seen_a >= seen_b) == longest_is_length
        size_a, size_b = (length, w) if a_is_length else (w, length)
        eye = viewpoint[[0, 2]]
        a_lo, a_hi = _extend_away(a_lo, a_hi, size_a, (a_lo + a_hi) / 2 - eye @ u)
        b_lo, b_hi = _extend_away(b_lo, b_hi, size_b, (b_lo + b_hi) / 2 - eye @ v)
    cx, cz = (a_lo + a_hi) / 2 * u + (b_lo + b_hi) / 2 * v
    return np.array([cx, (y_lo + y_hi) / 2.0, cz])


def barycentre(xyz: np.ndarray, radius: float) -> np.ndarray:
    """Mean of the points, each weighted by one over the number of points within `radius` of it.

    SfM samples an object's faces unevenly: the rear of a parked car, seen from afar for many
    frames and at many scales, collects as many points as its side, which is 2-3 times larger
    and seen only while passing. The plain mean is pulled towards the densest face (up to half
    a car length in front of the centre); weighting by inverse local density gives every part
    of the surface the same say. radius <= 0: the plain mean.
    """
    if radius <= 0 or len(xyz) < 2:
        return xyz.mean(0)
    weight = 1.0 / cKDTree(xyz).query_ball_point(xyz, radius, return_length=True)
    return weight @ xyz / weight.sum()


def target(xyz: np.ndarray, config: AssignConfig, viewpoint: np.ndarray | None = None,
           size: tuple[float, float, float] | None = None) -> np.ndarray:
    if config.center == "barycentre":
        return barycentre(xyz, config.density_radius)
    return cuboid_centre(xyz, viewpoint, size)


def viewpoint(points: Points, ids: np.ndarray) -> np.ndarray:
    """Mean centre of the cameras that observed the points `ids`."""
    seen = np.isin(points.obs_point, ids)
    return camera_centres(points.world_from_camera[points.obs_image[seen]]).mean(0)


def cut_at_bottom(clip: Clip, track_id: int) -> bool:
    """Most of the track's boxes touch the image's bottom edge: its lowest part is out of view."""
    touching = [b.box[3] >= clip.sizes[int(clip.cameras[i])][1] - 2 for i, boxes in enumerate(clip.boxes)
                for b in boxes if b.track_id == track_id]
    return bool(touching) and float(np.mean(touching)) >= 0.5


def track_classes(clip: Clip) -> dict[int, str]:
    """The most frequent class of each track's boxes."""
    counts: dict[int, dict[str, int]] = {}
    for boxes in clip.boxes:
        for b in boxes:
            counts.setdefault(b.track_id, {}).setdefault(b.cls, 0)
            counts[b.track_id][b.cls] += 1
    return {t: max(c, key=c.get) for t, c in counts.items()}


def track_ids(clip: Clip) -> np.ndarray:
    return np.unique([b.track_id for boxes in clip.boxes for b in boxes]).astype(np.int64)


def _smallest_box(uv: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Per pixel, the index of the smallest box holding it; -1 where none does."""
    inside = inside_boxes(uv, boxes)
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    best = np.where(inside, area, np.inf).argmin(1)
    return np.where(inside.any(1), best, -1)


def vote(clip: Clip, points: Points, clusters: list[np.ndarray]) -> np.ndarray:
    """(clusters, tracks) count of each cluster's observations inside each track's boxes."""
    tracks = track_ids(clip)
    votes = np.zeros((len(clusters), len(tracks)), np.int64)
    owner = np.full(len(points.xyz), -1)
    for c, ids in enumerate(clusters):
        owner[ids] = c
    obs_owner = owner[points.obs_point]
    for image, boxes in enumerate(clip.boxes):
        obs = np.flatnonzero((points.obs_image == image) & (obs_owner >= 0))
        if not boxes or len(obs) == 0:
            continue
        box = _smallest_box(points.obs_uv[obs], np.array([b.box for b in boxes]))
        columns = np.searchsorted(tracks, [b.track_id for b in boxes])
        hit = box >= 0
        np.add.at(votes, (obs_owner[obs[hit]], columns[box[hit]]), 1)
    return votes


def views(clip: Clip, points: Points, track_id: int, world: np.ndarray, min_depth: float
          ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """(box, cam_from_world, K, target depth) of each registered image where the track has a box and the
    target lies at least `min_depth` in front of the camera."""
    for image, boxes in enumerate(clip.boxes):
        mine = [b.box for b in boxes if b.track_id == track_id]
        if not mine or not points.registered[image]:
            continue
        cam_from_world = invert_rigid(points.world_from_camera[image])
        depth = float(transform_points(cam_from_world, world[None])[0, 2])
        if depth >= min_depth:
            yield np.asarray(mine[0], float), cam_from_world, clip.K_of(image), depth


def consistency(clip: Clip, points: Points, track_id: int, world: np.ndarray, cluster_xyz: np.ndarray,
                config: AssignConfig) -> float:
    """Share of the track's boxes (registered images, target at least test_min_depth away) whose
    centre lies inside the cluster's projection (its bounding box, grown by `margin`).

    Boxes hold only the visible part of an object (a parked car far down the row shows its
    roof), but that part is always inside the whole object's projection; an object that moved
    by more than half its size since its points were triangulated is not.
    """
    hits, seen = 0, 0
    for box, cam_from_world, K, _ in views(clip, points, track_id, world, config.test_min_depth):
        spread, _ = project(transform_points(cam_from_world, cluster_xyz), K)
        spread = spread[np.isfinite(spread).all(1)]
        seen += 1
        if len(spread) == 0:
            continue
        lo, hi = spread.min(0), spread.max(0)
        lo, hi = lo - config.margin * (hi - lo), hi + config.margin * (hi - lo)
        centre = np.array([[(box[0] + box[2]) / 2, (box[1] + box[3]) / 2]])
        hits += bool(inside_boxes(centre, np.array([[lo[0], lo[1], hi[0], hi[1]]]))[0, 0])
    return hits / max(seen, 1)


def size_ratio(clip: Clip, points: Points, track_id: int, world: np.ndarray, height: float,
               min_depth: float) -> float | None:
    """Median over the track's boxes of box height / (f * class height / target depth).

    A box holds at most the whole object (a little more when seen from above), so a static object's ratio
    is about 1 or less (occluded, cut by the image edge). A phantom of a car driving ahead lies s times too
    far and projects consistently in every frame, but its boxes are s times taller than a car there: the
    test the projection cannot make.
    """
    ratios = [(box[3] - box[1]) * depth / (K[1, 1] * height)
              for box, _, K, depth in views(clip, points, track_id, world, min_depth)]
    return float(np.median(ratios)) if ratios else None


def assign(clip: Clip, points: Points, clusters: list[np.ndarray], config: AssignConfig,
           ground: tuple[np.ndarray, float, float] | None = None) -> list[TrackLabel]:
    """One TrackLabel per track that won a cluster (static or not: the report counts both).

    `ground` is (n, d, camera height) of the road plane n.x + d = 0 with n pointing down.
    """
    votes = vote(clip, points, clusters)
    tracks = track_ids(clip)
    best: dict[int, tuple[int, int]] = {}  # track column -> (support, cluster)
    for c in range(len(clusters)):
        if votes[c].max() == 0:
            continue
        column = int(votes[c].argmax())
        if votes[c, column] > best.get(column, (0, -1))[0]:
            best[column] = (int(votes[c, column]), c)
    classes = track_classes(clip)
    out = []
    for column, (_, c) in sorted(best.items()):
        track_id = int(tracks[column])
        xyz = points.xyz[clusters[c]]
        dims = CLASS_SIZES.get(classes[track_id])
        world = target(xyz, config, viewpoint(points, clusters[c]), dims if config.complete_hidden else None)
        share = consistency(clip, points, track_id, world, xyz, config)
        low = None if ground is None else \
            float(np.percentile(-(xyz @ ground[0] + ground[1]), config.low_percentile) / ground[2])
        grounded = low is None or -config.max_sink <= low and (low <= config.max_float or cut_at_bottom(clip, track_id))
        ratio = None if config.max_size_ratio is None or dims is None else \
            size_ratio(clip, points, track_id, world, dims[0], config.min_depth)
        sized = ratio is None or ratio <= config.max_size_ratio
        out.append(TrackLabel(track_id, c, world, len(clusters[c]), share, low, ratio,
                              share >= config.min_consistency and grounded and sized))
    return out


def labels(clip: Clip, points: Points, tracks: list[TrackLabel], min_depth: float) -> list[Label]:
    """o_j^t*: the static tracks' world targets in the rig frame of every frame where the track has a box."""
    world_from_rig = points.world_from_camera @ np.stack(
        [invert_rigid(clip.rig_from_camera[int(c)]) for c in clip.cameras])
    static = {t.track_id: t for t in tracks if t.static}
    out: dict[tuple[int, int], Label] = {}
    for image, boxes in enumerate(clip.boxes):
        if not points.registered[image]:
            continue
        rig_from_world = invert_rigid(world_from_rig[image])
        for b in boxes:
            t = static.get(b.track_id)
            key = (int(clip.frames[image]), b.track_id)
            if t is None or key in out:
                continue
            camera = transform_points(rig_from_world, t.world[None])[0]
            if camera[2] >= min_depth:
                out[key] = Label(key[0], b.track_id, camera, t.world, t.num_points)
    return [out[k] for k in sorted(out)]
