"""Clips: upload (video, image zip, KITTI or MOT sequence zip), annotations and calibration, export."""

from __future__ import annotations

import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from fastapi import APIRouter, BackgroundTasks, File, Form, HTTPException, Query, UploadFile, status
from fastapi.responses import FileResponse, PlainTextResponse, Response
from sqlalchemy import func, select

from model.formats import kitti, mot
from server import clips, ingest
from server.api.deps import (
    IN_USE,
    SessionDep,
    SettingsDep,
    StorageDep,
    TeamDep,
    owned,
    page_of,
    refuse_while_used,
)
from server.api.schemas import ClipOut, DetectionsOut, RenameIn, ReplacedOut
from server.config import Settings
from server.db.models import Annotation, CameraPose, Clip, TrackRun
from server.jobs import named_ids
from server.safezip import LimitExceeded

router = APIRouter(prefix="/v1/clips", tags=["clips"])
CHUNK = 1 << 20


def save_upload(upload: UploadFile, folder: Path, settings: Settings) -> Path:
    """Copy the upload to `folder` under its own base name, chunk by chunk, enforcing the size limit."""
    name = Path(upload.filename or "upload").name or "upload"
    target = folder / name
    size = 0
    with open(target, "wb") as out:
        while chunk := upload.file.read(CHUNK):
            size += len(chunk)
            if size > settings.max_upload_bytes:
                raise LimitExceeded(name, f"larger than the upload limit of {settings.max_upload_bytes} bytes",
                                    None, "file")
            out.write(chunk)
    return target


def clip_out(session: SessionDep, clip: Clip) -> ClipOut:
    out = ClipOut.model_validate(clip)
    out.num_annotations = session.scalar(select(func.count()).where(Annotation.clip_id == clip.id)) or 0
    out.has_poses = bool(session.scalar(select(func.count()).where(CameraPose.clip_id == clip.id)))
    return out


@router.post("", status_code=status.HTTP_201_CREATED, response_model=ClipOut)
def upload_clip(session: SessionDep, team: TeamDep, storage: StorageDep, settings: SettingsDep,
                file: Annotated[UploadFile, File(description="video (mp4/avi/mkv/mov) or zip (images, KITTI, MOT)")],
                name: Annotated[str | None, Form()] = None,
                sequence: Annotated[str | None, Form(description="KITTI sequence in the zip, e.g. 0003")] = None,
                fps: Annotated[float | None, Form(gt=0)] = None) -> ClipOut:
    with tempfile.TemporaryDirectory(prefix="p3d-ingest-") as tmp:
        path = save_upload(file, Path(tmp), settings)
        staged = ingest.stage_upload(path, path.name, Path(tmp), settings, sequence, fps)
        clip = ingest.store_clip(session, storage, team, staged, name)
    return clip_out(session, clip)


@router.get("", response_model=list[ClipOut])
def list_clips(session: SessionDep, team: TeamDep, response: Response,
               q: Annotated[str | None, Query(max_length=200,
                                              description="only clips whose name holds this, in any case")] = None,
               clip_id: Annotated[list[int] | None, Query(max_length=1000, description="only these clips (repeated)")] = None,
               limit: Annotated[int, Query(ge=1, le=1000)] = 100,
               offset: Annotated[int, Query(ge=0)] = 0) -> list[ClipOut]:
    """The team's clips, newest first; `X-Total-Count` says how many the filters leave."""
    query = select(Clip).where(Clip.team_id == team.id)
    if clip_id:
        query = query.where(Clip.id.in_(clip_id))
    if q:
        query = query.where(clips.name_holds(q))
    return [clip_out(session, c) for c in page_of(session, query.order_by(Clip.id.desc()), response, limit, offset)]


@router.get("/{clip_id}", response_model=ClipOut)
def get_clip(clip_id: int, session: SessionDep, team: TeamDep) -> ClipOut:
    return clip_out(session, owned(session, Clip, clip_id, team))


@router.patch("/{clip_id}", response_model=ClipOut)
def rename_clip(clip_id: int, body: RenameIn, session: SessionDep, team: TeamDep) -> ClipOut:
    """Rename a clip; its jobs, runs and labels name it by id, so they follow it."""
    clip = owned(session, Clip, clip_id, team)
    clip.name = body.name
    session.commit()
    return clip_out(session, clip)


