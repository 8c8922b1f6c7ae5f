"""The calling team, its API keys and its trained models."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, File, Form, HTTPException, Query, UploadFile, status
from fastapi.responses import Response
from sqlalchemy import select

from server.api.deps import (
    IN_USE,
    KeyDep,
    SessionDep,
    SettingsDep,
    StorageDep,
    TeamDep,
    owned,
    refuse_while_used,
)
from server.api.schemas import CurvesOut, KeyIn, KeyInfoOut, KeyOut, ModelVersionOut, RenameIn, TeamOut
from server.auth import issue_key, revoke_key, team_keys
from server.db.models import ApiKey, ModelVersion
from server.jobs import named_ids
from server.model_versions import import_checkpoint, log_key, stored_curves

router = APIRouter(prefix="/v1", tags=["team"])


def _key_info(row: ApiKey, caller: ApiKey) -> KeyInfoOut:
    return KeyInfoOut.model_validate(row).model_copy(update={"current": row.id == caller.id})


@router.get("/team", response_model=TeamOut)
def whoami(caller: KeyDep) -> TeamOut:
    return TeamOut.model_validate(caller.team).model_copy(update={"read_only": caller.read_only})


@router.get("/team/keys", response_model=list[KeyInfoOut])
def list_keys(session: SessionDep, caller: KeyDep) -> list[KeyInfoOut]:
    """The team's keys, newest first, revoked ones too; `current` marks the one this request used."""
    return [_key_info(row, caller) for row in team_keys(session, caller.team)]


@router.post("/team/keys", status_code=status.HTTP_201_CREATED, response_model=KeyOut)
def new_key(session: SessionDep, caller: KeyDep, body: KeyIn | None = None) -> KeyOut:
    """Another key for the team (shown once), e.g. one per machine, labelled to tell them apart."""
    row, key = issue_key(session, caller.team, body.label if body else None, body.read_only if body else False)
    session.commit()
    return KeyOut(**_key_info(row, caller).model_dump(), key=key)


@router.delete("/team/keys/{key_id}", response_model=KeyInfoOut,
                responses={409: {"description": "the team's last active key"}})
def revoke(key_id: int, session: SessionDep, caller: KeyDep) -> KeyInfoOut:
    """Revoke a key at once (its next request is a 401); the team's last active key is refused (409)."""
    row = owned(session, ApiKey, key_id, caller.team)
    try:
        revoke_key(session, row)
    except ValueError as error:
        raise HTTPException(status.HTTP_409_CONFLICT, str(error)) from None
    session.commit()
    session.refresh(row)  # as stored, so that revoking again answers the same time
    return _key_info(row, caller)


@router.get("/models", response_model=list[ModelVersionOut], tags=["models"])
def list_models(session: SessionDep, team: TeamDep) -> list[ModelVersion]:
    return list(session.scalars(select(ModelVersion).where(ModelVersion.team_id == team.id)
                                .order_by(ModelVersion.id.desc())))


@router.post("/models", status_code=status.HTTP_201_CREATED, response_model=ModelVersionOut, tags=["models"])
def upload_model(session: SessionDep, team: TeamDep, storage: StorageDep, settings: SettingsDep,
                 file: Annotated[UploadFile, File(description="a P3DTrack checkpoint (model.pt)")],
                 name: Annotated[str, Form(min_length=1, max_length=200)]) -> ModelVersion:
    """Bring a checkpoint trained elsewhere (e.g. `make checkpoint`); it is loaded once to check it first."""
    from server.api.routes.clips import save_upload

    with tempfile.TemporaryDirectory(prefix="p3d-model-") as tmp:
        version = import_checkpoint(session, storage, team.id, name, save_upload(file, Path(tmp), settings))
    session.commit()
    return version


@router.get("/models/{model_id}", response_model=ModelVersionOut, tags=["models"])
def get_model(model_id: int, session: SessionDep, team: TeamDep) -> ModelVersion:
    return owned(session, ModelVersion, model_id, team)


@router.patch("/models/{model_id}", response_model=ModelVersionOut, tags=["models"])
def rename_model(model_id: int, body: RenameIn, session: SessionDep, team: TeamDep) -> ModelVersion:
    """Rename a model; its runs and the jobs that use it name it by id."""
    model = owned(session, ModelVersion, model_id, team)
    model.name = body.name
    session.commit()
    return model


@router.get("/models/{model_id}/curves", response_model=CurvesOut, tags=["models"])
def model_curves(model_id: int, session: SessionDep, team: TeamDep, storage: StorageDep,
                 points: Annotated[int, Query(ge=2, le=2000)] = 200) -> CurvesOut:
    """The model's training curves, from the log its training kept (none for a checkpoint uploaded alone)."""
    owned(session, ModelVersion, model_id, team)
    return CurvesOut(stages=stored_curves(storage, log_key(model_id), points))


@router.get("/models/{model_id}/checkpoint", tags=["models"], response_class=Response)
def get_checkpoint(model_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    model = owned(session, ModelVersion, model_id, team)
    return Response(storage.get_bytes(model.checkpoint_key), media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="model{model.id}.pt"'})


@router.delete("/models/{model_id}", status_code=status.HTTP_204_NO_CONTENT, tags=["models"], responses=IN_USE)
def delete_model(model_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    """Delete a model and its checkpoint (its runs stay, without a model); refused while a job uses it."""
    model = owned(session, ModelVersion, model_id, team)
    refuse_while_used(session, team, f"model {model_id}",
                      lambda p: model_id in named_ids(p, ModelVersion))
    session.delete(model)
    session.commit()
    storage.delete_prefix(f"models/{model_id}/")
    return Response(status_code=status.HTTP_204_NO_CONTENT)
