"""Training curves from a log.jsonl: binned per stage, a retried step counted once, a cut-off line ignored."""

from __future__ import annotations

import json
import math

from model.train.curves import read_log, stage_curves


def _line(stage: str, step: int, total: float, **more: object) -> str:
    return json.dumps({"stage": stage, "step": step, "global_step": step, "epoch": 0, "world": 1, "seconds": 0.1,
                       "lr": 1e-3, "total": total, **more})


def test_each_stage_is_binned_in_the_order_it_ran() -> None:
    lines = [_line("det", s, float(s)) for s in range(1, 11)] + [_line("3drl", s, 2.0 * s, **{"3d": 1.0}) for s in (1, 2, 3)]
    det, rep = stage_curves(read_log("\n".join(lines)), points=4)
    assert det.stage == "det" and det.steps == [3, 6, 8, 10]  # 10 steps in 4 bins of 3, 3, 2, 2
    assert det.series["total"] == [2.0, 5.0, 7.5, 9.5] and det.series["lr"] == [1e-3] * 4
    assert set(det.series) == {"lr", "total"}  # bookkeeping (step, epoch, seconds, ...) is no curve
    assert rep.steps == [1, 2, 3] and rep.series == {"lr": [1e-3] * 3, "total": [2.0, 4.0, 6.0], "3d": [1.0, 1.0, 1.0]}


def test_a_retried_step_counts_once_and_a_cut_off_line_ends_the_log() -> None:
    lines = [_line("det", 1, 5.0), _line("det", 2, 9.0), _line("det", 2, 4.0), _line("det", 3, math.nan)]
    text = "\n".join(lines) + '\n{"stage": "det", "st'
    (det,) = stage_curves(read_log(text), points=10)
    assert det.steps == [1, 2, 3] and det.series["total"] == [5.0, 4.0, None]  # NaN: no finite value
    assert stage_curves(read_log("")) == []
