"""The paper's ablation rows (Tables 2, 3, 5) on real KITTI motion: PointRCNN detections, sequences 0000-0010.

The same rows with learned weights, on generated clips, are `bench/learned_tracking.py`; this
script is their counterpart on real driving data, where no images (hence no network) are available.

The images of these sequences are not in the shared data, so appearance embeddings are simulated:
each detection overlapping a ground-truth car (IoU >= 0.5) gets that object's prototype plus Gaussian
noise (`--noise`, same-object cosine about 1 / (1 + noise^2)), others a random vector. Prototypes share
a common "car" part (`--shared`: cosine between two cars' prototypes), as real ReID features do. The
3D term uses the detector's 3D centres and the Kalman filter (geometric scorer); without a network
the "+gnn" rows equal the rows before them, and Table 4 (the 3D representation learned from SfM
labels or from true 3D) needs images, so neither is measured here.

    .venv/bin/python bench/ablations.py [--seqs 0000,0001] [--noise 0.5] [--shared 0.3] [--rows +3d ...]
        [--set KEY=VALUE ...]

`--set` puts tracker settings over the `kitti` preset on every row (e.g. `box_gate=true`), so
that a setting is measured against the rows as they are: run it once with and once without.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kitti_tracking import BENCH_CONFIG, DEFAULT_DATA, Sequence, load, score

from model.formats.kitti import read_labels
from model.track import ABLATIONS, Tracker, make_config, parse_settings, track_sequence
from model.track.tracker import box_iou
from model.types import Detections

DIM = 32


def with_embeddings(seq: Sequence, noise: float, shared: float, rng: np.random.Generator) -> dict[int, Detections]:
    """The sequence's detections with simulated appearance embeddings (see the module docstring)."""
    labels = [o for o in read_labels(seq.gt) if o.type in ("Car", "Van") and o.track_id >= 0]
    common = rng.normal(size=DIM) / np.sqrt(DIM)
    prototypes = {tid: np.sqrt(shared) * common + np.sqrt(1 - shared) * rng.normal(size=DIM) / np.sqrt(DIM)
                  for tid in {o.track_id for o in labels}}
    by_frame: dict[int, list] = {}
    for o in labels:
        by_frame.setdefault(o.frame, []).append(o)
    out = {}
    for frame, d in seq.dets.items():
        emb = rng.normal(size=(len(d), DIM)) / np.sqrt(DIM)
        gt = by_frame.get(frame, [])
        if gt:
            iou = box_iou(d.boxes, np.array([o.bbox for o in gt]))
            best = iou.argmax(axis=1)
            for i in np.flatnonzero(iou.max(axis=1) >= 0.5):
                emb[i] = prototypes[gt[best[i]].track_id] + noise * rng.normal(size=DIM) / np.sqrt(DIM)
        out[frame] = Detections(d.boxes, d.scores, centers=d.centers, embeddings=emb.astype(np.float32))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA)
    parser.add_argument("--seqs", default=",".join(f"{i:04d}" for i in range(11)))
    parser.add_argument("--noise", type=float, default=0.5, help="embedding noise (same-object cosine ~ 1/(1+n^2))")
    parser.add_argument("--shared", type=float, default=0.3, help="cosine between two objects' prototypes")
    parser.add_argument("--rows", nargs="*", choices=list(ABLATIONS), default=list(ABLATIONS), metavar="ROW",
                        help=f"ablation rows (default all: {', '.join(ABLATIONS)})")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", dest="overrides",
                        help="tracker settings over the kitti preset, e.g. box_gate=true (every row)")
    args = parser.parse_args()
    try:
        overrides = parse_settings(args.overrides)
        configs = {name: make_config("kitti", name, **{**BENCH_CONFIG, **overrides}) for name in args.rows}
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    if not (args.data / "training" / "label_02").is_dir():
        sys.exit(f"KITTI tracking data not found under {args.data} (see ../shared/data/README.md)")
    from tabulate import tabulate

    seqs = load(args.data, args.seqs.split(","))
    rng = np.random.default_rng(0)
    dets = {s.name: with_embeddings(s, args.noise, args.shared, rng) for s in seqs}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, config in configs.items():
            tracker = Tracker(config)
            results = {s.name: track_sequence(tracker, dets[s.name], s.num_frames, s.poses)[0] for s in seqs}
            m = score(seqs, results, Path(tmp))
            rows.append([name, *(100 * m[k] for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1")), int(m["IDSW"])])
            print(f"{name}: HOTA {rows[-1][1]:.2f}", flush=True)
    print(f"\n{len(seqs)} sequences, class car, simulated embeddings (noise {args.noise}, shared {args.shared}), "
          f"geometric scorer{''.join(f', {item}' for item in args.overrides)}")
    print(tabulate(rows, headers=["ablation", "HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW"], floatfmt=".2f"))


if __name__ == "__main__":
    main()
