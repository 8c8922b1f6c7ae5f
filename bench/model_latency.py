"""Model size, inference latency and training cost of P3DTrack vs the baseline without 3DRL and GNN.

Prints parameter counts (paper: 24.42 M full vs 22.65 M baseline, ReID ResNet-50 not counted),
per-frame latency of both models at 1242x375 and 1920x1280 (network, ReID of the objects, association
with the previous frame's objects), and one training step's time and peak memory at batch 8.
Weights are random: latency does not depend on them, and a fixed number of objects per frame
(--objects) keeps the ReID and association work the same for both models.

    python bench/model_latency.py                     # CPU; CUDA too when available
    python bench/model_latency.py --train-input 384x1280 --device cuda
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from model.nets import NetConfig, P3DTrackModel
from model.nets.association import object_features
from model.nets.matching import linear_assignment, qp_match, qp_matrices
from model.nets.model import cell_points
from model.train.config import TrainConfig
from model.train.losses import P3DTrackLoss


def size(text: str) -> tuple[int, int]:
    w, h = text.lower().split("x")
    return int(w), int(h)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def random_boxes(rng: np.random.Generator, n: int, width: int, height: int) -> torch.Tensor:
    x1 = rng.uniform(0, width * 0.9, n)
    y1 = rng.uniform(0, height * 0.8, n)
    w = rng.uniform(16, max(17.0, width * 0.1), n)
    h = rng.uniform(16, max(17.0, height * 0.3), n)
    return torch.tensor(np.stack([x1, y1, np.minimum(x1 + w, width), np.minimum(y1 + h, height)], 1),
                        dtype=torch.float32)


@torch.no_grad()
def one_frame(model: P3DTrackModel, image: torch.Tensor, boxes: torch.Tensor, previous: torch.Tensor,
              device: torch.device) -> tuple[float, float, float]:
    """Seconds of the network (backbone, heads, decoding, 3DRL), the ReID of the boxes, and the association."""
    objects = len(boxes)
    t0 = time.perf_counter()
    out = model(image)
    model.decode(out, model.config.score_threshold)
    width = out["feat"].shape[3]
    index = torch.randint(0, out["feat"].shape[2] * width, (1, objects), device=device)
    feat3d = None
    if model.rep3d is not None:
        points = cell_points(index, width) * model.config.stride
        centers, _ = model.centers_at(out, index, points, *model.image_geometry(None, image.shape[3], image.shape[2]))
        feat3d = model.rep3d.encode(centers[0])
    sync(device)
    t1 = time.perf_counter()
    appearance = model.embed(image[0], boxes)
    sync(device)
    t2 = time.perf_counter()
    h = object_features(appearance, feat3d)
    if model.rep3d is not None:
        model.association.match(previous[:, :h.shape[1]], h)
    else:  # the baseline: Hungarian on appearance similarity
        linear_assignment((previous[:, :h.shape[1]] @ h.T).cpu().numpy())
    sync(device)
    return t1 - t0, t2 - t1, time.perf_counter() - t2


def frame_latency(models: dict[str, P3DTrackModel], width: int, height: int, objects: int, repeats: int,
                  device: torch.device) -> dict[str, dict[str, float]]:
    """Median seconds per frame of each model; runs alternate between the models so that the load of a
    shared machine weighs on both alike, after one warm-up run each at this size."""
    rng = np.random.default_rng(0)
    image = torch.rand(1, 3, (height + 31) // 32 * 32, (width + 31) // 32 * 32, device=device)
    boxes = random_boxes(rng, objects, width, height).to(device)
    previous = torch.randn(objects, 2048, device=device)
    runs: dict[str, list[tuple[float, float, float]]] = {name: [] for name in models}
    for run in range(repeats + 1):
        for name, model in models.items():
            seconds = one_frame(model, image, boxes, previous, device)
            if run:
                runs[name].append(seconds)
    result = {}
    for name, rows in runs.items():
        network, reid, association = (float(np.median(col)) for col in zip(*rows))
        result[name] = {"network": network, "reid": reid, "association": association,
                        "total": network + reid + association}
    return result


def matching_speed(device: torch.device, sizes: tuple[int, ...], batch: int) -> None:
    """The batched QP layer (forward + backward) against cvxpy solving the same instances one by one."""
    try:
        import cvxpy as cp
    except ImportError:
        cp = None
    print(f"\ngraph-matching layer, batch {batch} of n x n instances (s per batch)")
    print(f"  {'n':>4} {'ours fwd+bwd':>13} {'cvxpy fwd':>10} {'ratio':>7}")
    for n in sizes:
        g = torch.Generator().manual_seed(n)
        vertex = (3 * torch.randn(batch, n, n, generator=g)).to(device).requires_grad_()
        a_t = torch.rand(batch, n, n, generator=g).to(device)
        a_d = torch.rand(batch, n, n, generator=g).to(device)
        qp_match(vertex, a_t, a_d).sum().backward()  # warm-up
        sync(device)
        t0 = time.perf_counter()
        qp_match(vertex, a_t, a_d, tol=1e-8).sum().backward()
        sync(device)
        ours = time.perf_counter() - t0
        reference = float("nan")
        if cp is not None:
            q, p = qp_matrices(vertex.detach().double(), a_t.double(), a_d.double(), 1.0)
            q, p = q.cpu().numpy(), p.cpu().numpy()
            t0 = time.perf_counter()
            for b in range(batch):
                x = cp.Variable(n * n)
                grid = cp.reshape(x, (n, n), order="C")
                cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(q[b])) + p[b] @ x),
                           [cp.sum(grid, axis=1) <= 1, cp.sum(grid, axis=0) <= 1, x >= 0]).solve(solver=cp.CLARABEL)
            reference = time.perf_counter() - t0
        print(f"  {n:>4} {ours:13.3f} {reference:10.3f} {reference / ours:7.2f}")


def synthetic_batch(model: P3DTrackModel, cfg: TrainConfig, frames: int, objects: int,
                    device: torch.device) -> dict[str, torch.Tensor]:
    """A batch shaped like FrameDataset's: frames in pairs sharing track ids, `objects` boxes each, seen by
    the camera the network assumes without intrinsics."""
    rng = np.random.default_rng(0)
    net = model.config
    height, width = cfg.input_size
    camera, extent = model.image_geometry(None, width, height)
    fh, fw = height // net.stride, width // net.stride
    k = cfg.max_objects
    batch = {"image": torch.randn(frames, 3, height, width), "hm": torch.zeros(frames, net.num_classes, fh, fw),
             "ind": torch.zeros(frames, k, dtype=torch.long), "mask": torch.zeros(frames, k, dtype=torch.bool),
             "cls": torch.zeros(frames, k, dtype=torch.long), "ltrb": torch.zeros(frames, k, 4),
             "offset": torch.rand(frames, k, 2), "boxes": torch.zeros(frames, k, 4),
             "track": torch.full((frames, k), -1, dtype=torch.long), "c3d": torch.zeros(frames, k, 3),
             "c3d_mask": torch.zeros(frames, k, dtype=torch.bool), "camera": camera.cpu().repeat(frames, 1),
             "extent": extent.cpu().repeat(frames, 1)}
    n = min(objects, k)
    for f in range(frames):
        boxes = random_boxes(rng, n, width, height)
        centres = ((boxes[:, :2] + boxes[:, 2:]) / 2 / net.stride).long()
        centres[:, 0].clamp_(max=fw - 1)
        centres[:, 1].clamp_(max=fh - 1)
        batch["boxes"][f, :n] = boxes
        batch["ind"][f, :n] = centres[:, 1] * fw + centres[:, 0]
        batch["hm"][f, 0, centres[:, 1], centres[:, 0]] = 1.0
        batch["mask"][f, :n] = True
        batch["track"][f, :n] = torch.from_numpy(rng.permutation(n))
        batch["c3d"][f, :n] = torch.tensor(rng.normal([0, 1, 20], [5, 1, 10], (n, 3)), dtype=torch.float32)
        batch["c3d_mask"][f, :n] = True
    return {key: v.to(device) for key, v in batch.items()}


def train_step(args: argparse.Namespace, stage: str) -> tuple[float, int]:
    """Seconds of one training step of `stage` (after one untimed) and the peak memory; run in a process of
    its own for a clean peak."""
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    width, height = size(args.train_input)
    cfg = TrainConfig(input_size=(height, width), batch_size=args.batch, max_objects=args.objects)
    model = P3DTrackModel(NetConfig.full()).to(device).train()
    loss_fn = P3DTrackLoss(model, cfg)
    params = [p for n, p in model.named_parameters() if not n.startswith("reid.")]
    optimizer = torch.optim.Adam(params, lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)
    amp = device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=amp)
    batch = synthetic_batch(model, cfg, args.batch, args.objects, device)
    seconds = []
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    for _ in range(2):
        t0 = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.float16, enabled=amp):
            total = loss_fn(batch, stage)["total"]
        optimizer.zero_grad()
        scaler.scale(total).backward()
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        scaler.step(optimizer)
        scaler.update()
        sync(device)
        seconds.append(time.perf_counter() - t0)
    peak = (torch.cuda.max_memory_allocated(device) if device.type == "cuda"
            else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    return seconds[-1], peak


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--sizes", default="1242x375,1920x1280")
    parser.add_argument("--objects", type=int, default=20, help="objects per frame for ReID and association")
    parser.add_argument("--repeats", type=int, default=None, help="timed runs per size (default: 3 CPU, 20 GPU)")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads (1: robust on a shared machine)")
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--match-sizes", default="10,20,32", help="n of the n x n graph-matching instances timed")
    parser.add_argument("--train-input", default=None,
                        help="WxH of the training step (default: 1280x384 on GPU, 640x192 on CPU)")
    parser.add_argument("--skip-train", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    repeats = args.repeats or (20 if device.type == "cuda" else 3)
    args.train_input = args.train_input or ("1280x384" if device.type == "cuda" else "640x192")
    print(f"device: {device} ({torch.cuda.get_device_name(device) if device.type == 'cuda' else f'{args.threads} CPU threads'})"
          f", torch {torch.__version__}")

    full = P3DTrackModel(NetConfig.full()).to(device).eval()
    base = P3DTrackModel(NetConfig.full(with_3d=False, gnn_layers=0)).to(device).eval()
    count = lambda m: sum(p.numel() for p in m.parameters()) / 1e6
    print("\nparameters (M)           ours    paper")
    print(f"  full P3DTrack       {full.detector_parameters() / 1e6:8.2f}    24.42")
    print(f"  baseline (no 3DRL/GNN) {base.detector_parameters() / 1e6:5.2f}    22.65")
    print(f"    DLA-34 + DLA-up/IDA-up {count(full.backbone):5.2f}")
    print(f"    CenterNet heads     {count(full.heads):8.2f}")
    print(f"    3DRL (MLP + FC)     {count(full.rep3d):8.2f}")
    print(f"    GNN + matching      {count(full.association):8.2f}")
    print(f"  ReID ResNet-50 + FC   {count(full.reid):8.2f}    (separate network; in neither count)")

    print(f"\nlatency per frame (s, median of {repeats}; {args.objects} objects; network = backbone + heads + "
          "decoding + 3DRL)")
    print(f"  {'size':>10} {'model':>9} {'network':>9} {'reid':>8} {'assoc':>8} {'total':>8}  {'fps':>6}")
    for text in args.sizes.split(","):
        width, height = size(text)
        rows = frame_latency({"baseline": base, "full": full}, width, height, args.objects, repeats, device)
        for name, r in rows.items():
            print(f"  {text:>10} {name:>9} {r['network']:9.3f} {r['reid']:8.3f} {r['association']:8.4f} "
                  f"{r['total']:8.3f}  {1 / r['total']:6.2f}")
        print(f"  {text:>10} full/baseline total: {rows['full']['total'] / rows['baseline']['total']:.3f}")

    matching_speed(device, tuple(int(n) for n in args.match_sizes.split(",")), args.batch)
    if args.skip_train:
        return
    print(f"\ntraining step, batch {args.batch}, input {args.train_input}, {args.objects} objects a frame"
          f"{', fp16 autocast' if device.type == 'cuda' else ''} (second of two steps; peak memory "
          f"{'allocated on the GPU' if device.type == 'cuda' else 'RSS of the process'})")
    for stage in ("det", "3drl", "assoc"):
        # a pool of one fresh process per stage: its peak is the stage's own, and its failure is raised here
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            seconds, peak = pool.submit(train_step, args, stage).result()
        note = f" ({args.batch // 2} frame pairs: frozen ReID, GNN, QP matching)" if stage == "assoc" else ""
        print(f"  {stage:6s} {seconds:8.2f} s/step  peak {peak / 2**30:6.2f} GiB{note}")


if __name__ == "__main__":
    main()
