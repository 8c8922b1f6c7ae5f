"""Training curves from a run's `log.jsonl` (one line a step, `engine.Trainer`): each stage's losses,
learning rate and gradient norm over its steps, averaged into at most `points` bins, so that a run of
60,000 steps charts as quickly as one of 60."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

BOOKKEEPING = ("stage", "step", "global_step", "epoch", "world", "seconds")  # a step's fields that are no curve


@dataclass(frozen=True)
class StageCurves:
    stage: str
    steps: list[int]  # the last step of each bin
    series: dict[str, list[float | None]]  # per field, each bin's mean of its finite values (None: none was)


def read_log(text: str) -> list[dict]:
    """The steps of a log; a line cut short (the log copied while a step was being written) ends it."""
    records = []
    for line in text.splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


def _bin_means(values: np.ndarray, bins: list[np.ndarray]) -> list[float | None]:
    means = []
    for index in bins:
        part = values[index]
        part = part[np.isfinite(part)]
        means.append(float(part.mean()) if part.size else None)
    return means


def stage_curves(records: list[dict], points: int = 200) -> list[StageCurves]:
    """Each stage's curves in the order the stages ran. A step logged twice (a retried job re-running the
    steps after its last checkpoint) counts once, as its last run logged it."""
    by_stage: dict[str, dict[int, dict]] = {}
    for record in records:
        by_stage.setdefault(str(record.get("stage")), {})[int(record.get("step", 0))] = record
    curves = []
    for stage, steps in by_stage.items():
        ordered = [steps[s] for s in sorted(steps)]
        fields = [k for k in dict.fromkeys(k for r in ordered for k in r) if k not in BOOKKEEPING
                  and all(isinstance(r.get(k, math.nan), (int, float)) for r in ordered)]
        bins = np.array_split(np.arange(len(ordered)), min(max(1, points), len(ordered)))
        step_numbers = np.array([r.get("step", 0) for r in ordered])
        curves.append(StageCurves(stage, [int(step_numbers[b[-1]]) for b in bins], {
            k: _bin_means(np.array([float(r.get(k, math.nan)) for r in ordered]), bins) for k in fields}))
    return curves
