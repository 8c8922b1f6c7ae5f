"""A P3DTrack checkpoint trained on generated `kitti-like` clips, with this library alone (no service).

    synthesise -> pseudo-label (SfM) -> train -> train the GNN without 3D -> train the baseline network
    -> evaluate on held-out clips

    .venv/bin/python -m model.train.synthetic --out checkpoints/kitti-like      (`make checkpoint`)

Stages compose through files in OUT and a stage whose output exists is skipped, so an interrupted
run continues where it stopped (training resumes from its own checkpoint); labels made with other
labeller settings than the recipe's are made again, and the network is then trained again; networks
trained with other settings than the recipe's (network, NMS, schedule, labels), or saved in another
checkpoint format version (or resuming from one), are trained again; and a recipe whose clips differ
from those in OUT (frames, size, seeds) is refused:

    OUT/recipe.json                  the recipe of the latest run, written before its first stage

    OUT/clips/NNNN/training/...      KITTI layout: images, labels, calib, poses (held-out clips too)
    OUT/clips-WxH/NNNN/training/...  the same clips at the labeller's resolution (KITTI's 1242x375)
    OUT/pseudo-WxH-CENTRE/NNNN/labels.txt   SfM pseudo labels (+ points.ply, report.json) of every clip
    OUT/train/model.pt               the checkpoint (+ log.jsonl); `load_model` reads it
    OUT/train-no3d/model.pt          the same detector and ReID, no 3DRL, and a GNN trained on appearance
                                     alone: the "+ GNN" ablation rows' association (bench/learned_tracking.py)
    OUT/train-baseline/model.pt      the same schedule without any 3D label and without 3DRL: the paper's
                                     baseline network, whose detector never learnt from 3D
    OUT/metrics.json                 the recipe, the training losses, the held-out evaluation and the
                                     environment that wrote it (package versions, CPU)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from model.nets import NetConfig
    from model.train import TrainConfig

RECIPE_COMMAND = ".venv/bin/python -m model.train.synthetic --out {out} --labels {labels} --train-seed {seed}"
# The packages whose arithmetic the checkpoint depends on: two runs of the recipe that differ are
# first compared on these and on the CPU (torch picks its kernels by the CPU's vector instructions).
NUMERIC_PACKAGES = ("torch", "torchvision", "numpy", "scipy", "pycolmap", "opencv-python-headless")


@dataclass
class SyntheticRecipe:
    """Clips and schedule; the defaults train the `small` network, and the baseline network beside it, in
    about two hours on 2 CPU cores (`jobs` 2).

    More scenes rather than more passes over a few: 32 training clips at half the epochs of 16 (about
    the same steps) gave the full tracker on the validation clips (seeds 700-703, 710-713, kitti-mono)
    HOTA +0.7 and MOTA +3.3 (a better detector), IDF1 -0.9 and 28 more ID switches; 16 clips at half
    the epochs of 8 had gained HOTA +3.1 (bench/runs.md, "The 32-clip checkpoint"). 64 clips at the same
    epochs (twice the steps) gave the full tracker HOTA +3.6 to +7.6 and MOTA +2.7 to +6.1 on the 12
    held-out clips at four draws, and the 3D representation's margins over the baseline MOTA +0.57 /
    IDF1 +2.19 on the 24 fresh ones, against +0.20 / +1.14 with 32 ("A thirty-fifth run"). A 3DRL stage
    of 2 epochs fit the labels better but gave 28 more ID switches and MOTA -0.6 on the same clips."""

    train_clips: int = 64
    heldout_clips: int = 2
    frames: int = 60
    width: int = 624
    height: int = 188
    # SfM sees each clip rendered at KITTI's full resolution, as a real video is recorded before it is
    # downscaled for the network, which trains and runs on the clips at width x height; and it takes the
    # cuboid around each cluster as the centre, since the barycentre sits on the faces the camera saw. On
    # the training clips the static objects' labels have a median error of 0.29 m this way, against 1.18 m
    # with barycentres at 624x188 (the paper's labeller; AbsRel 0.028 against 0.089; docs/model.md).
    sfm_width: int = 1242
    sfm_height: int = 375
    sfm_center: str = "cuboid"
    seed: int = 100  # clip i uses seed + i: other seeds than the demo's and the benchmarks'
    net: str = "small"
    labels: str = "sfm"  # 3D supervision: "sfm" pseudo labels (the method), or "truth" (every object's true centre)
    # Box NMS of the detector's decoding: the `small` network's heatmap often keeps two peaks on one car
    # (boxes at IoU 0.3-0.7) and each starts a tracklet; 0.3 gave a higher HOTA than 0.4, 0.5 and 0.7 in
    # every tracker row on 4 validation clips (seeds 700-703, used by no training run or benchmark).
    nms_iou: float = 0.3
    # L3D's weight: at 1.0 the 3D loss pulls the `small` network's shared backbone from detection (HOTA -2.9
    # against the baseline network on 4 held-out clips); of 1.0, 0.3, 0.1 and 0.03, trained on from the end
    # of the det stage, 0.03 gave the full tracker the highest HOTA and MOTA on the validation clips (seeds
    # 700-703, 710-713): 68.1 and 80.5 against 65.0 and 78.4 at 1.0, with 95 ID switches against 83. On the
    # benchmark's 12 held-out clips it gains HOTA +2.3 and MOTA +1.4 over 1.0, with 179 ID switches against
    # 136 (bench/runs.md, "The 3D loss weight" and "An eighth run"); with no depth loss in the det stage,
    # 0.01 and 0.003 gave lower HOTA, MOTA and IDF1 on the validation clips ("An eleventh run"). The depth
    # loss (`w_depth` 0.1) starts with the 3drl stage, so the det stage trains the detector as the baseline
    # network's: on the validation clips the full tracker gained HOTA +0.73, MOTA +1.05 and IDF1 +1.22 with
    # 86 ID switches against 95, and on the 12 held-out clips MOTA +1.12 with 149 against 179; the centres'
    # AbsRel went from 0.131 to 0.186, still below the paper's labels' on the objects they cover (0.079
    # against 0.082). Without any depth loss it doubled, 0.256 ("A ninth run", "A tenth run").
    train: dict[str, Any] = field(default_factory=lambda: {
        "batch_size": 4, "input_size": [192, 640], "lr": 1e-3, "reid_lr": 1e-3, "warmup_iters": 100,
        "resize_range": [1.0, 1.0], "epochs_reid": 3, "epochs_det": 2, "epochs_3drl": 1, "epochs_assoc": 1,
        "epochs_gnn": 1, "reid_max_crops_per_track": 8, "max_objects": 24, "checkpoint_every": 100, "w_3d": 0.03,
        "depth_stages": ["3drl", "assoc"],
    })

    def __post_init__(self) -> None:
        if self.labels not in ("sfm", "truth"):
            raise ValueError(f"labels must be 'sfm' or 'truth', got {self.labels!r}")
        if self.sfm_center not in ("barycentre", "cuboid"):
            raise ValueError(f"sfm_center must be 'barycentre' or 'cuboid', got {self.sfm_center!r}")

    def train_config(self, **options: Any) -> TrainConfig:
        """TrainConfig's defaults, then the recipe's schedule and network, then `options`."""
        from model.train import TrainConfig

        return TrainConfig.from_dict({**TrainConfig().to_dict(), **self.train, "net": self.net, **options})

    def set_training(self, assignments: list[str]) -> None:
        """`key=value` TrainConfig assignments over `train` (an experiment): TrainConfig checks and names each."""
        merged = self.train_config().override(assignments).to_dict()
        self.train.update({key: merged[key] for key in (item.partition("=")[0] for item in assignments)})

    def command(self, out: Path) -> str:
        """The CLI command that trains this recipe: its training options that differ from the recipe's own as --set."""
        def text(value: Any) -> str:
            if isinstance(value, (list, tuple)):
                return ",".join(map(text, value))
            return value if isinstance(value, str) else json.dumps(value)

        own = SyntheticRecipe()
        changed = [f"{key}={text(value)}" for key, value in self.train.items()
                   if key != "seed" and json.dumps(value) != json.dumps(own.train.get(key))]
        clips = f" --train-clips {self.train_clips}" if self.train_clips != own.train_clips else ""
        return RECIPE_COMMAND.format(out=out, labels=self.labels, seed=self.train.get("seed", 0)) + clips + "".join(
            f" --set {item}" for item in changed)

    def all_clips(self) -> list[str]:
        """Sequence names: the training clips first, then the held-out ones."""
        return [f"{i:04d}" for i in range(self.train_clips + self.heldout_clips)]

    def clip_names(self) -> tuple[list[str], list[str]]:
        names = self.all_clips()
        return names[:self.train_clips], names[self.train_clips:]


