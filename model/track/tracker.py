"""The online P3DTrack tracker: DeepSORT-like tracklets, ByteTrack's score stages, a final IoU stage.

Per frame: predict every tracklet (3D Kalman filter in the world frame when poses are given,
else in the camera frame; a 2D box filter when boxes are all there is, or for the 2D motion gate), build one
(T, N) similarity and one (T, N) "allowed" matrix for all pairs, then match in three stages on
slices of them: high-score detections, low-score detections, and IoU on what is left.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from model.geometry import transform_points
from model.track.config import TrackerConfig
from model.track.kalman import BatchKalman, BoxKalman, box_to_xyah, white_noise_q
from model.track.scoring import GeometricScorer, PairGeometry, Scorer
from model.types import Detections, TrackState


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in a (T, 4) with every box in b (N, 4), x1 y1 x2 y2."""
    wh = np.maximum(np.minimum(a[:, None, 2:], b[None, :, 2:]) - np.maximum(a[:, None, :2], b[None, :, :2]), 0)
    inter = wh[..., 0] * wh[..., 1]
    size_a, size_b = a[:, 2:] - a[:, :2], b[:, 2:] - b[:, :2]
    area_a, area_b = size_a[:, 0] * size_a[:, 1], size_b[:, 0] * size_b[:, 1]
    return inter / np.maximum(area_a[:, None] + area_b - inter, 1e-9)


