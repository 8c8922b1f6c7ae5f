"""One-file checkpoints (model, optimiser, scheduler, step, configs, format version) and weight loading.

Every failure names the file and what does not match, so a user who points the service at the
wrong file learns why at once instead of training from a half-loaded model.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import torch

from model.formats.errors import FormatError
from model.nets.config import NetConfig
from model.nets.model import P3DTrackModel

FORMAT = "p3dtrack-checkpoint"
FORMAT_VERSION = 3  # 3: the 3DRL's depth is the depth head's (2: from the box height; 1: no intrinsics)
# torch.load on a file that is not a checkpoint raises whatever its unpickler hits first (KeyError for text,
# UnpicklingError, RuntimeError for a broken zip, EOFError, ...): every one means "not a checkpoint".
UNREADABLE = (RuntimeError, EOFError, OSError, ValueError, KeyError, IndexError, TypeError, AttributeError,
              pickle.UnpicklingError, zipfile.BadZipFile)


def save_checkpoint(path: str | Path, model: P3DTrackModel, *, optimizer: torch.optim.Optimizer | None = None,
                    scheduler: object | None = None, step: int = 0, train_config: dict | None = None,
                    metrics: dict | None = None) -> Path:
    """Written to a temporary file and renamed, so an interrupted save never leaves a truncated checkpoint."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT, "version": FORMAT_VERSION, "net_config": model.config.to_dict(),
        "model": model.state_dict(), "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "scheduler": scheduler.state_dict() if scheduler is not None else None,  # type: ignore[attr-defined]
        "step": step, "train_config": train_config or {}, "metrics": metrics or {},
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """The checkpoint's dict, checked for format and version."""
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, "checkpoint file does not exist")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except UNREADABLE as exc:
        raise FormatError(path, f"not a readable PyTorch checkpoint ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise FormatError(path, f"not a P3DTrack checkpoint (no format '{FORMAT}'); "
                          "for CenterNet/FairMOT weights use load_backbone_weights", field="format")
    if payload.get("version") != FORMAT_VERSION:
        raise FormatError(path, f"checkpoint format version {payload.get('version')!r}, this code reads "
                          f"{FORMAT_VERSION}: train it again with this version", field="version")
    for key in ("net_config", "model", "step"):
        if key not in payload:
            raise FormatError(path, "checkpoint lacks this entry", field=key)
    return payload


def _mismatch(model: torch.nn.Module, state: dict[str, torch.Tensor]) -> list[str]:
    own = model.state_dict()
    problems = [f"missing {k}" for k in own if k not in state]
    problems += [f"unexpected {k}" for k in state if k not in own]
    problems += [f"{k}: checkpoint {tuple(v.shape)} vs model {tuple(own[k].shape)}"
                 for k, v in state.items() if k in own and tuple(v.shape) != tuple(own[k].shape)]
    return problems


def load_state(path: str | Path, model: torch.nn.Module, state: dict[str, torch.Tensor]) -> None:
    """Strict load that lists (up to 10 of) the mismatching tensors."""
    problems = _mismatch(model, state)
    if problems:
        shown = "; ".join(problems[:10]) + (f"; ... {len(problems) - 10} more" if len(problems) > 10 else "")
        raise FormatError(path, f"weights do not fit the model: {shown}", field="model")
    model.load_state_dict(state)


def load_model(path: str | Path, device: str | torch.device = "cpu", payload: dict | None = None) -> P3DTrackModel:
    """The model a checkpoint describes, with its weights, in eval mode; `payload`: the file's
    `read_checkpoint` dict, when the caller has read it already."""
    payload = payload if payload is not None else read_checkpoint(path)
    try:
        config = NetConfig.from_dict(payload["net_config"])
    except (KeyError, TypeError) as exc:
        raise FormatError(path, f"unknown network configuration entries: {exc}", field="net_config") from None
    model = P3DTrackModel(config)
    load_state(path, model, payload["model"])
    return model.to(device).eval()


@dataclass
class LoadReport:
    loaded: list[str] = field(default_factory=list)
    shape_mismatch: list[str] = field(default_factory=list)
    unused: list[str] = field(default_factory=list)


def _translate(key: str) -> str:
    """CenterNet/FairMOT key -> this backbone's key ('module.' prefix, DeformConv's conv/actf naming)."""
    key = key.removeprefix("module.")
    for part in ("proj_", "node_"):
        if f".{part}" in key:
            key = key.replace(".conv.weight", ".0.weight").replace(".actf.0.", ".1.")
    return key


def load_backbone_weights(model: P3DTrackModel, source: str | Path | dict[str, torch.Tensor]) -> LoadReport:
    """Copy every tensor of a DLA-34 state dict (P3DTrack, CenterNet or FairMOT style) whose name and shape
    match the backbone; report the rest. A file with no usable tensor at all is an error."""
    path = Path(source) if not isinstance(source, dict) else Path("<state dict>")
    if isinstance(source, dict):
        state = source
    else:
        if not path.is_file():
            raise FormatError(path, "weights file does not exist")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except UNREADABLE as exc:
            raise FormatError(path, f"not a readable PyTorch file ({type(exc).__name__})") from None
    if isinstance(state, dict) and state.get("format") == FORMAT:
        state = {k.removeprefix("backbone."): v for k, v in state["model"].items() if k.startswith("backbone.")}
    elif isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise FormatError(path, "holds no state dict")
    own = model.backbone.state_dict()
    report = LoadReport()
    update = {}
    for key, value in state.items():
        name = _translate(key)
        if name not in own or not isinstance(value, torch.Tensor):
            report.unused.append(key)
        elif tuple(value.shape) != tuple(own[name].shape):
            report.shape_mismatch.append(f"{key}: {tuple(value.shape)} vs {tuple(own[name].shape)}")
        else:
            update[name] = value
            report.loaded.append(name)
    if not update:
        raise FormatError(path, f"no tensor matches the DLA-34 backbone by name and shape "
                          f"({len(report.shape_mismatch)} shape mismatches, {len(report.unused)} unknown names)")
    model.backbone.load_state_dict(update, strict=False)
    return report
