"""Each ID switch sorted by what became of the object's old track: why a tracker's IDSW happen.

An ID switch (py-motmetrics' SWITCH event, so the kinds add up to its IDSW) at frame t moves true
object o from track p, the last one matched to it, to track h. Where p is at t names the cause:
- reborn: p is not reported at t and o went unmatched for a frame or more before: the tracker lost o
  (an occlusion, missed detections) and gave it another track instead of re-finding p;
- replaced: p is not reported at t though it covered o in the frame before: another track took o over
  at once (p's detection went to a newborn or duplicate track);
- swapped: p is reported at t on another true object: two tracks exchanged objects, or p took a neighbour;
- drifted: p is reported at t on no true object: p's box left o.
Whether h is fresh (its first match of any object) separates a new track from one taken from elsewhere.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

SWITCH_KINDS = ("reborn", "replaced", "swapped", "drifted")


@dataclass(frozen=True)
class Switch:
    frame: int
    object_id: int
    old_track: int
    new_track: int
    kind: str
    gap: int  # frames o went unmatched just before the switch
    fresh: bool  # the new track matched no true object before this frame


def switches(data: dict, events: pd.DataFrame) -> list[Switch]:
    """The ID switches of one sequence of preprocessed data (`model.metrics.protocols.preprocess`), from the
    events of its motmetrics accumulator (`model.metrics.mot.accumulate(data).mot_events`)."""
    assigned = events[events.Type.isin(["MATCH", "SWITCH"])]
    frames = assigned.index.get_level_values("FrameId").to_numpy()
    objects, tracks = assigned.OId.to_numpy(dtype=np.int64), assigned.HId.to_numpy(dtype=np.int64)
    is_switch = (assigned.Type == "SWITCH").to_numpy()
    covers = {(int(f), int(h)): int(o) for f, o, h in zip(frames, objects, tracks)}  # (frame, track) -> object
    first_match: dict[int, int] = {}
    for f, h in zip(frames, tracks):
        first_match.setdefault(int(h), int(f))
    last: dict[int, tuple[int, int]] = {}  # object -> (track, frame) of its latest match
    found = []
    for f, o, h, switch in zip(frames.tolist(), objects.tolist(), tracks.tolist(), is_switch.tolist()):
        if switch:
            old, seen = last[o]
            gap = f - seen - 1
            if old not in set(np.asarray(data["tracker_ids"][f]).tolist()):
                kind = "reborn" if gap > 0 else "replaced"
            else:
                kind = "swapped" if (f, old) in covers else "drifted"
            found.append(Switch(f, o, old, h, kind, gap, first_match[h] == f))
        last[o] = (h, f)
    return found


def switch_counts(found: list[Switch]) -> dict[str, float]:
    """`IDSW_<kind>` for each kind, and `IDSW_fresh`: the switches to a track that had matched nothing before."""
    kinds = Counter(s.kind for s in found)
    return {**{f"IDSW_{k}": float(kinds[k]) for k in SWITCH_KINDS}, "IDSW_fresh": float(sum(s.fresh for s in found))}