def mahalanobis2(mean: np.ndarray, cov_inv: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Squared distances (T, N) of measurements z (N, D) from predictions mean (T, D), given the inverses
    (T, D, D) of the innovation covariances."""
    diff = z[None] - mean[:, None]
    return ((diff @ cov_inv) * diff).sum(axis=2)


_Z_AXIS = np.array([0.0, 0.0, 1.0])


def _to_camera(points: np.ndarray, pose: np.ndarray | None) -> np.ndarray:
    """Points (N, 3) of the filter's frame in the camera frame: the world frame is undone when the pose
    (world_from_camera) is known, else the filter already works in the camera frame."""
    return points if pose is None else (points - pose[:3, 3]) @ pose[:3, :3]


class Tracklet:
    """One tracked object's identity and averaged appearance; its filters, counters and last detection
    are rows of the tracker's arrays."""

    def __init__(self, track_id: int):
        self.id = track_id
        self.embedding: np.ndarray | None = None
        self.count = 0

    def add_appearance(self, embedding: np.ndarray, ema: float | None) -> None:
        """Fold a matched detection's embedding into the plain average (or the EMA)."""
        e = embedding / max(float(np.linalg.norm(embedding)), 1e-12)
        if self.embedding is None:
            self.embedding = e
        elif ema is None:
            self.embedding = (self.embedding * self.count + e) / (self.count + 1)
        else:
            self.embedding = ema * self.embedding + (1 - ema) * e
        self.count += 1


class Tracker:
    """Frame-by-frame tracker; `update` takes one frame's detections and its camera pose, if any."""

    def __init__(self, config: TrackerConfig | None = None, scorer: Scorer | None = None):
        self.config = config or TrackerConfig()
        self.scorer = scorer or GeometricScorer()
        self.gate3d = float(chi2.ppf(self.config.gate_prob, 3))
        self.gate2d = float(chi2.ppf(self.config.gate_prob, 4))
        self.q3d = white_noise_q(self.config.accel_std)
        self.iso_noise = self.config.meas_std**2 * np.eye(3)
        self.log_det_iso = 4 * np.log(self.config.meas_std)
        self.reset()

    @property
    def has3d(self) -> np.ndarray:
        return self.book[:, 0].astype(bool)

    @property
    def since(self) -> np.ndarray:
        return self.book[:, 1]

    @property
    def confirmed(self) -> np.ndarray:
        return self.book[:, 3].astype(bool)

    def reset(self) -> None:
        self.tracks: list[Tracklet] = []
        self.kf3d, self.kfbox = BatchKalman(3), BoxKalman()
        self.box_filter: bool | None = None  # decided on the first frame, see `update`
        # per tracklet: has a 3D filter, frames since last matched, matches so far, confirmed, id, class
        self.book = np.zeros((0, 6), int)
        self.last = np.zeros((0, 5))  # per tracklet: last matched box (x1 y1 x2 y2) and score
        self.frame = -1
        self.next_id = 1

    def _noise(self, centers_cam: np.ndarray, pose: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Covariances (M, 3, 3), in the filter's frame, of centres measured at camera-frame points, and their
        log determinants: s^2 I, plus extra variance along the camera's z axis (the line of sight, nearly)
        growing with depth, as depth from a detector or from pseudo labels is worse far away."""
        s = self.config.meas_std
        along = s + self.config.meas_depth_rel * np.abs(centers_cam[:, 2])
        z_axis = pose[:3, 2] if pose is not None else _Z_AXIS
        cov = (along**2 - s**2)[:, None, None] * (z_axis[:, None] * z_axis) + self.iso_noise
        return cov, 2 * np.log(along) + self.log_det_iso

    @staticmethod
    def _measurements(dets: Detections, pose: np.ndarray | None) -> np.ndarray | None:
        """Detection centres in the filter's frame (the world frame when the pose is known)."""
        if dets.centers is None:
            return None
        c = dets.centers.astype(np.float64)
        return c if pose is None else transform_points(pose, c)

    def _pairs(self, dets: Detections, centers: np.ndarray | None, pose: np.ndarray | None, iou: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Similarity (T, N) and allowed pairs of the score stages, and the appearance gate alone (the
        final IoU stage skips the motion gate, never the appearance gate); `iou` (T, N) of the tracklets'
        expected boxes with the detections'."""
        cfg = self.config
        shape = (len(self.tracks), len(dets))
        d2, cam, motion_ok = None, None, np.ones(shape, bool)
        if centers is not None and self.has3d.any():
            d2 = mahalanobis2(self.kf3d.mean, self.s3d_inv, centers)
            cam = self.pred_cam
            if not self.has3d.all():  # NaN rows: tracklets started without a centre, the 3D term cannot judge
                d2[~self.has3d] = np.nan
                cam = np.where(self.has3d[:, None], cam, np.nan)
            if cfg.motion == "kf3d":
                motion_ok &= ~(d2 > self.gate3d)
        if cfg.motion == "kf2d" or (cfg.motion == "kf3d" and cfg.box_gate):
            motion_ok &= self._box_gate(dets, iou)
        seen = (self.since == 1)[:, None]
        if cfg.recent_iou > 0:
            motion_ok |= seen & (iou >= cfg.recent_iou)
        geometry = PairGeometry(d2, cam, self.s3d_spread if d2 is not None else None, motion_ok)
        scores = self.scorer.scores(self.tracks, dets, geometry, cfg)
        appearance, sim3d = scores.appearance, scores.sim3d
        appearance_ok = np.ones(shape, bool)
        if scores.appearance_gate is not None:
            appearance_ok = scores.appearance_gate >= cfg.appearance_gate
            if cfg.recent_appearance_iou > 0:
                appearance_ok |= seen & (iou >= cfg.recent_appearance_iou)
        allowed = motion_ok & appearance_ok
        if appearance is None and sim3d is None:
            sim = iou
            allowed &= sim >= cfg.iou_threshold
        elif sim3d is None:
            sim = appearance
        elif appearance is None:
            sim = sim3d if self.has3d.all() else np.nan_to_num(sim3d)
        else:
            sim = np.where(np.isnan(sim3d), appearance, cfg.alpha * sim3d + (1 - cfg.alpha) * appearance)
        return sim, allowed, appearance_ok

    def _box_gate(self, dets: Detections, iou: np.ndarray) -> np.ndarray:
        """Pairs (T, N) inside the box filter's gate; with `lost_gate_hits`, a lost tracklet the 3D gate
        also judges needs only its box's place and height (three dimensions, the 3D gate's quantile) or the
        IoU stage's overlap."""
        cfg = self.config
        diff = box_to_xyah(dets.boxes.astype(np.float64))[None] - self.kfbox.x[:, None]
        part = diff**2 / self.sbox[:, None]
        ok = part.sum(axis=2) <= self.gate2d
        if cfg.motion == "kf3d" and cfg.lost_gate_hits > 0 and dets.centers is not None:
            lost = (self.since > 1) & self.has3d & (self.book[:, 2] >= cfg.lost_gate_hits)
            ok[lost] = (part[lost][..., [0, 1, 3]].sum(axis=2) <= self.gate3d) | (iou[lost] >= cfg.iou_threshold)
        return ok

    def _boxes(self) -> np.ndarray:
        """Where each tracklet's box is expected this frame: the box filter's prediction, or its last box."""
        return self.kfbox.boxes if self.box_filter else self.last[:, :4]

    @staticmethod
    def _match(sim: np.ndarray, allowed: np.ndarray, rows: np.ndarray, cols: np.ndarray
               ) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray]:
        """Hungarian matching of rows x cols, given their (len(rows), len(cols)) similarity and allowed
        pairs; returns matches and what stays unmatched."""
        if len(rows) == 0 or len(cols) == 0:
            return [], rows, cols
        if allowed.sum(axis=0).max() <= 1 and allowed.sum(axis=1).max() <= 1:
            r, c = np.nonzero(allowed)  # no pair competes for a row or column: Hungarian would take them all
        else:
            cost = 1.0 - sim
            cost[~allowed] = 1e6
            r, c = linear_sum_assignment(cost)
            keep = allowed[r, c]
            r, c = r[keep], c[keep]
        free_rows, free_cols = np.ones(len(rows), bool), np.ones(len(cols), bool)
        free_rows[r], free_cols[c] = False, False
        return list(zip(rows[r].tolist(), cols[c].tolist())), rows[free_rows], cols[free_cols]

    def _predict(self, pose: np.ndarray | None) -> None:
        """Predict all filters, and invert their innovation covariances once for gating, similarity and
        update; the measurement noise is taken at the predicted state (DeepSORT does so for boxes)."""
        self.book[:, 1] += 1
        if not self.tracks:
            self.s3d_inv, self.sbox = np.zeros((0, 3, 3)), np.zeros((0, 4))
            return
        self.kf3d.predict(self.q3d)
        if self.box_filter:
            self.kfbox.predict()
            self.sbox = self.kfbox.innovation_var()
        self.pred_cam = _to_camera(self.kf3d.mean, pose)
        noise, log_det_r = self._noise(self.pred_cam, pose)
        s3d = self.kf3d.cov + noise
        if not self.has3d.all():
            s3d[~self.has3d] = np.eye(3)  # rows without a centre yet: never read, kept invertible
        self.s3d_inv = np.linalg.inv(s3d)
        self.s3d_spread = np.log(np.linalg.det(s3d)) - log_det_r

    def _associate(self, dets: Detections, centers: np.ndarray | None, pose: np.ndarray | None
                   ) -> tuple[list[tuple[int, int]], np.ndarray]:
        """The three stages; returns (tracklet, detection) matches and the unmatched high-score detections."""
        cfg = self.config
        high = np.flatnonzero(dets.scores >= cfg.high_score)
        if not self.tracks or not len(dets):
            return [], high
        iou = box_iou(self._boxes(), dets.boxes)
        sim, allowed, appearance_ok = self._pairs(dets, centers, pose, iou)
        matches, rows, high = self._match(sim[:, high], allowed[:, high], np.arange(len(self.tracks)), high)
        # As in ByteTrack, low-score detections and the IoU stage only continue tracklets seen in the
        # previous frame: they are the same objects, briefly occluded or blurred, not lost ones revived.
        recent = rows[self.since[rows] == 1]
        low = np.flatnonzero(dets.scores < cfg.high_score)
        if cfg.low_score_stage and len(recent) and len(low):
            ok = allowed[recent][:, low]
            if cfg.low_iou > 0:
                ok = ok & (iou[recent][:, low] >= cfg.low_iou)
            more, recent, _ = self._match(sim[recent][:, low], ok, recent, low)
            matches += more
        if len(recent) and len(high):
            stage_iou = iou[recent][:, high]
            ok = (stage_iou >= cfg.iou_threshold) & appearance_ok[recent][:, high]
            more, _, high = self._match(stage_iou, ok, recent, high)
            matches += more
        return matches, high

    def update(self, dets: Detections, world_from_camera: np.ndarray | None = None) -> list[TrackState]:
        """Track one frame; returns the confirmed tracklets seen in it (detection box, filtered 3D centre)."""
        cfg = self.config
        self.frame += 1
        keep = dets.scores >= (cfg.low_score if cfg.low_score_stage else cfg.high_score)
        if not keep.all():
            dets = dets.subset(keep)
        if self.box_filter is None:
            # The box filter predicts boxes for the IoU similarity and the 2D motion gate; with 3D centres
            # the IoU stage only sees tracklets matched a frame ago, whose last box serves as well.
            self.box_filter = cfg.motion == "kf2d" or dets.centers is None or cfg.box_gate
        centers = self._measurements(dets, world_from_camera)
        self._predict(world_from_camera)
        matches, new = self._associate(dets, centers, world_from_camera)
        rows = np.array([k for k, _ in matches], int)
        cols = np.array([i for _, i in matches], int)
        if dets.embeddings is not None:
            for k, i in matches:
                self.tracks[k].add_appearance(dets.embeddings[i], cfg.ema)
        self.last[rows, :4], self.last[rows, 4] = dets.boxes[cols], dets.scores[cols]
        book = self.book[rows]
        book[:, 5], book[:, 1] = dets.classes[cols], 0
        book[:, 2] += 1
        book[:, 3] |= book[:, 2] >= cfg.min_hits
        self.book[rows] = book
        if self.box_filter:
            self.kfbox.update(rows, box_to_xyah(dets.boxes[cols].astype(np.float64)), self.sbox[rows])
        if centers is not None:
            seen = self.has3d[rows]
            if not seen.all():  # first centre of a tracklet started without one: initialise, don't update
                fresh, fresh_cols = rows[~seen], cols[~seen]
                self.kf3d.x[fresh, :3], self.kf3d.x[fresh, 3:] = centers[fresh_cols], 0.0
                self.kf3d.P[fresh] = self._prior(dets, fresh_cols, world_from_camera)
                self.book[fresh, 0] = 1
                rows, cols = rows[seen], cols[seen]
            self.kf3d.update(rows, centers[cols], self.s3d_inv[rows])
        self._start(dets, new, centers, world_from_camera)
        alive = self.since <= np.where(self.confirmed, cfg.max_age, cfg.tentative_max_age)
        if not alive.all():
            self.tracks = [t for t, a in zip(self.tracks, alive) if a]
            self.kf3d.keep(alive)
            if self.box_filter:
                self.kfbox.keep(alive)
            self.book, self.last = self.book[alive], self.last[alive]
        return self._states(world_from_camera)

    def _prior(self, dets: Detections, index: np.ndarray, pose: np.ndarray | None) -> np.ndarray:
        """Covariances (M, 6, 6) of new 3D filters: the centre's measurement noise, an unknown speed."""
        P = np.zeros((len(index), 6, 6))
        P[:, :3, :3] = self._noise(dets.centers[index].astype(np.float64), pose)[0]
        P[:, 3:, 3:] = np.eye(3) * self.config.init_vel_std**2
        return P

    def _start(self, dets: Detections, new: np.ndarray, centers: np.ndarray | None,
               pose: np.ndarray | None) -> None:
        """New tracklets from unmatched high-score detections; tentative until `min_hits` matches, except
        on a clip's first frame, which has no history to confirm them against."""
        if len(new) == 0:
            return
        ids = np.arange(self.next_id, self.next_id + len(new))
        self.next_id += len(new)
        for track_id, i in zip(ids.tolist(), new.tolist()):
            self.tracks.append(Tracklet(track_id))
            if dets.embeddings is not None:
                self.tracks[-1].add_appearance(dets.embeddings[i], self.config.ema)
        book = np.zeros((len(new), 6), int)
        book[:, 0], book[:, 2] = centers is not None, 1
        book[:, 3] = self.frame == 0 or self.config.min_hits <= 1
        book[:, 4], book[:, 5] = ids, dets.classes[new]
        self.book = np.concatenate([self.book, book])
        last = np.concatenate([dets.boxes[new], dets.scores[new, None]], axis=1)
        self.last = np.concatenate([self.last, last])
        if self.box_filter:
            self.kfbox.add(box_to_xyah(dets.boxes[new].astype(np.float64)))
        if centers is None:
            self.kf3d.add(np.zeros((len(new), 3)), np.eye(3), np.eye(3))
        else:
            P = self._prior(dets, new, pose)
            self.kf3d.add(centers[new], P[:, :3, :3], P[:, 3:, 3:])

    def tentative_states(self, world_from_camera: np.ndarray | None = None) -> list[TrackState]:
        """The tentative tracklets matched or started in the frame `update` just took, which it does not
        report; an offline run keeps those of the tracklets confirmed later (`model.track.gaps.backfill_tentative`)."""
        return self._states(world_from_camera, confirmed=False)

    def _states(self, pose: np.ndarray | None, confirmed: bool = True) -> list[TrackState]:
        """The confirmed (or tentative) tracklets matched or started in this frame, by id (rows are in id
        order: tracklets are appended as they start and removed in place); 3D centres from their filters."""
        out = np.flatnonzero((self.since == 0) & (self.confirmed == confirmed))
        if not len(out):
            return []
        world = self.kf3d.mean[out]
        cam = _to_camera(world, pose).tolist()
        world = world.tolist() if pose is not None else [None] * len(out)
        return [TrackState(self.frame, track_id, tuple(last[:4]), last[4], cls, tuple(c) if has3d else None,
                           tuple(w) if has3d and w is not None else None)
                for (has3d, _, _, _, track_id, cls), last, c, w in zip(self.book[out].tolist(),
                                                                        self.last[out].tolist(), cam, world)]


def track_sequence(tracker: Tracker, dets_by_frame: dict[int, Detections], num_frames: int,
                   poses: np.ndarray | None = None, backfill: bool = False) -> tuple[list[TrackState], float]:
    """Run a fresh tracker over frames 0..num_frames-1; returns all states (with `backfill`, also each
    confirmed track's frames before it was confirmed) and the CPU seconds spent in `update` alone (the
    association speed the benchmarks report; CPU time, since on a shared machine wall time mostly
    measures the other processes)."""
    from time import thread_time

    from model.track.gaps import backfill_tentative
    from model.track.io import empty_detections

    tracker.reset()
    like = next(iter(dets_by_frame.values()), None)
    states: list[TrackState] = []
    tentative: list[TrackState] = []
    seconds = 0.0
    for frame in range(num_frames):
        dets = dets_by_frame.get(frame) or empty_detections(like)
        pose = None if poses is None else poses[frame]
        start = thread_time()
        states += tracker.update(dets, pose)
        seconds += thread_time() - start
        if backfill:
            tentative += tracker.tentative_states(pose)
    return backfill_tentative(states, tentative), seconds
