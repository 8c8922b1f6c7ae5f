"""CLEAR MOT (MOTA, MOTP, FP, FN, ID switches, MT, ML, Frag) and IDF1 from py-motmetrics.

motmetrics 1.4.0 calls `np.asfarray`, removed in numpy 2; `_numpy2_shim` restores exactly that
alias before motmetrics is imported, and nothing else.
"""

from __future__ import annotations

import numpy as np


def _numpy2_shim() -> None:
    if not hasattr(np, "asfarray"):
        np.asfarray = lambda a, dtype=np.float64: np.asarray(a, dtype=dtype)  # type: ignore[attr-defined]


_numpy2_shim()
import motmetrics as mm

METRICS = ("mota", "motp", "num_false_positives", "num_misses", "num_switches", "mostly_tracked", "mostly_lost",
           "num_fragmentations", "idf1", "idp", "idr", "recall", "precision", "num_unique_objects",
           "partially_tracked")
NAMES = {"mota": "MOTA", "motp": "MOTP", "num_false_positives": "FP", "num_misses": "FN", "num_switches": "IDSW",
         "mostly_tracked": "MT", "mostly_lost": "ML", "num_fragmentations": "Frag", "idf1": "IDF1", "idp": "IDP",
         "idr": "IDR", "recall": "Rcll", "precision": "Prcn", "num_unique_objects": "GT", "partially_tracked": "PT"}


def accumulate(data: dict, iou_threshold: float = 0.5) -> mm.MOTAccumulator:
    """One sequence of preprocessed data into a motmetrics accumulator; distance = 1 - IoU, pairs
    under the IoU threshold cannot match (as motmetrics' own `iou_matrix(max_iou=0.5)`)."""
    acc = mm.MOTAccumulator(auto_id=True)
    for gt_ids, tr_ids, sim in zip(data["gt_ids"], data["tracker_ids"], data["similarity_scores"]):
        dist = 1.0 - np.asarray(sim, dtype=np.float64).reshape(len(gt_ids), len(tr_ids))
        dist[dist > 1.0 - iou_threshold + np.finfo(float).eps] = np.nan
        acc.update(list(gt_ids), list(tr_ids), dist)
    return acc


def clear_mot(accumulators: dict[str, mm.MOTAccumulator]) -> dict[str, dict[str, float]]:
    """Per sequence (`accumulate`d) and "COMBINED" (motmetrics' overall row), keyed by MOTChallenge's short names."""
    names = list(accumulators)
    summary = mm.metrics.create().compute_many([accumulators[n] for n in names], metrics=list(METRICS),
                                               names=names, generate_overall=True)
    summary = summary.rename(index={"OVERALL": "COMBINED"})
    return {str(name): {NAMES[m]: float(row[m]) for m in METRICS} for name, row in summary.iterrows()}
