"""Offline gap filling between a track's frames."""

import pytest

from model.track.gaps import fill_gaps
from model.types import TrackState


def _state(frame: int, track_id: int, x: float, score: float = 0.9, world: bool = True) -> TrackState:
    return TrackState(frame, track_id, (x, 10.0, x + 20.0, 40.0), score, 0, (x / 10, 1.0, 20.0),
                      (x / 10, 2.0, 30.0) if world else None)


def test_fills_a_short_gap_linearly_and_marks_it() -> None:
    states = [_state(0, 1, 0.0), _state(3, 1, 30.0, score=0.4)]
    filled = fill_gaps(states, max_gap=2)
    assert [s.frame for s in filled] == [0, 1, 2, 3]
    assert [s.interpolated for s in filled] == [False, True, True, False]
    assert filled[1].box == pytest.approx((10.0, 10.0, 30.0, 40.0))
    assert filled[2].center_cam == pytest.approx((2.0, 1.0, 20.0))
    assert filled[2].center_world == pytest.approx((2.0, 2.0, 30.0))
    assert filled[1].score == 0.4  # the lower of the two scores around the gap


def test_leaves_long_gaps_other_tracks_and_missing_centres_alone() -> None:
    states = [_state(0, 1, 0.0), _state(5, 1, 50.0), _state(0, 2, 100.0, world=False), _state(2, 2, 120.0)]
    filled = fill_gaps(states, max_gap=3)
    assert [(s.frame, s.track_id) for s in filled] == [(0, 1), (0, 2), (1, 2), (2, 2), (5, 1)]
    assert filled[2].center_world is None and filled[2].center_cam == pytest.approx((11.0, 1.0, 20.0))
    assert fill_gaps(states, max_gap=0) == sorted(states, key=lambda s: (s.frame, s.track_id))
    with pytest.raises(ValueError, match="max_gap"):
        fill_gaps(states, max_gap=-1)


def test_backfill_keeps_only_tracks_confirmed_later() -> None:
    import numpy as np

    from model.track import Tracker, make_config, track_sequence
    from model.types import Detections

    def dets(frame: int) -> Detections:
        boxes = [[100 + 5 * frame, 100, 160 + 5 * frame, 160]] if frame >= 1 else []
        if frame == 2:
            boxes.append([400, 50, 440, 90])  # a false detection, seen once: tentative, never confirmed
        return Detections(np.array(boxes, float).reshape(-1, 4), np.full(len(boxes), 0.9))

    tracker = Tracker(make_config("default", ablation="baseline"))
    by_frame = {f: dets(f) for f in range(6)}
    online, _ = track_sequence(tracker, by_frame, 6)
    completed, _ = track_sequence(tracker, by_frame, 6, backfill=True)
    assert [s.frame for s in online] == [3, 4, 5]
    assert [s.frame for s in completed] == [1, 2, 3, 4, 5] and {s.track_id for s in completed} == {1}
