"""Trained models as rows and checkpoints: one way in, whether a `train` job made the checkpoint or a user brings one.

The checkpoint is stored under `models/{id}/checkpoint.pt`, its training log (when one was kept) under
`models/{id}/log.jsonl`; a file that `load_model` cannot read is refused before anything is stored.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from server.db.models import ModelVersion
from server.storage import Storage


def checkpoint_summary(path: Path) -> dict[str, Any]:
    """The network configuration, steps and metrics a checkpoint records; FormatError when it is not one."""
    from model.nets import load_model, read_checkpoint

    payload = read_checkpoint(path)
    load_model(path, payload=payload)  # the whole check: format, version, configuration and every tensor's shape
    return {"net": payload["net_config"], "train": payload.get("train_config", {}).get("config", {}),
            "steps": payload["step"], "losses": payload.get("metrics", {})}


def register_model(session: Session, storage: Storage, team_id: int, name: str, checkpoint: Path,
                   config: dict[str, Any], metrics: dict[str, Any], job_id: int | None = None,
                   log: Path | None = None) -> ModelVersion:
    """A ModelVersion row with its checkpoint (and training log) in storage; the caller commits."""
    version = ModelVersion(team_id=team_id, name=name, checkpoint_key="", job_id=job_id, config=config,
                           metrics=metrics)
    session.add(version)
    session.flush()
    version.checkpoint_key = f"models/{version.id}/checkpoint.pt"
    storage.put_file(version.checkpoint_key, checkpoint)
    if log is not None and log.is_file():
        storage.put_file(log_key(version.id), log)
    return version


def log_key(model_id: int) -> str:
    return f"models/{model_id}/log.jsonl"


def stored_curves(storage: Storage, key: str, points: int) -> list[dict[str, Any]]:
    """The training curves of the log stored at `key` (model.train.curves), as plain data; none when no log
    is kept there (a checkpoint uploaded alone, a job that has not reached its first checkpoint)."""
    from model.train.curves import read_log, stage_curves

    if not storage.exists(key):
        return []
    return [asdict(c) for c in stage_curves(read_log(storage.get_bytes(key).decode()), points)]


def import_checkpoint(session: Session, storage: Storage, team_id: int, name: str, checkpoint: Path,
                      metrics: dict[str, Any] | None = None, log: Path | None = None) -> ModelVersion:
    """Register a checkpoint trained elsewhere (e.g. `make checkpoint`), after checking that it loads, with
    its training log when there is one."""
    summary = checkpoint_summary(checkpoint)
    return register_model(session, storage, team_id, name, checkpoint,
                          {"net": summary["net"], "train": summary["train"], "imported": True},
                          {"steps": summary["steps"], "losses": summary["losses"], **(metrics or {})}, log=log)
