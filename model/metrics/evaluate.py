"""One call for a whole evaluation: protocol preprocessing, then TrackEval's HOTA family,
motmetrics' CLEAR MOT + IDF1 and the ID switches by kind on the same data, per sequence and combined."""

from __future__ import annotations

import math

from model.metrics.protocols import Protocol, SequenceFiles, preprocess

TABLE_COLUMNS = ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDSW", "FP", "FN", "MT", "ML", "Frag")
SWITCH_COLUMNS = ("IDSW", "IDSW_reborn", "IDSW_replaced", "IDSW_swapped", "IDSW_drifted", "IDSW_fresh")


def evaluate(sequences: list[SequenceFiles], protocol: Protocol, cls: str | None = None) -> dict[str, dict[str, float]]:
    """Metrics per sequence name and for "COMBINED"; ratios in 0..1, counts as numbers."""
    return evaluate_data(preprocess(sequences, protocol, cls))


def evaluate_data(data: dict[str, dict], accumulators: dict | None = None) -> dict[str, dict[str, float]]:
    """`evaluate` on sequences already preprocessed (`preprocess`), for callers that also read the data, and
    their motmetrics accumulators (`model.metrics.mot.accumulate`) when the caller reads their events too."""
    from model.metrics.hota import hota
    from model.metrics.mot import accumulate, clear_mot
    from model.metrics.switches import switch_counts, switches

    scores = hota(data)
    if accumulators is None:  # CLEAR MOT's and the switches'
        accumulators = {name: accumulate(sequence) for name, sequence in data.items()}
    for name, values in clear_mot(accumulators).items():
        scores[name].update(values)
    every = []
    for name, sequence in data.items():
        found = switches(sequence, accumulators[name].mot_events)
        scores[name].update(switch_counts(found))
        every += found
    scores["COMBINED"].update(switch_counts(every))
    return scores


def format_table(scores: dict[str, dict[str, float]], columns: tuple[str, ...] = TABLE_COLUMNS) -> str:
    """A plain-text table, percentages for ratios as the papers print them."""
    from tabulate import tabulate

    counts = {"FP", "FN", "MT", "ML", "Frag", "GT", "PT"}
    rows = [[name] + [f"{v[c]:.0f}" if c in counts or c.startswith("IDSW") else f"{100 * v[c]:.2f}" for c in columns]
            for name, v in scores.items()]
    return tabulate(rows, headers=["sequence", *columns], tablefmt="simple")


def json_safe(value: object) -> object:
    """NaN (a metric with nothing to score, e.g. the depth of moving objects in a static scene) as null:
    JSON has no NaN, and PostgreSQL refuses it."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