def clip_root(out: Path, name: str, size: tuple[int, int] | None = None) -> Path:
    """A clip's KITTI root: the network's clips, or with `size` (w, h) the same clip rendered at that size."""
    return out / ("clips" if size is None else "clips-{}x{}".format(*size)) / name / "training"


def sfm_size(recipe: SyntheticRecipe) -> tuple[int, int] | None:
    """The size of the clips SfM labels, None when it is the network's own."""
    size = (recipe.sfm_width, recipe.sfm_height)
    return None if size == (recipe.width, recipe.height) else size


def pseudo_dir(out: Path, recipe: SyntheticRecipe, name: str) -> Path:
    return out / f"pseudo-{recipe.sfm_width}x{recipe.sfm_height}-{recipe.sfm_center}" / name


def synthesise(out: Path, recipe: SyntheticRecipe, say: Any) -> None:
    """Every clip at the network's size and, when it differs, at the labeller's (same scene and ids)."""
    from model.synth import generate, preset

    for size in dict.fromkeys([None, sfm_size(recipe)]):
        width, height = size or (recipe.width, recipe.height)
        for index, name in enumerate(recipe.all_clips()):
            root = clip_root(out, name, size)
            if (root / "label_02" / f"{name}.txt").is_file():
                continue
            say(f"synthesise clip {name} at {width}x{height}")
            generate(preset("kitti-like", seq=name, frames=recipe.frames, width=width, height=height,
                            seed=recipe.seed + index, write_video=False, write_mot=False, write_instances=False),
                     root.parent)