@router.delete("/{clip_id}", status_code=status.HTTP_204_NO_CONTENT, responses=IN_USE)
def delete_clip(clip_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    """Delete a clip, its frames, annotations and pseudo labels (its runs stay, without a clip); refused while
    a job reads it."""
    clip = owned(session, Clip, clip_id, team)
    runs = set(session.scalars(select(TrackRun.id).where(TrackRun.clip_id == clip_id)))  # an evaluate job reads it through them
    refuse_while_used(session, team, f"clip {clip_id}", lambda p: clip_id in named_ids(p, Clip)
                      or not runs.isdisjoint(named_ids(p, TrackRun)))
    session.delete(clip)
    session.commit()
    storage.delete_prefix(clips.clip_prefix(clip_id))
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{clip_id}/frames/{frame}", response_class=Response,
            responses={200: {"content": {"image/png": {}, "image/jpeg": {}}}})
def get_frame(clip_id: int, frame: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    clip = owned(session, Clip, clip_id, team)
    if not 0 <= frame < clip.num_frames:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"frame {frame} is outside the clip (0..{clip.num_frames - 1})")
    media_type = "image/png" if clips.frame_ext(clip) == "png" else "image/jpeg"
    return Response(storage.get_bytes(clips.frame_key(clip, frame)), media_type=media_type)


@router.put("/{clip_id}/annotations", response_model=ReplacedOut)
def put_annotations(clip_id: int, session: SessionDep, team: TeamDep, settings: SettingsDep,
                    file: Annotated[UploadFile, File(description="KITTI label_02, MOT gt.txt, JSON, or a zip of CVAT's MOT 1.1 export")],
                    format: Annotated[ingest.AnnotationFormat | None, Form()] = None) -> ReplacedOut:
    """Replace the clip's annotations; a file with any error changes nothing."""
    clip = owned(session, Clip, clip_id, team)
    with tempfile.TemporaryDirectory(prefix="p3d-ann-") as tmp:
        path = save_upload(file, Path(tmp), settings)
        annotations = ingest.parse_annotations(path, path.name, format, clip, settings)
    count = clips.replace_annotations(session, clip, annotations)
    session.commit()
    return ReplacedOut(clip_id=clip.id, count=count)


@router.get("/{clip_id}/annotations")
def get_annotations(clip_id: int, session: SessionDep, team: TeamDep,
                    format: Literal["json", "kitti", "mot", "cvat"] = "json") -> Response:
    """The clip's labels as JSON, KITTI label_02, MOT gt.txt, or `cvat`: CVAT's MOT 1.1 annotations zip, to
    correct them in CVAT and upload its export back (PUT)."""
    clip = owned(session, Clip, clip_id, team)
    rows = clips.annotations_of(session, clip)
    if format == "cvat":
        from model.track.io import cvat_mot_zip

        return Response(cvat_mot_zip((a.frame, a.track_id, (a.x1, a.y1, a.x2, a.y2), a.cls) for a in rows),
                        media_type="application/zip",
                        headers={"Content-Disposition": f'attachment; filename="clip-{clip_id}-cvat.zip"'})
    if format == "kitti":
        return PlainTextResponse("".join(kitti.format_label(clips.to_kitti(a)) + "\n" for a in rows))
    if format == "mot":
        return PlainTextResponse(mot.format_rows([clips.to_mot(a) for a in rows], "gt"))
    keys = ("frame", "track_id", "cls", "x1", "y1", "x2", "y2", "truncated", "occluded", "score", "visibility",
            "dims", "location", "rotation_y", "moving")
    return Response(json.dumps([{k: getattr(a, k) for k in keys} for a in rows]), media_type="application/json")


@router.put("/{clip_id}/detections", response_model=DetectionsOut)
def put_detections(clip_id: int, session: SessionDep, team: TeamDep, settings: SettingsDep, storage: StorageDep,
                   file: Annotated[UploadFile, File(description="DETS.csv: frame,x1,y1,x2,y2,score[,class][,X,Y,Z][,e0..eN]")],
                   ) -> DetectionsOut:
    """Replace the clip's own detections (any detector's), which a track job without a model tracks; a file
    with any error changes nothing. The clip's `meta.detections` says how many it holds."""
    clip = owned(session, Clip, clip_id, team)
    with tempfile.TemporaryDirectory(prefix="p3d-dets-") as tmp:
        path = save_upload(file, Path(tmp), settings)
        count, frames, classes = ingest.check_detections(path, clip)
        storage.put_file(clips.detections_key(clip_id), path)
    clip.meta = {**clip.meta, "detections": {"count": count, "frames": frames, "file": path.name, "classes": classes}}
    session.commit()
    return DetectionsOut(clip_id=clip_id, count=count, frames=frames, classes=classes)


