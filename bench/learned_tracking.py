"""The paper's ablations (Tables 2-5) with learned weights, on generated `kitti-like` clips held out from training.

The checkpoint comes from `make checkpoint` (`python -m model.train.synthetic`). The held-out clips
use seeds no training clip used; they are pseudo-labelled with SfM too, so the network's 3D centres
can be compared with the labels it would have learned from, against the true 3D box centres. The
network detects every frame once and every row re-links the same detections (the rows differ in
association only; tracker preset `kitti-mono`). Scored with TrackEval's Kitti2DBox (class car) and py-motmetrics.

    .venv/bin/python bench/learned_tracking.py [--checkpoint checkpoints/kitti-like/train/model.pt]
        [--compare NAME=CKPT ...] [--rows baseline +3d ...] [--clips 4] [--frames 100] [--backfill] [--fill-gaps N]
        [--per-clip] [--threads N]

The rows with the GNN but no 3D ("+gnn", "2d_feature_*") take their association from the network
the recipe trains without 3D on the same frozen detector and ReID (`train-no3d/model.pt` beside the
checkpoint, `--no3d-checkpoint`), as the paper trains a network without 3D for them. The rows without
3D are also run on the recipe's baseline network (`train-baseline/model.pt`, `--baseline-checkpoint`):
the whole schedule trained without any 3D label, so its detector too never learnt from 3D, as in the
paper's Table 2 where "+ 3D representation" adds the 3D head to the network. The targets are printed
against both baselines: the same detections re-linked without 3D, and the baseline network's own.

Under the targets it prints how many true boxes no detection covers at IoU 0.5 (no association can
report them, so they bound every row's MOTA) and, per row, the errors left to association; under the
main table, each row's ID switches by kind (`model.metrics.switches`): which lever would remove them.
`--backfill` and `--fill-gaps N` score every row as the `track` job does with `backfill` (each track's
detections from before it was confirmed reported too) and `fill_gaps` N (holes of up to N frames
inside a track interpolated), offline; without them the rows score the online tracker's output.
`--per-clip` also scores each clip alone, to tell which clips a row's ID switches come from, and gives
the full tracker's margins clip by clip with their standard error: how far the clips alone move them.

`--compare` adds the "+3d" row and the depth of other checkpoints on the same clips (Table 4: the
3D representation learned from other 3D supervision, e.g. `make checkpoint LABELS=truth`). The depth
table also scores the centres the full tracker's tracks carry (the network's, Kalman-filtered), and splits
every source's objects into those ahead of the camera and those less than 1 m in front of it (cars
alongside, whose AbsRel relative to under a metre can make most of a mean).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from model.formats.pseudolabels import read_pseudo_labels
from model.metrics.evaluate import SWITCH_COLUMNS
from model.metrics.track_depth import BESIDE_DEPTH
from model.nets import P3DTrackModel, load_model
from model.track import ABLATIONS, make_config, parse_settings
from model.track.evaluation import depth_scores, load_eval_clips, score_tracks, track_clips
from model.track.gaps import fill_gaps
from model.train.synthetic import SyntheticRecipe, clip_root, pseudo_dir, pseudolabel, synthesise

TARGETS = {"IDF1": 0.016, "MOTA": 0.011}  # the paper's margins of P3DTrack over its baseline (KITTI)
PAPER_DEPTH = {"network": 0.049, "sfm_labels": 0.112}  # AbsRel on KITTI
BASELINE_NETWORK = "baseline network"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, default=Path("checkpoints/kitti-like/train/model.pt"))
    parser.add_argument("--no3d-checkpoint", type=Path, default=None,
                        help="association of the GNN rows without 3D (default: train-no3d/model.pt beside "
                             "--checkpoint's train/ folder)")
    parser.add_argument("--baseline-checkpoint", type=Path, default=None,
                        help="the network trained without 3D labels for the rows without 3D (default: "
                             "train-baseline/model.pt beside --checkpoint's train/ folder; skipped when missing)")
    parser.add_argument("--compare", nargs="*", default=[], metavar="NAME=CKPT")
    parser.add_argument("--rows", nargs="*", default=list(ABLATIONS), help="ablation rows of the main checkpoint "
                        "(baseline and +3d are always run: the targets compare them)")
    parser.add_argument("--match-cap", type=int, default=400,
                        help="largest QP (tracks x detections) solved per frame; above it the GNN affinity goes to "
                             "linear assignment, as the model does above its own cap (1600): on the CPU a QP of "
                             "1000+ variables costs about a second a frame")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="overrides",
                        help="tracker settings over the kitti-mono preset, e.g. low_score=0.15 (every row)")
    parser.add_argument("--backfill", action="store_true",
                        help="report each track's detections from before it was confirmed, as the track job can")
    parser.add_argument("--fill-gaps", type=int, default=0, metavar="N",
                        help="interpolate holes of up to N frames inside each track, as the track job can")
    parser.add_argument("--per-clip", action="store_true",
                        help="also score each clip alone (IDSW and IDF1 per clip and row)")
    parser.add_argument("--clips", type=int, default=4)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--work", type=Path, default=Path("bench/out/learned_tracking"))
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: torch's own count, which follows OMP_NUM_THREADS, so "
                             "`OMP_NUM_THREADS=1 make bench` reaches it); 1 for each of two runs side by side (on 2 "
                             "cores, two runs at 2 threads took 19 min each, at 1 thread under 2 min)")
    args = parser.parse_args()
    if args.threads is not None and args.threads < 1:
        parser.error(f"--threads must be at least 1, got {args.threads}")
    try:
        overrides = parse_settings(args.overrides)
        configs = {row: make_config("kitti-mono", row, **overrides) for row in ["baseline", *args.rows, "+3d"]}
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    if not args.checkpoint.is_file():
        sys.exit(f"no checkpoint at {args.checkpoint}: run `make checkpoint` first (about two hours on 2 CPU cores)")
    gnn_rows = [row for row, config in configs.items() if config.use_gnn and not config.use_3d]
    no3d_path = args.no3d_checkpoint or args.checkpoint.parents[1] / "train-no3d" / "model.pt"
    if gnn_rows and not no3d_path.is_file():
        sys.exit(f"no network without 3D at {no3d_path} for the rows {', '.join(gnn_rows)}: `make checkpoint` "
                 "trains it after the main one")
    import torch
    from tabulate import tabulate

    if args.threads is not None:
        torch.set_num_threads(args.threads)

    def load(path: Path) -> P3DTrackModel:
        model = load_model(path)
        model.association.cap = min(model.association.cap, args.match_cap)
        return model

    recipe = SyntheticRecipe(train_clips=0, heldout_clips=args.clips, frames=args.frames, seed=args.seed)
    paper = dataclasses.replace(recipe, sfm_width=recipe.width, sfm_height=recipe.height, sfm_center="barycentre")
    synthesise(args.work, recipe, print)
    pseudolabel(args.work, recipe, print)
    pseudolabel(args.work, paper, print)
    _, names = recipe.clip_names()
    sources = [(clip_root(args.work, n), n, pseudo_dir(args.work, recipe, n) / "labels.txt") for n in names]
    paper_labels = [read_pseudo_labels(pseudo_dir(args.work, paper, n) / "labels.txt", args.frames) for n in names]
    checkpoints = {"P3DTrack": args.checkpoint, **dict(c.split("=", 1) for c in args.compare)}
    baseline_path = args.baseline_checkpoint or args.checkpoint.parents[1] / "train-baseline" / "model.pt"
    if baseline_path.is_file():
        checkpoints[BASELINE_NETWORK] = baseline_path
    else:
        print(f"no baseline network at {baseline_path} (`make checkpoint` trains it): its rows are left out")
    no3d = load(no3d_path) if gnn_rows else None
    results: dict[str, dict] = {}
    for label, path in checkpoints.items():
        model = load(path)
        clips = load_eval_clips(sources, model)
        if model.rep3d is None:  # a network without 3D: the rows that need none, with its own association
            rows = [row for row, config in configs.items() if not config.use_3d and config.motion != "kf3d"]
        else:
            rows = list(configs) if label == "P3DTrack" else ["+3d"]
        tracking, tracked = {}, {}
        for row in rows:
            association = no3d if row in gnn_rows and model.rep3d is not None else model
            online = track_clips(clips, association, configs[row], args.backfill)
            tracked[row] = [fill_gaps(states, args.fill_gaps) for states in online]
            tracking[row] = score_tracks(clips, tracked[row], model)
            print(f"{label} {row}: HOTA {100 * tracking[row]['HOTA']:.2f}", flush=True)
        per_clip = {row: {clip.seq.name: score_tracks([clip], [states], model) for clip, states in zip(clips, row_states)}
                    for row, row_states in tracked.items()} if args.per_clip else {}
        depth = {}
        if model.rep3d is not None:
            depth = depth_scores(clips, tracked["+3d"])
            paper_depth = depth_scores([dataclasses.replace(c, pseudo=p) for c, p in zip(clips, paper_labels)])
            depth.update({f"{k}@paper": paper_depth[k] for k in ("sfm_labels", "network_on_sfm_labelled")})
        results[label] = {"tracking": tracking, "depth": depth, "per_clip": per_clip}
    (args.work / "results.json").write_text(json.dumps(results, indent=2))

    frames = args.clips * args.frames
    print(f"\n{args.clips} held-out kitti-like clips x {args.frames} frames ({frames} frames, "
          f"{recipe.width}x{recipe.height}), class car, checkpoint {args.checkpoint} (GNN rows without 3D: "
          f"{no3d_path}), QP cap {args.match_cap}, kitti-mono {overrides or ''}"
          f"{', backfilled' if args.backfill else ''}"
          f"{f', gaps of up to {args.fill_gaps} frames filled' if args.fill_gaps else ''}")
    table = [[f"{label} {row}", *(100 * m[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")), int(m["IDSW"])]
             for label, r in results.items() for row, m in r["tracking"].items()]
    print(tabulate(table, headers=["row", "HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW"], floatfmt=".2f"))
    print("\nID switches by what became of the old track: reborn after a gap (re-finding lost tracks would help), "
          "replaced at once, swapped onto another object, drifted onto none; fresh: to a new track")
    print(tabulate([[f"{label} {row}", *(int(m[k]) for k in SWITCH_COLUMNS)] for label, r in results.items()
                    for row, m in r["tracking"].items()], headers=["row", *SWITCH_COLUMNS]))
    if args.per_clip:
        print_per_clip(results, names)

    depth_rows = []
    for label, r in results.items():
        for name, parts in r["depth"].items():
            if label != "P3DTrack" and name.startswith("sfm_labels"):
                continue
            for part in ("all", "ahead", "beside", "static", "moving", "untruncated", "truncated"):
                m = parts.get(part)
                if m and m["count"]:
                    depth_rows.append([f"{label} {name}", part, m["count"], m["abs_rel"], m["sq_rel"], m["rmse"],
                                       m["delta1"], m["delta2"]])
    print(f"\ndepth of the 3D centres against the true box centres (depth <= 75 m); SfM labels as in training "
          f"({recipe.sfm_center} centres, {recipe.sfm_width}x{recipe.sfm_height}), @paper as in the paper (barycentres, "
          f"{recipe.width}x{recipe.height}: the clips the network sees)")
    print(tabulate(depth_rows, headers=["source", "objects", "count", "AbsRel", "SqRel", "RMSE", "d<1.25", "d<1.25^2"],
                   floatfmt=".3f"))

    t = results["P3DTrack"]["tracking"]
    full = t["+3d"]
    print_targets(full, t["baseline"], "the baseline without the 3D representation, on the same detections")
    if BASELINE_NETWORK in results:
        print_targets(full, results[BASELINE_NETWORK]["tracking"]["baseline"],
                      "the baseline network, trained without 3D labels (its own detections)")
    d = results["P3DTrack"]["depth"]
    ahead, beside = d["network"]["ahead"], d["network"]["beside"]
    print(f"  3D AbsRel: network {d['network']['all']['abs_rel']:.3f} on every matched object "
          f"(paper {PAPER_DEPTH['network']} vs SfM {PAPER_DEPTH['sfm_labels']}); {ahead['abs_rel']:.3f} on the "
          f"{ahead['count']} at least {BESIDE_DEPTH:g} m in front of the camera ({beside['count']} nearer)")
    for suffix, labeller in (("@paper", "the paper's labels"), ("", "the training labels")):
        paired, sfm = (d[k + suffix]["all"]["abs_rel"] for k in ("network_on_sfm_labelled", "sfm_labels"))
        print(f"  on the objects {labeller} cover: network {paired:.3f} vs those labels {sfm:.3f} "
              f"({'ok' if paired < sfm else 'MISS'})")
    tracks = d["tracker_on_sfm_labelled"]["all"]["abs_rel"]
    print(f"  (the full tracker's Kalman-filtered centres of the network's: {d['tracker']['all']['abs_rel']:.3f}, "
          f"on the SfM-labelled objects {tracks:.3f})")


def print_per_clip(results: dict, names: list[str]) -> None:
    """IDSW and IDF1 of each clip scored alone, per row: which clips a row's ID switches come from."""
    from tabulate import tabulate

    columns = [(label, row) for label, r in results.items() for row in r["per_clip"]]
    table = [[name, *(f"{(m := results[label]['per_clip'][row][name])['IDSW']:.0f} / {100 * m['IDF1']:.1f}"
                      for label, row in columns)] for name in names]
    print("\nper clip, IDSW / IDF1 of each clip scored alone")
    print(tabulate(table, headers=["clip", *(f"{label} {row}" for label, row in columns)]))
    full = results["P3DTrack"]["per_clip"]["+3d"]
    for label, row in columns:
        if (label, row) == ("P3DTrack", "+3d"):
            continue
        other = results[label]["per_clip"][row]
        for key in TARGETS:
            gain = 100 * np.array([full[n][key] - other[n][key] for n in names])
            spread = gain.std(ddof=1) / np.sqrt(len(gain)) if len(gain) > 1 else float("nan")
            print(f"  {key} of +3d minus {label} {row}, clip by clip: mean {gain.mean():+.2f} +- {spread:.2f} "
                  f"(standard error over {len(gain)} clips), ahead on {(gain > 0).sum()}, behind on {(gain < 0).sum()}")


