"""Trained models as rows and checkpoints: one way in, whether a `train` job made the checkpoint or a user brings one.

The checkpoint is stored under `models/{id}/checkpoint.pt`; a file that `load_model` cannot read is
refused before anything is stored.
"""

from __future__ import annotations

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
        storage.put_file(f"models/{version.id}/log.jsonl", log)
    return version


def import_checkpoint(session: Session, storage: Storage, team_id: int, name: str, checkpoint: Path,
                      metrics: dict[str, Any] | None = None) -> ModelVersion:
    """Register a checkpoint trained elsewhere (e.g. `make checkpoint`), after checking that it loads."""
    summary = checkpoint_summary(checkpoint)
    return register_model(session, storage, team_id, name, checkpoint,
                          {"net": summary["net"], "train": summary["train"], "imported": True},
                          {"steps": summary["steps"], "losses": summary["losses"], **(metrics or {})})