def pseudolabel(out: Path, recipe: SyntheticRecipe, say: Any) -> dict[str, dict[str, Any]]:
    """SfM labels of every clip (the held-out ones too: the benchmark compares them with the network)."""
    from model.formats.kitti import load_sequence
    from model.pseudolabel.assign import AssignConfig
    from model.pseudolabel.clip import from_kitti
    from model.pseudolabel.main import PseudoLabelConfig, run

    config = PseudoLabelConfig(assign=AssignConfig(center=recipe.sfm_center))
    settings = json.loads(json.dumps(asdict(config)))  # as report.json holds them: lists, not tuples
    reports = {}
    for name in recipe.all_clips():
        folder = pseudo_dir(out, recipe, name)
        report = json.loads((folder / "report.json").read_text()) if (folder / "report.json").is_file() else {}
        if report.get("config") != settings:  # none yet, or made with other settings (an earlier labeller)
            say(f"pseudo-label clip {name} at {recipe.sfm_width}x{recipe.sfm_height} ({recipe.sfm_center} centres)")
            report = run(from_kitti(load_sequence(clip_root(out, name, sfm_size(recipe)), name, require_labels=True)),
                         folder, config).report
        reports[name] = {k: report[k] for k in ("points", "tracks", "tracks_labelled", "labels", "seconds_total")}
        # two runs of the recipe that train different networks are first compared on these
        reports[name]["labels_sha256"] = hashlib.sha256((folder / "labels.txt").read_bytes()).hexdigest()
    return reports


