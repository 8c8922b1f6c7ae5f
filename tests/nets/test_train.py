"""Tiny training lowers every loss; checkpoints round-trip bit-exactly, resume, and fail clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from model.formats.errors import FormatError
from model.nets import NetConfig, P3DTrackModel, load_backbone_weights, load_model, save_checkpoint
from model.train import TrainConfig, clip_from_kitti, train
from model.train.data import FrameDataset, collate
from model.train.engine import init_model
from model.train.losses import P3DTrackLoss
from model.train.reid import CropBank, batch_hard_triplet


def _losses(model: P3DTrackModel, cfg: TrainConfig, batch: dict[str, torch.Tensor]) -> dict[str, float]:
    """All losses of the last stage on one fixed batch (train-mode BatchNorm, no update)."""
    model.train()
    with torch.no_grad():
        return {k: float(v) for k, v in P3DTrackLoss(model, cfg)(batch, "assoc").items()}


def test_tiny_training_lowers_every_loss(tiny_kitti: tuple[Path, Path], tmp_path: Path) -> None:
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    # The recipe's learning rate: at 3e-3 five steps overshot L3D on the AMD AVX2 host's kernels (11.7 -> 74.2 at
    # seed 1, 11.6 -> 28.9 at seed 3), where 1e-3 lowers every loss at seeds 1-4.
    cfg = TrainConfig.tiny(stages=("reid", "det", "3drl", "assoc"), max_steps=5, batch_size=3, flip_p=0.0,
                           lr=1e-3, reid_lr=1e-3, warmup_iters=1, seed=1, pair_gap=1)
    batch = collate([FrameDataset([clip], cfg, net, pairs=True)[i] for i in range(3)])
    torch.manual_seed(cfg.seed)
    before_model = P3DTrackModel(net)
    before = _losses(before_model, cfg, batch)
    bank = CropBank([clip], cfg, net)
    crops, labels = bank.batch(bank.draw(np.random.default_rng(0), 3, 2))
    with torch.no_grad():
        triplet_before = float(batch_hard_triplet(before_model.eval().reid(crops), labels, cfg.reid_margin))

    result = train([clip], cfg, tmp_path / "run")
    after = _losses(result.model, cfg, batch)
    with torch.no_grad():
        triplet_after = float(batch_hard_triplet(result.model.eval().reid(crops), labels, cfg.reid_margin))
    for name in ("heatmap", "box", "offset", "depth", "3d", "assoc", "total"):
        assert after[name] < before[name], (name, before[name], after[name])
    assert triplet_after < triplet_before
    records = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in records] == ["reid"] * 5 + ["det"] * 5 + ["3drl"] * 5 + ["assoc"] * 5
    assert {"heatmap", "box", "offset", "depth", "3d", "assoc", "lr", "grad_norm"} <= set(records[-1])
    assert set(result.metrics) == {"reid", "det", "3drl", "assoc"} and result.steps == 20
    assert result.model.config.focal_ratio == pytest.approx(clip.K[0, 0] / clip.image_size[0])  # its camera


def test_objects_without_pseudo_label_get_no_3d_loss(tiny_kitti: tuple[Path, Path]) -> None:
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    cfg = TrainConfig.tiny(flip_p=0.0)
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    batch = collate([FrameDataset([clip], cfg, net, pairs=False)[0]])
    assert batch["mask"].sum() == 3 and batch["c3d_mask"].sum() == 2  # track 2 has no pseudo label
    model = P3DTrackModel(net)
    loss = P3DTrackLoss(model, cfg)(batch, "3drl")["3d"]
    loss.backward()
    grad = model.rep3d.mlp[-1].weight.grad.clone()
    model.zero_grad()
    batch["c3d"][batch["mask"] & ~batch["c3d_mask"]] = 1e4  # a target that must be ignored
    P3DTrackLoss(model, cfg)(batch, "3drl")["3d"].backward()
    torch.testing.assert_close(model.rep3d.mlp[-1].weight.grad, grad)


def test_the_depth_loss_counts_only_in_its_stages(tiny_kitti: tuple[Path, Path]) -> None:
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    every = TrainConfig.tiny(flip_p=0.0)
    later = every.override(["depth_stages=3drl,assoc"])
    assert later.depth_stages == ("3drl", "assoc")
    batch = collate([FrameDataset([clip_from_kitti(root, "0000", net.classes, pseudo)], every, net, pairs=False)[0]])
    model = P3DTrackModel(net).eval()
    with torch.no_grad():
        det, det_later, rep, rep_later = (P3DTrackLoss(model, cfg)(batch, stage) for stage in ("det", "3drl")
                                          for cfg in (every, later))
    assert float(det["depth"]) > 0 and float(det_later["depth"]) == float(det["depth"])  # logged either way
    assert float(det["total"] - det_later["total"]) == pytest.approx(every.w_depth * float(det["depth"]), rel=1e-5)
    assert float(rep_later["total"]) == pytest.approx(float(rep["total"]))
    with pytest.raises(ValueError, match="depth_stages.*reid"):
        every.override(["depth_stages=reid,det"])


def test_checkpoint_round_trip_is_bit_exact(tmp_path: Path) -> None:
    torch.manual_seed(3)
    model = P3DTrackModel(NetConfig.tiny(classes=("Car",)))
    opt = torch.optim.Adam(model.parameters())
    model(torch.randn(1, 3, 32, 64))["hm"].sum().backward()
    opt.step()
    save_checkpoint(tmp_path / "c.pt", model, optimizer=opt, step=5, metrics={"x": 1.0})
    loaded = load_model(tmp_path / "c.pt")
    assert loaded.config == model.config
    for (k, a), (k2, b) in zip(model.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert k == k2 and torch.equal(a, b), k
    save_checkpoint(tmp_path / "d.pt", loaded, optimizer=opt, step=5, metrics={"x": 1.0})
    a = torch.load(tmp_path / "c.pt", weights_only=True)
    b = torch.load(tmp_path / "d.pt", weights_only=True)
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_resume_continues_where_it_stopped(tiny_kitti: tuple[Path, Path], tmp_path: Path) -> None:
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    cfg = TrainConfig.tiny(stages=("det", "3drl"), max_steps=2)
    train([clip], TrainConfig.tiny(stages=("det",), max_steps=2), tmp_path)
    result = train([clip], cfg, tmp_path, resume=True)
    stages = [json.loads(line)["stage"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert stages == ["det", "det", "3drl", "3drl"] and result.steps == 4


class Interrupted(Exception):
    pass


@pytest.mark.parametrize("stop_at", [3, 7], ids=["inside-reid", "inside-det"])
def test_a_run_interrupted_inside_a_stage_resumes_to_the_uninterrupted_weights(
        tiny_kitti: tuple[Path, Path], tmp_path: Path, stop_at: int) -> None:
    """A resumed run must see the batches an uninterrupted one would: same data, same steps, same weights."""
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    per_stage = 4
    cfg = TrainConfig.tiny(stages=("reid", "det"), max_steps=per_stage, checkpoint_every=2)
    whole = train([clip], cfg, tmp_path / "whole").model.state_dict()

    def die(fraction: float, stage: str) -> None:
        # stop_at counts steps of the whole run: the step after a checkpoint (one every 2 steps of each stage)
        if round(fraction * len(cfg.stages) * per_stage) == stop_at:
            raise Interrupted

    with pytest.raises(Interrupted):
        train([clip], cfg, tmp_path / "resumed", progress=die)
    resumed = train([clip], cfg, tmp_path / "resumed", resume=True).model.state_dict()
    assert [k for k in whole if not torch.equal(whole[k], resumed[k])] == []


def test_bad_checkpoints_give_clear_errors(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(FormatError, match="garbage.pt: not a readable PyTorch checkpoint"):
        load_model(garbage)
    with pytest.raises(FormatError, match="does not exist"):
        load_model(tmp_path / "missing.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(FormatError, match="not a P3DTrack checkpoint"):
        load_model(tmp_path / "other.pt")
    model = P3DTrackModel(NetConfig.tiny())
    save_checkpoint(tmp_path / "ok.pt", model)
    payload = torch.load(tmp_path / "ok.pt", weights_only=True)
    payload["version"] = 99
    torch.save(payload, tmp_path / "future.pt")
    with pytest.raises(FormatError, match="version 99"):
        load_model(tmp_path / "future.pt")
    payload["version"] = 2  # the 3DRL before its depth came from the depth head
    torch.save(payload, tmp_path / "old.pt")
    with pytest.raises(FormatError, match="version 2, this code reads 3"):
        load_model(tmp_path / "old.pt")
    payload["version"] = 3
    payload["model"]["heads.hm.4.weight"] = torch.zeros(9, 16, 1, 1)
    del payload["model"]["heads.hm.4.bias"]
    torch.save(payload, tmp_path / "mismatch.pt")
    with pytest.raises(FormatError, match=r"missing heads\.hm\.4\.bias.*heads\.hm\.4\.weight: checkpoint \(9, 16, 1, 1\)"):
        load_model(tmp_path / "mismatch.pt")


def test_centernet_style_backbone_weights_load_where_shapes_match(tmp_path: Path) -> None:
    model = P3DTrackModel(NetConfig.tiny())
    source = P3DTrackModel(NetConfig.tiny()).backbone.state_dict()
    state = {"module." + k.replace("proj_1.0.weight", "proj_1.conv.weight").replace("proj_1.1.", "proj_1.actf.0."): v
             for k, v in source.items()}
    state["module.hm.2.weight"] = torch.zeros(3, 8, 1, 1)  # a CenterNet head: not part of the backbone
    state["module.base.base_layer.0.weight"] = torch.zeros(99, 3, 7, 7)
    torch.save({"epoch": 70, "state_dict": state}, tmp_path / "ctdet_dla34.pth")
    report = load_backbone_weights(model, tmp_path / "ctdet_dla34.pth")
    assert "module.hm.2.weight" in report.unused and len(report.shape_mismatch) == 1
    own = model.backbone.state_dict()
    assert torch.equal(own["dla_up.ida_0.proj_1.0.weight"], source["dla_up.ida_0.proj_1.0.weight"])
    assert torch.equal(own["dla_up.ida_0.proj_1.1.running_var"], source["dla_up.ida_0.proj_1.1.running_var"])
    assert len(report.loaded) == len(source) - 1
    torch.save({"unrelated": torch.zeros(2)}, tmp_path / "other.pth")
    with pytest.raises(FormatError, match="other.pth: no tensor matches the DLA-34 backbone"):
        load_backbone_weights(model, tmp_path / "other.pth")


def test_losses_run_under_mixed_precision_autocast(tiny_kitti: tuple[Path, Path]) -> None:
    """The mixed-precision path (autocast; bfloat16 here, float16 on CUDA): every loss finite, gradients flow."""
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    cfg = TrainConfig.tiny(flip_p=0.0, pair_gap=1)
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    batch = collate([FrameDataset([clip], cfg, net, pairs=True)[i] for i in range(2)])
    model = P3DTrackModel(net)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        parts = P3DTrackLoss(model, cfg)(batch, "assoc")
    assert all(torch.isfinite(v) and v.dtype == torch.float32 for v in parts.values())
    parts["total"].backward()
    assert model.association.alpha.grad is not None and torch.isfinite(model.association.alpha.grad)
    assert model.backbone.base.base_layer[0].weight.grad.abs().sum() > 0


def test_the_gnn_stage_trains_a_network_without_3d_on_the_full_ones_frozen_detector(
        tiny_kitti: tuple[Path, Path], tmp_path: Path) -> None:
    """The "+ GNN" ablation network: the full network's detector and ReID, no 3DRL, its own association head."""
    root, pseudo = tiny_kitti
    net = NetConfig.tiny()
    clip = clip_from_kitti(root, "0000", net.classes, pseudo)
    cfg = TrainConfig.tiny(stages=("reid", "det", "3drl", "assoc"), max_steps=2, seed=1, pair_gap=1, flip_p=0.0)
    full = train([clip], cfg, tmp_path / "full").model
    no3d = NetConfig.tiny(with_3d=False)
    gnn_cfg = TrainConfig.tiny(stages=("gnn",), max_steps=8, lr=1e-2, warmup_iters=1, seed=1, pair_gap=1, flip_p=0.0)
    batch = collate([FrameDataset([clip], gnn_cfg, no3d, pairs=True)[i] for i in range(2)])
    torch.manual_seed(gnn_cfg.seed)  # as `train` seeds before it builds the model: the run's starting point
    start = init_model(no3d, tmp_path / "full" / "model.pt")
    with torch.no_grad():
        before = float(P3DTrackLoss(start, gnn_cfg)(batch, "gnn")["assoc"])

    result = train([clip], gnn_cfg, tmp_path / "no3d", net_config=no3d, init_weights=tmp_path / "full" / "model.pt")
    model = result.model
    assert model.rep3d is None and model.association.gnn is not None
    kept = {k: v for k, v in full.state_dict().items() if not k.startswith(("rep3d.", "association."))}
    own = model.state_dict()
    assert set(kept) == {k for k in own if not k.startswith("association.")}
    assert all(torch.equal(own[k], v) for k, v in kept.items()), "the frozen detector or ReID changed"
    with torch.no_grad():
        after = float(P3DTrackLoss(model, gnn_cfg)(batch, "gnn")["assoc"])
    assert after < before and set(result.metrics) == {"gnn"}
    with pytest.raises(FormatError, match="weights do not fit"):
        train([clip], gnn_cfg, tmp_path / "wider", net_config=NetConfig.tiny(with_3d=False, head_conv=8),
              init_weights=tmp_path / "full" / "model.pt")
