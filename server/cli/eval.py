"""`p3dtrack eval`: HOTA family (TrackEval) and CLEAR MOT + IDF1 (py-motmetrics), KITTI or MOTChallenge rules;
with JSON results (3D centres) against KITTI labels, the depth metrics too, static and moving apart."""

from __future__ import annotations

import json
import tempfile
from enum import Enum
from pathlib import Path

import typer


class EvalProtocol(str, Enum):
    kitti = "kitti"
    mot = "mot"


def pair_files(gt: Path, res: Path, protocol: str) -> dict[str, tuple[Path, Path]]:
    """Sequence name -> (ground truth, result). Two files, or two folders: results `SEQ.txt` / `SEQ.json`;
    ground truth `SEQ.txt` or `label_02/SEQ.txt` (KITTI), `SEQ/gt/gt.txt` or `SEQ.txt` (MOT)."""
    from model.formats.errors import FormatError

    if gt.is_file() != res.is_file():
        raise FormatError(res, "give two files or two folders")
    if gt.is_file():
        name = res.stem if protocol == "kitti" else (gt.parent.parent if gt.parent.name == "gt" else gt.parent).name
        return {name: (gt, res)}
    pairs = {}
    for r in sorted([*res.glob("*.txt"), *res.glob("*.json")]):
        g = gt / "label_02" / f"{r.stem}.txt" if (gt / "label_02").is_dir() else gt / f"{r.stem}.txt"
        if protocol == "mot" and (gt / r.stem / "gt" / "gt.txt").is_file():
            g = gt / r.stem / "gt" / "gt.txt"
        if not g.is_file():
            raise FormatError(g, f"no ground truth for result {r.name}")
        pairs[r.stem] = (g, r)
    if not pairs:
        raise FormatError(res, "no result files (*.txt, *.json) in this folder")
    return pairs


def _poses(gt: Path, name: str, poses: Path | None, calib: Path | None, oxts: Path | None):
    """Poses for the static/moving split: given files, else the KITTI split around label_02, else None."""
    from model.formats.kitti import oxts_to_poses, read_calib, read_oxts, read_poses

    if poses is not None:
        return read_poses(poses)
    if calib is not None and oxts is not None:
        return oxts_to_poses(read_oxts(oxts), read_calib(calib))
    split = gt.parent.parent if gt.parent.name == "label_02" else None
    if split is not None and (split / "poses" / f"{name}.txt").is_file():
        return read_poses(split / "poses" / f"{name}.txt")
    if split is not None and (split / "oxts" / f"{name}.txt").is_file() and (split / "calib" / f"{name}.txt").is_file():
        return oxts_to_poses(read_oxts(split / "oxts" / f"{name}.txt"), read_calib(split / "calib" / f"{name}.txt"))
    return None


def register(app: typer.Typer) -> None:
    @app.command("eval")
    def evaluate_cmd(
        gt: Path = typer.Option(..., "--gt", help="ground truth file, or folder (KITTI label_02, MOT sequences)"),
        res: Path = typer.Option(..., "--res", help="result file (.txt, or .json with 3D centres), or a folder"),
        protocol: EvalProtocol = typer.Option(EvalProtocol.kitti, "--protocol", help="kitti or mot"),
        cls: str = typer.Option(None, "--class", help="KITTI: car (default) or pedestrian"),
        poses: Path = typer.Option(None, "--poses", help="poses file of a single sequence (static/moving split)"),
        calib: Path = typer.Option(None, "--calib", help="KITTI calib file (with --oxts: poses)"),
        oxts: Path = typer.Option(None, "--oxts", help="KITTI oxts file"),
        json_out: Path = typer.Option(None, "--json", help="also write all figures as JSON here"),
        errors_out: Path = typer.Option(None, "--errors", help="also write where each sequence errs (its misses, "
                                        "false positives and ID switches, frame by frame) as JSON here"),
    ) -> None:
        """Score tracking results per sequence and combined."""
        from model.formats.errors import FormatError
        from model.formats.kitti import read_labels
        from model.metrics.errors import file_boxes, frame_errors
        from model.metrics.evaluate import SWITCH_COLUMNS, evaluate_data, format_table, json_safe
        from model.metrics.mot import accumulate
        from model.metrics.protocols import SequenceFiles, last_frame, preprocess
        from model.metrics.track_depth import track_depth_metrics
        from model.track.io import format_tracks, read_tracks_json

        depth: dict[str, dict] = {}
        try:
            with tempfile.TemporaryDirectory(prefix="p3d-eval-") as tmp:
                seqs = []
                for name, (g, r) in pair_files(gt, res, protocol.value).items():
                    if r.suffix == ".json":
                        states, names = read_tracks_json(r)
                        r = Path(tmp) / f"{name}.txt"
                        r.write_text(format_tracks(states, protocol.value, names))
                        if protocol == EvalProtocol.kitti:
                            depth[name] = track_depth_metrics(read_labels(g), states, _poses(g, name, poses, calib, oxts))
                    frames = max(last_frame(g, protocol.value), last_frame(r, protocol.value)) + 1
                    seqs.append(SequenceFiles(name, g, r, frames))
                data = preprocess(seqs, protocol.value, cls)
                accumulators = {name: accumulate(sequence) for name, sequence in data.items()}
                scores = evaluate_data(data, accumulators)
                errors = {s.name: frame_errors(data[s.name], accumulators[s.name].mot_events, protocol.value,
                                               file_boxes(s.gt, protocol.value), file_boxes(s.result, protocol.value))
                          for s in seqs} if errors_out is not None else {}
        except (FormatError, OSError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        typer.echo(format_table(scores))
        typer.echo("\nID switches by what became of the old track: reborn after a gap, replaced at once, swapped "
                   "onto another object, drifted onto none; fresh: to a track that had matched nothing before")
        typer.echo(format_table(scores, SWITCH_COLUMNS))
        for name, split in depth.items():
            for part, m in split.items():
                typer.echo(f"depth {name} {part:11s} n={m['count']:5d}  d1 {m['delta1']:.3f}  AbsRel {m['abs_rel']:.3f}  "
                           f"SqRel {m['sq_rel']:.3f}  RMSE {m['rmse']:.2f}  RMSElog {m['rmse_log']:.3f}")
        if json_out is not None:
            json_out.write_text(json.dumps(json_safe({"tracking": scores, "depth": depth}), indent=2))
        if errors_out is not None:
            errors_out.write_text(json.dumps(errors))
            typer.echo(f"errors -> {errors_out}: " + ", ".join(
                f"{name} {e['counts']['FN']} FN / {e['counts']['FP']} FP / {e['counts']['IDSW']} IDSW" for name, e in errors.items()))
