"""Route dependencies: a DB session per request, the calling team, and team-scoped lookups and checks."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated, TypeVar

from fastapi import Depends, HTTPException, Request, Response, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from server.auth import active_key
from server.config import Settings, get_settings
from server.db.models import JOB_FINAL_STATES, ApiKey, Job, Team
from server.db.session import new_session
from server.storage import Storage, get_storage

_bearer = HTTPBearer(auto_error=False, description="An API key from `p3dtrack team create NAME`.")

T = TypeVar("T")


def db_session() -> Iterator[Session]:
    """A session for one request; routes commit what they change, anything else is rolled back."""
    session = new_session()
    try:
        yield session
    finally:
        session.rollback()
        session.close()


def reading_key(session: Annotated[Session, Depends(db_session)],
                credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> ApiKey:
    """The caller's API key row, read-only or not: the team it belongs to, and which key it is."""
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "missing 'Authorization: Bearer <key>' header",
                            headers={"WWW-Authenticate": "Bearer"})
    row = active_key(session, credentials.credentials)
    if row is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "unknown or revoked API key",
                            headers={"WWW-Authenticate": "Bearer"})
    return row


def current_key(request: Request, key: Annotated[ApiKey, Depends(reading_key)]) -> ApiKey:
    """The caller's key, which must be a full one for a request that may change something (any method but
    GET and HEAD); a route that only reads whatever its method (opening a 3D viewer) takes `reading_key`."""
    if key.read_only and request.method not in ("GET", "HEAD"):
        raise HTTPException(status.HTTP_403_FORBIDDEN, f"key {key.prefix} is read-only: it browses the team's "
                            "clips, jobs, models and runs; uploading, submitting, renaming or deleting takes a full key")
    return key


def current_team(key: Annotated[ApiKey, Depends(current_key)]) -> Team:
    return key.team


def reading_team(key: Annotated[ApiKey, Depends(reading_key)]) -> Team:
    return key.team


def owned(session: Session, model: type[T], obj_id: int, team: Team) -> T:
    """The row `obj_id` of `model` if the team owns it; 404 otherwise, so ids of other teams stay invisible."""
    obj = session.get(model, obj_id)
    if obj is None or getattr(obj, "team_id", None) != team.id:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"{model.__name__} {obj_id} not found")
    return obj


# The OpenAPI entry of that refusal, for the routes that delete what a job may use.
IN_USE = {409: {"description": "an unfinished job of the team uses it; the detail names each such job"}}


def refuse_while_used(session: Session, team: Team, what: str, uses: Callable[[dict], bool]) -> None:
    """409 while an unfinished job of the team reads or writes `what` (`uses` gets each job's params and
    id): deleting it under the job would fail the job halfway. The error names the jobs to cancel or wait for."""
    jobs = session.scalars(select(Job).where(Job.team_id == team.id, Job.state.not_in(JOB_FINAL_STATES))
                           .order_by(Job.id))
    busy = [job for job in jobs if uses({**(job.params or {}), "job_id": job.id})]
    if busy:
        names = ", ".join(f"{job.kind} job {job.id} ({job.state})" for job in busy)
        raise HTTPException(status.HTTP_409_CONFLICT, f"{what} is in use by {names}: cancel it or let it finish first")


TOTAL_HEADER = "X-Total-Count"


def page_of(session: Session, query: Select, response: Response, limit: int, offset: int) -> list:
    """A page of a list's rows; the header says how many rows the whole list holds (a pager's "of N")."""
    response.headers[TOTAL_HEADER] = str(session.scalar(select(func.count()).select_from(query.order_by(None).subquery())))
    return list(session.scalars(query.limit(limit).offset(offset)))


SessionDep = Annotated[Session, Depends(db_session)]
TeamDep = Annotated[Team, Depends(current_team)]
ReadTeamDep = Annotated[Team, Depends(reading_team)]  # read-only keys too, whatever the method
KeyDep = Annotated[ApiKey, Depends(current_key)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
StorageDep = Annotated[Storage, Depends(get_storage)]
