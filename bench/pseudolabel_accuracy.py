"""Accuracy and speed of the SfM pseudo labeller on synthetic kitti-like clips.

    .venv/bin/python bench/pseudolabel_accuracy.py [--seeds 0 1] [--features sift aliked] [--frames 100]
        [--centers barycentre cuboid] [--rigs mono stereo] [--window 4] [--cross-camera-window 0] [--max-keypoints N] [--resize PX]

Per clip and feature it prints the paper's depth metrics (Tab. 6: delta<1.25^k, AbsRel,
SqRel, RMSE, RMSE log; truth = centre of the true 3D box, depth > 75 m ignored) over the
labelled (frame, track) pairs, the share of static tracks labelled, moving tracks wrongly
labelled, and seconds per frame end to end (features to labels; wall clock, and CPU time of
this process and the SfM subprocess, which stays meaningful on a shared machine), next to
the issue's targets. `--rigs stereo` renders the clip with KITTI's second colour camera
(image_03, 0.54 m to the right) and labels with both cameras; `mono` on that clip uses image_02 only
(its images are the same as without the second camera).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import numpy as np
from tabulate import tabulate

from model.formats.kitti import load_sequence
from model.metrics.depth import depth_metrics
from model.pseudolabel.clip import from_kitti
from model.pseudolabel.main import PseudoLabelConfig, run
from model.synth.config import preset
from model.synth.generate import generate

TARGETS = {"abs_rel": ("<=", 0.08), "delta1": (">=", 0.95), "static_coverage": (">=", 0.60), "s_per_frame": ("<=", 1.0)}
PAPER = {"KITTI": {"abs_rel": 0.112, "delta1": 0.945}, "Waymo": {"abs_rel": 0.106, "delta1": 0.981}}


def clip_for(seed: int, frames: int, cache: Path, stereo: bool) -> Path:
    root = cache / f"kitti-like-f{frames}-s{seed}{'-stereo' if stereo else ''}"
    if not (root / "training" / "objects" / "0000.json").is_file():
        generate(preset("kitti-like", seed=seed, frames=frames, write_mot=False, write_video=False,
                        write_instances=False, cameras=("front", "stereo_right") if stereo else None), root)
    return root / "training"


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (the SfM subprocess)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def evaluate(split: Path, feature: str, center: str, stereo: bool, out: Path, args: argparse.Namespace
             ) -> dict[str, float]:
    seq = load_sequence(split, "0000", require_labels=True)
    objects = json.loads((split / "objects" / "0000.json").read_text())
    config = PseudoLabelConfig()
    config.features.kind = feature
    config.features.max_keypoints = args.max_keypoints
    config.features.learned_resize = args.resize
    config.features.torch_threads = args.torch_threads
    config.pairs.window = args.window
    config.pairs.cross_camera_window = args.cross_camera_window
    config.assign.center = center
    start, cpu_start = time.perf_counter(), cpu_seconds()
    result = run(from_kitti(seq, stereo=stereo), out, config)
    seconds, cpu = time.perf_counter() - start, cpu_seconds() - cpu_start
    truth = {(o.frame, o.track_id): o.center_3d for o in seq.labels}
    seen = {o.track_id for o in seq.labels}
    static = {t for t in seen if not objects[str(t)]["moving"]}
    labelled = {lab.track_id for lab in result.labels}
    on_static = [lab for lab in result.labels if lab.track_id in static]
    pred = np.array([lab.camera[2] for lab in on_static])
    true = np.array([truth[(lab.frame, lab.track_id)][2] for lab in on_static])
    metrics = depth_metrics(pred, true)
    return {**metrics, "static_coverage": len(labelled & static) / max(len(static), 1),
            "static_tracks": len(static), "moving_labelled": len(labelled - static),
            "moving_tracks": len(seen - static), "points": result.report["points"], "images": result.report["images"],
            "s_per_frame": seconds / seq.num_frames, "cpu_s_per_frame": cpu / seq.num_frames, **{f"t_{k}": v for k, v in result.report["seconds"].items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--features", nargs="+", default=["sift", "aliked"], choices=["sift", "aliked"])
    parser.add_argument("--centers", nargs="+", default=["barycentre"], choices=["barycentre", "cuboid"])
    parser.add_argument("--rigs", nargs="+", default=["mono"], choices=["mono", "stereo"],
                        help="image_02 only, or image_02 + image_03 (renders the clip with the second camera)")
    parser.add_argument("--window", type=int, default=4, help="frames matched ahead of each frame")
    parser.add_argument("--cross-camera-window", type=int, default=None,
                        help="stereo: image_02 / image_03 pairs at most this many frames apart (default: --window)")
    parser.add_argument("--max-keypoints", type=int, default=None, help="default: 4096 SIFT, 1024 ALIKED")
    parser.add_argument("--resize", type=int, default=None, help="ALIKED: longer image side (default native)")
    parser.add_argument("--torch-threads", type=int, default=1, help="ALIKED / LightGlue intra-op threads")
    parser.add_argument("--work", type=Path, default=Path("bench/out/pseudolabel"))
    args = parser.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    rows = []
    for seed in args.seeds:
        split = clip_for(seed, args.frames, args.work / "clips", "stereo" in args.rigs)
        for feature in args.features:
            for rig in args.rigs:
                for center in args.centers:
                    out = args.work / f"f{args.frames}-s{seed}-{feature}-{rig}-{center}"
                    m = evaluate(split, feature, center, rig == "stereo", out, args)
                    rows.append({"seed": seed, "feature": feature, "rig": rig, "center": center, **m})
                    print(json.dumps(rows[-1]), flush=True)
    columns = ["seed", "feature", "rig", "center", "count", "delta1", "delta2", "delta3", "abs_rel", "sq_rel", "rmse",
               "rmse_log", "static_coverage", "moving_labelled", "points", "s_per_frame", "cpu_s_per_frame"]
    print(tabulate([[r[c] for c in columns] for r in rows], headers=columns, floatfmt=".3f"))
    print("\ntargets (issue 4):", ", ".join(f"{k} {op} {v}" for k, (op, v) in TARGETS.items()))
    print("paper (SfM pseudo labels):", "; ".join(f"{d}: AbsRel {v['abs_rel']}, delta1 {v['delta1']}"
                                                 for d, v in PAPER.items()))
    for r in rows:
        verdict = []
        for k, (op, v) in TARGETS.items():
            ok = r[k] <= v if op == "<=" else r[k] >= v
            verdict.append(f"{k} {r[k]:.3f} ({'ok' if ok else 'MISS'}, ratio {r[k] / v:.2f})")
        print(f"seed {r['seed']} {r['feature']}/{r['rig']}/{r['center']}: " + "; ".join(verdict))


if __name__ == "__main__":
    main()