def print_targets(full: dict, base: dict, baseline: str) -> None:
    """Issue 9's margins of the full tracker over one baseline, and where MOTA's errors are in each."""
    print(f"\ntargets (issue 9): full P3DTrack (+3d) against {baseline}")
    for key, margin in TARGETS.items():
        gain = full[key] - base[key]
        print(f"  {key}: {100 * full[key]:.2f} vs {100 * base[key]:.2f}, gain {100 * gain:+.2f} "
              f"(target >= +{100 * margin:.1f}: {'ok' if gain >= margin else 'MISS'})")
    print(f"  IDSW: {full['IDSW']:.0f} vs {base['IDSW']:.0f} ({'ok' if full['IDSW'] < base['IDSW'] else 'MISS'})")

    def errors(m: dict) -> str:
        return (f"{m['FN_undetected']:.0f} of the {m['GT']:.0f} true boxes undetected (MOTA <= "
                f"{100 * (1 - m['FN_undetected'] / m['GT']):.2f}), then FN / FP / IDSW "
                f"{m['FN'] - m['FN_undetected']:.0f} / {m['FP']:.0f} / {m['IDSW']:.0f}")

    print(f"  MOTA's errors: baseline {errors(base)}; full {errors(full)}")


if __name__ == "__main__":
    main()
