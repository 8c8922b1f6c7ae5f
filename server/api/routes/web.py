"""The browser side: the pages under `web/static/` and the 3D viewer's endpoints (scene exports and
live viser servers for a team's runs and clips)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from fastapi import APIRouter, HTTPException, Request, status
from fastapi.responses import FileResponse, RedirectResponse, Response
from pydantic import BaseModel

import web
from model.viz.data import SceneData
from server.api.deps import ReadTeamDep, SessionDep, StorageDep, TeamDep, owned
from server.db.models import Clip, TrackRun
from server.viewer import clip_scene, get_viewer_pool, run_scene

STATIC = Path(web.__file__).resolve().parent / "static"

router = APIRouter()


@router.get("/", include_in_schema=False)
def index() -> RedirectResponse:
    return RedirectResponse("/web/clips.html")


@router.get("/web/", include_in_schema=False)
def web_index() -> RedirectResponse:
    return RedirectResponse("/web/clips.html")


@router.get("/favicon.ico", include_in_schema=False)
def favicon() -> FileResponse:
    """What every browser asks for first: the pages' icon, rather than a 404 in each page's console."""
    return FileResponse(STATIC / "favicon.svg", media_type="image/svg+xml")


@router.get("/web/{path:path}", include_in_schema=False)
def page(path: str) -> FileResponse:
    """A page or asset; anything resolving outside `web/static/` is a 404, not a file read."""
    target = (STATIC / path).resolve()
    if not target.is_relative_to(STATIC) or not target.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no page {path!r}")
    return FileResponse(target, headers={"Cache-Control": "no-cache"})


class LiveViewerOut(BaseModel):
    url: str
    port: int


def _scene(session: SessionDep, storage: StorageDep, team: TeamDep, kind: Literal["runs", "clips"],
           obj_id: int) -> SceneData:
    if kind == "runs":
        return run_scene(session, storage, owned(session, TrackRun, obj_id, team))
    return clip_scene(session, storage, owned(session, Clip, obj_id, team))


@router.get("/v1/viewer/{kind}/{obj_id}/scene.{fmt}", tags=["viewer"],
            responses={200: {"content": {"application/octet-stream": {}, "text/html": {}}}})
def export_scene(kind: Literal["runs", "clips"], obj_id: int, fmt: Literal["viser", "html"],
                 session: SessionDep, storage: StorageDep, team: TeamDep) -> Response:
    """The scene as a `.viser` recording or a self-contained HTML page that opens without the server."""
    from model.viz.export import record, recording_html

    recording = record(_scene(session, storage, team, kind, obj_id))
    name = f"{kind[:-1]}-{obj_id}.{fmt}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    if fmt == "viser":
        return Response(recording, media_type="application/octet-stream", headers=headers)
    return Response(recording_html(recording), media_type="text/html", headers=headers)


@router.post("/v1/viewer/{kind}/{obj_id}/live", tags=["viewer"])
def open_live_viewer(kind: Literal["runs", "clips"], obj_id: int, request: Request, session: SessionDep,
                     storage: StorageDep, team: ReadTeamDep) -> LiveViewerOut:
    """Start (or reuse) an interactive viser server for the scene: timeline, toggles, click for details.
    A read-only key may: it changes nothing the team has."""
    pool = get_viewer_pool()
    viewer = pool.open(f"{team.id}:{kind}:{obj_id}", _scene(session, storage, team, kind, obj_id))
    host = request.url.hostname if pool.host in ("0.0.0.0", "") else pool.host
    return LiveViewerOut(url=f"http://{host}:{viewer.port}/", port=viewer.port)