@router.get("/{clip_id}/detections", response_class=PlainTextResponse)
def get_detections(clip_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> PlainTextResponse:
    owned(session, Clip, clip_id, team)
    if not storage.exists(clips.detections_key(clip_id)):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"clip {clip_id} has no detections: PUT a DETS.csv first")
    return PlainTextResponse(storage.get_bytes(clips.detections_key(clip_id)).decode())


@router.delete("/{clip_id}/detections", status_code=status.HTTP_204_NO_CONTENT)
def delete_detections(clip_id: int, session: SessionDep, team: TeamDep, storage: StorageDep) -> Response:
    clip = owned(session, Clip, clip_id, team)
    storage.delete_prefix(clips.detections_key(clip_id))
    clip.meta = {k: v for k, v in clip.meta.items() if k != "detections"}
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.put("/{clip_id}/calibration", response_model=ReplacedOut)
def put_calibration(clip_id: int, session: SessionDep, team: TeamDep, settings: SettingsDep,
                    calib: Annotated[UploadFile, File(description="KITTI calib file (P2 required)")],
                    motion: Annotated[UploadFile | None, File(description="KITTI oxts or poses file")] = None
                    ) -> ReplacedOut:
    """Replace the camera (and, with `motion`, the poses); count is the number of poses stored."""
    clip = owned(session, Clip, clip_id, team)
    with tempfile.TemporaryDirectory(prefix="p3d-calib-") as tmp:
        calib_dir, motion_dir = Path(tmp) / "calib", Path(tmp) / "motion"
        calib_dir.mkdir(), motion_dir.mkdir()
        calib_path = save_upload(calib, calib_dir, settings)
        motion_path = save_upload(motion, motion_dir, settings) if motion is not None else None
        projection, poses = ingest.parse_calibration(calib_path, motion_path, clip)
    camera = clips.set_camera(session, clip, projection, guessed=False)
    if poses is not None:
        clips.set_poses(session, clip, camera, poses)
    session.commit()
    return ReplacedOut(clip_id=clip.id, count=0 if poses is None else len(poses))


@router.get("/{clip_id}/calibration", response_class=PlainTextResponse)
def get_calibration(clip_id: int, session: SessionDep, team: TeamDep) -> PlainTextResponse:
    clip = owned(session, Clip, clip_id, team)
    with tempfile.TemporaryDirectory() as tmp:
        kitti.write_calib(Path(tmp) / "calib.txt", np.array(clips.camera_of(session, clip).projection))
        return PlainTextResponse((Path(tmp) / "calib.txt").read_text())


@router.get("/{clip_id}/poses", response_class=PlainTextResponse)
def get_poses(clip_id: int, session: SessionDep, team: TeamDep) -> PlainTextResponse:
    poses = clips.poses_of(session, owned(session, Clip, clip_id, team))
    if poses is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"clip {clip_id} has no camera poses")
    return PlainTextResponse("".join(" ".join(f"{v:.9e}" for v in p[:3].ravel()) + "\n" for p in poses))


@router.get("/{clip_id}/export", response_class=FileResponse)
def export_clip(clip_id: int, session: SessionDep, team: TeamDep, storage: StorageDep, background: BackgroundTasks,
                format: Literal["kitti", "mot"] = "kitti") -> FileResponse:
    """The whole clip as a zip in the layout it would be uploaded in (uploading it back gives the same clip)."""
    clip = owned(session, Clip, clip_id, team)
    tmp = Path(tempfile.mkdtemp(prefix="p3d-export-"))
    background.add_task(shutil.rmtree, tmp, True)
    if format == "kitti":
        clips.write_kitti_sequence(session, storage, clip, tmp / "tree")
        root = tmp / "tree"
    else:
        root = clips.write_mot_sequence(session, storage, clip, tmp / "tree").parent
    archive = tmp / f"clip{clip.id}-{format}.zip"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_STORED) as out:
        for path in sorted(p for p in root.rglob("*") if p.is_file()):
            out.write(path, path.relative_to(root).as_posix())
    return FileResponse(archive, media_type="application/zip", filename=archive.name)