def label_file(out: Path, recipe: SyntheticRecipe, name: str) -> Path:
    """The 3D supervision of one clip: its SfM labels, or the true centre of every object (written once)."""
    if recipe.labels == "sfm":
        return pseudo_dir(out, recipe, name) / "labels.txt"
    from model.formats.kitti import load_sequence
    from model.formats.pseudolabels import format_pseudo_labels

    path = out / "truth" / f"{name}.txt"
    if not path.is_file():
        seq = load_sequence(clip_root(out, name), name, require_images=False, require_labels=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(format_pseudo_labels([(o.frame, o.track_id, *o.center_3d) for o in seq.labels
                                              if o.has_3d and o.track_id >= 0]))
    return path


def _train_into(folder: Path, out: Path, recipe: SyntheticRecipe, say: Any, net: NetConfig, with_labels: bool,
                init: Path | None = None, **options: Any) -> dict[str, Any]:
    """Train (or resume) a network on the recipe's training clips into `folder`, with their 3D labels or
    without; a finished run (model.pt there) is read, not redone. `options`: TrainConfig values."""
    from model.nets import read_checkpoint
    from model.train import clip_from_kitti, train

    final = folder / "model.pt"
    if final.is_file():
        payload = read_checkpoint(final)
        return {"steps": payload["step"], "losses": payload.get("metrics", {})}
    cfg = recipe.train_config(**options)
    names, _ = recipe.clip_names()
    clips = [clip_from_kitti(clip_root(out, n), n, net.classes,
                             label_file(out, recipe, n) if with_labels else None) for n in names]
    last = [0.0]

    def progress(fraction: float, stage: str) -> None:
        if fraction - last[0] >= 0.01 or fraction >= 1.0:
            last[0] = fraction
            say(f"train {fraction:4.0%} {stage}")

    result = train(clips, cfg, folder, net_config=net, init_weights=init, resume=True, progress=progress)
    (folder / "checkpoint.pt").unlink(missing_ok=True)  # the resume state: model.pt is the result
    return {"steps": result.steps, "losses": result.metrics}


def train_network(out: Path, recipe: SyntheticRecipe, say: Any) -> dict[str, Any]:
    from model.nets import NetConfig

    return _train_into(out / "train", out, recipe, say, NetConfig.preset(recipe.net, nms_iou=recipe.nms_iou), True)


def train_gnn_without_3d(out: Path, recipe: SyntheticRecipe, say: Any) -> dict[str, Any]:
    """The paper's "+ GNN" row trains its network without 3D; here the trained network's detector and
    ReID are kept (frozen) and only a new association head learns, on appearance alone, so that the
    ablation rows still re-link the same detections."""
    from model.nets import NetConfig, read_checkpoint

    start = out / "train" / "model.pt"
    net = NetConfig.from_dict({**read_checkpoint(start)["net_config"], "with_3d": False})
    return _train_into(out / "train-no3d", out, recipe, say, net, False, init=start, stages=["gnn"])


def train_baseline_network(out: Path, recipe: SyntheticRecipe, say: Any) -> dict[str, Any]:
    """The network of the paper's baseline rows: every stage of the schedule, with no depth or 3D loss and no
    3DRL, so that the full network's lead over it includes what 3D supervision does to the shared backbone."""
    from model.nets import NetConfig

    net = NetConfig.preset(recipe.net, nms_iou=recipe.nms_iou, with_3d=False)
    return _train_into(out / "train-baseline", out, recipe, say, net, False)


def environment() -> dict[str, Any]:
    """Python, the installed versions of `NUMERIC_PACKAGES`, the CPU and torch's kernels and threads."""
    import platform
    from importlib import metadata

    import torch

    env: dict[str, Any] = {"python": platform.python_version()}
    for name in NUMERIC_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    cpuinfo = Path("/proc/cpuinfo")
    first: dict[str, str] = {}  # the first CPU's fields
    for line in cpuinfo.read_text().splitlines() if cpuinfo.is_file() else []:
        key, _, value = line.partition(":")
        first.setdefault(key.strip(), value.strip())
    env["cpu"] = first.get("model name", platform.processor())
    # A virtual machine's model name is often generic; the model number, the cache (GEMM kernels block by
    # it) and the vector extensions tell two hosts apart.
    env["cpu_id"] = " ".join(f"{k} {first[k]}" for k in ("cpu family", "model", "stepping") if k in first)
    env["cpu_cache"] = first.get("cache size", "")
    env["cpu_vector_isa"] = sorted(f for f in first.get("flags", "").split() if f.startswith(("avx", "amx", "fma")))
    env["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    env["torch_threads"] = torch.get_num_threads()
    return env


# What an earlier run in OUT was made with decides what it can keep: clips are found by name, so clips of
# other frames, size or seeds would be mixed in; networks are found by file, so the settings they were
# trained with are compared here (new clips and new labels are found by the stages themselves).
CLIP_FIELDS = ("frames", "width", "height", "seed")
NETWORK_FIELDS = ("net", "nms_iou")


def _stale_networks(out: Path, recipe: SyntheticRecipe) -> list[str]:
    """The network folders in OUT an earlier run (OUT/recipe.json, or an older run's metrics.json) trained with
    other settings than `recipe`'s; refuses a recipe whose clips differ from those in OUT."""
    earlier = out / "recipe.json"
    if not earlier.is_file():
        earlier = out / "metrics.json"
    if not earlier.is_file():
        return []
    data = json.loads(earlier.read_text())
    before = data.get("recipe", data)
    now = json.loads(json.dumps(asdict(recipe)))
    clips = [key for key in CLIP_FIELDS if before.get(key) != now[key]]
    if clips:
        raise ValueError(f"{out} holds clips made with {', '.join(f'{k}={before.get(k)}' for k in clips)} "
                         f"({earlier.name}), this recipe has {', '.join(f'{k}={now[k]}' for k in clips)}: "
                         "choose another --out, or remove that folder")
    from model.train import TrainConfig

    defaults = json.loads(json.dumps(TrainConfig().to_dict()))

    def schedule(r: dict[str, Any]) -> dict[str, Any]:  # TrainConfig's defaults under it: a seed of 0 is no seed
        return {**defaults, **r.get("train", {})}

    if any(before.get(key) != now[key] for key in NETWORK_FIELDS) or schedule(before) != schedule(now):
        return ["train", "train-baseline"]
    return ["train"] if before.get("labels") != now["labels"] else []


def _unreadable_networks(out: Path) -> dict[str, str]:
    """The network folders in OUT whose model.pt, or resume state, this code cannot read (another checkpoint
    format version, or a damaged file), each with the reason: left there, they would stop the run that
    reads them."""
    from model.formats.errors import FormatError
    from model.nets import read_checkpoint

    unreadable = {}
    for folder in ("train", "train-no3d", "train-baseline"):
        for name in ("model.pt", "checkpoint.pt"):
            if folder not in unreadable and (out / folder / name).is_file():
                try:
                    read_checkpoint(out / folder / name)
                except FormatError as exc:
                    unreadable[folder] = str(exc)
    return unreadable


def exit_with_parent(parent: int, every: float = 5.0) -> None:
    """End this process once `parent` is gone: a parent killed outright (SIGTERM, SIGKILL) runs no `finally`
    to stop its child, which would train on, orphaned, and race the next run for the same resume state."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _baseline_child(out: Path, recipe: SyntheticRecipe, threads: int, seconds: Any, parent: int) -> None:
    """The baseline network's training in its own process (`jobs` 2): it needs neither labels nor the full network."""
    import torch

    exit_with_parent(parent)
    torch.set_num_threads(threads)
    start = time.perf_counter()
    train_baseline_network(out, recipe, lambda message: print(
        f"[{time.perf_counter() - start:7.0f} s] baseline network: {message}", flush=True))
    seconds.value = time.perf_counter() - start


@contextmanager
def _baseline_beside(out: Path, recipe: SyntheticRecipe, seconds: dict[str, float], start: bool) -> Iterator[None]:
    """With `start`, the baseline network trains in a spawned process while the block runs, each on half of
    torch's threads (a forked child would share torch's thread pools); an interrupted block stops it (the
    next run resumes it; a parent killed outright, the child stops itself), a failed child fails the run,
    and its minutes go into `seconds`."""
    if not start:
        yield
        return
    import multiprocessing

    import torch

    threads = torch.get_num_threads()
    half = max(1, threads // 2)
    context = multiprocessing.get_context("spawn")
    child_seconds = context.Value("d", 0.0)
    child = context.Process(target=_baseline_child, args=(out, recipe, half, child_seconds, os.getpid()),
                            name="train-baseline")
    torch.set_num_threads(half)
    child.start()
    try:
        yield
    except BaseException:
        child.terminate()
        child.join()
        raise
    finally:
        torch.set_num_threads(threads)  # the evaluation has the cores to itself
    child.join()
    if child.exitcode != 0:
        raise RuntimeError(f"training the baseline network in its own process failed (exit code "
                           f"{child.exitcode}; its traceback is above); run again to resume it")
    seconds["train_baseline"] = round(child_seconds.value, 1)


def main(out: Path, recipe: SyntheticRecipe | None = None, evaluate: bool = True, jobs: int = 1) -> dict[str, Any]:
    """Run (or finish) every stage; returns what OUT/metrics.json records. With `jobs` 2 the baseline network
    trains in a second process beside the full network and its ablation head, each on half the cores' threads
    (the networks are the same as one after the other at those threads: each run is seeded on its own)."""
    recipe = recipe or SyntheticRecipe()
    if jobs not in (1, 2):
        raise ValueError(f"jobs must be 1 or 2, got {jobs}")
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    said = [0]

    def say(message: str) -> None:
        said[0] += 1
        print(f"[{time.perf_counter() - start:7.0f} s] {message}", flush=True)

    # A stage that finds its output says nothing and keeps the seconds of the run that did its work
    # (none when that run stopped before writing metrics.json); the held-out evaluation of an earlier
    # run is kept, unless a new one replaces it or the network was trained again.
    previous = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").is_file() else {}
    seconds: dict[str, float] = previous.get("seconds", {})
    ran: set[str] = set()

    def timed(stage: str, fn: Any) -> Any:
        t0, before = time.perf_counter(), said[0]
        result = fn(out, recipe, say)
        if said[0] > before:
            seconds[stage] = round(time.perf_counter() - t0, 1)
            ran.add(stage)
        return result

    stale = _stale_networks(out, recipe)
    # written before any stage, so that an interrupted run resumes against its own recipe
    (out / "recipe.json").write_text(json.dumps(asdict(recipe), indent=2))
    timed("synthesise", synthesise)
    pseudo = timed("pseudolabel", pseudolabel)

    def discard(*folders: str) -> None:
        """Drop networks made from what a stage has just made again, so that they are trained again."""
        for folder in folders:
            for stale in ("model.pt", "checkpoint.pt"):
                (out / folder / stale).unlink(missing_ok=True)

    if "synthesise" in ran:  # new clips (`--train-clips` over an earlier run): every network is stale
        discard("train", "train-baseline")
    elif "pseudolabel" in ran and recipe.labels == "sfm":  # new labels: only the network that learns them
        discard("train")
    discard(*stale)  # trained with other settings (or other labels) than this recipe's
    for folder, reason in _unreadable_networks(out).items():
        say(f"cannot read {folder}/{reason}; training it again")
        discard(folder)
    # The baseline network learns no 3D label, so the SfM and truth recipes would train the same one: truth skips it.
    beside = jobs == 2 and recipe.labels == "sfm" and not (out / "train-baseline" / "model.pt").is_file()
    with _baseline_beside(out, recipe, seconds, beside):
        trained = timed("train", train_network)
        if "train" in ran:  # a new network: the ablation network made from the old one is stale
            discard("train-no3d")
        ablation = timed("train_no3d", train_gnn_without_3d)
    baseline = timed("train_baseline", train_baseline_network) if recipe.labels == "sfm" else None
    record: dict[str, Any] = {"command": recipe.command(out), "recipe": asdict(recipe), "jobs": jobs, "pseudolabels": pseudo,
                              "training": trained, "training_no3d": ablation, "training_baseline": baseline,
                              "seconds": seconds,
                              "environment": environment()}
    if evaluate:
        from model.nets import load_model
        from model.track import make_config
        from model.track.evaluation import evaluate_clips, load_eval_clips, tracking_scores

        t0 = time.perf_counter()
        _, heldout = recipe.clip_names()
        model = load_model(out / "train" / "model.pt")
        clips = load_eval_clips([(clip_root(out, n), n, pseudo_dir(out, recipe, n) / "labels.txt") for n in heldout],
                                model)
        record["heldout"] = evaluate_clips(clips, model, ("baseline", "+3d"))
        if baseline is not None:
            plain = load_model(out / "train-baseline" / "model.pt")
            plain_clips = load_eval_clips([(c.seq.root, c.seq.name, None) for c in clips], plain)
            record["heldout"]["tracking"]["baseline_network"] = tracking_scores(plain_clips, plain,
                                                                                make_config("kitti-mono", "baseline"))
        seconds["evaluate"] = round(time.perf_counter() - t0, 1)
    elif "heldout" in previous and "train" not in ran:
        record["heldout"] = previous["heldout"]
    else:
        seconds.pop("evaluate", None)
    (out / "metrics.json").write_text(json.dumps(record, indent=2))
    say(f"done: {out / 'train' / 'model.pt'}, metrics in {out / 'metrics.json'}")
    return record


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("checkpoints/kitti-like"))
    parser.add_argument("--labels", choices=["sfm", "truth"], default="sfm",
                        help="3D supervision: SfM pseudo labels (the method) or the true centres (labels without SfM's errors: Table 4)")
    parser.add_argument("--train-seed", type=int, default=0,
                        help="seed of the network's initialisation and batches (another training run of the same data)")
    parser.add_argument("--train-clips", type=int, default=SyntheticRecipe.train_clips,
                        help="training clips (seeds 100 on; the same epochs, so the steps grow with them)")
    parser.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE",
                        help="a training option over the recipe's, e.g. w_depth=0.02 or depth_stages=det,3drl,assoc "
                             "(TrainConfig's names; repeatable): an experiment, recorded in metrics.json")
    parser.add_argument("--no-eval", action="store_true", help="stop after training")
    parser.add_argument("--jobs", type=int, choices=[1, 2], default=1,
                        help="2: train the baseline network in a second process beside the full network "
                             "(each on half the threads; `make checkpoint` on 2 cores)")
    args = parser.parse_args()
    if args.train_clips < 1:
        parser.error(f"--train-clips must be at least 1, got {args.train_clips}")
    recipe = SyntheticRecipe(train_clips=args.train_clips, labels=args.labels)
    recipe.train["seed"] = args.train_seed
    try:
        recipe.set_training(args.assignments)
    except ValueError as exc:
        parser.error(str(exc))
    main(args.out, recipe, evaluate=not args.no_eval, jobs=args.jobs)
