"""Offline completion of tracks, where a whole clip is tracked before anyone reads its tracks (the
`track` job, `p3dtrack track` / `track-dets`); streams stay online.

- Backfill: the online tracker reports a new track only once it is confirmed (`min_hits` matches),
  so each track's first detections are lost; offline, those of the tracks that were confirmed later
  are reported too (they are the track's own matched detections).
- Gap filling: a track unmatched for a few frames between two of its boxes gets boxes in between,
  the box (and the 3D centres) interpolated linearly, as ByteTrack does for its MOT17 results. Filled
  states carry `interpolated=True` and the lower of the two scores around them.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import pairwise

import numpy as np

from model.types import TrackState


def _lerp(a: tuple[float, ...] | None, b: tuple[float, ...] | None, t: np.ndarray) -> list[tuple[float, ...] | None]:
    """Points between a and b at the fractions t; None where either end is None."""
    if a is None or b is None:
        return [None] * len(t)
    va, vb = np.asarray(a, float), np.asarray(b, float)
    return [tuple(v) for v in (va + t[:, None] * (vb - va)).tolist()]


def _frame_order(state: TrackState) -> tuple[int, int]:
    return state.frame, state.track_id


def backfill_tentative(states: list[TrackState], tentative: list[TrackState]) -> list[TrackState]:
    """`states` with the tentative states (`Tracker.tentative_states`) of every track confirmed later."""
    confirmed = {s.track_id for s in states}
    return sorted(states + [s for s in tentative if s.track_id in confirmed], key=_frame_order)


def fill_gaps(states: list[TrackState], max_gap: int) -> list[TrackState]:
    """States with every hole of 1..max_gap frames inside a track filled; sorted by frame and track id."""
    if max_gap < 0:
        raise ValueError(f"max_gap must be at least 0, got {max_gap}")
    by_track: dict[int, list[TrackState]] = defaultdict(list)
    for state in states:
        by_track[state.track_id].append(state)
    filled = list(states)
    for track in by_track.values():
        track.sort(key=lambda s: s.frame)
        for before, after in pairwise(track):
            missing = after.frame - before.frame - 1
            if not 0 < missing <= max_gap:
                continue
            t = np.arange(1, missing + 1) / (missing + 1)
            boxes = _lerp(before.box, after.box, t)
            cams = _lerp(before.center_cam, after.center_cam, t)
            worlds = _lerp(before.center_world, after.center_world, t)
            score = min(before.score, after.score)
            filled += [TrackState(before.frame + k + 1, before.track_id, boxes[k], score, before.cls, cams[k],
                                  worlds[k], interpolated=True) for k in range(missing)]
    return sorted(filled, key=_frame_order)
