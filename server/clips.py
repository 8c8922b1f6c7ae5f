"""A stored clip: its storage keys, its camera, poses and annotations, and its export to KITTI / MOT folders.

Frames live in storage (`clips/{id}/frames/image_02/{frame:06d}.{ext}`); everything else is rows.
Annotations keep 0-based frames and x1 y1 x2 y2 boxes whatever format they came in.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from sqlalchemy import ColumnElement, delete, select
from sqlalchemy.orm import Session

from model.formats import kitti, mot
from server.db.models import Annotation, Camera, CameraPose, Clip
from server.storage import Storage

CAMERA = "image_02"
KITTI_SEQUENCE = "0000"  # a clip written as a KITTI split is that split's only sequence
# Classes of other vocabularies as KITTI names, so every clip can be written as a KITTI sequence.
TO_KITTI = {"Static_person": "Pedestrian", "Person_on_vehicle": "Cyclist", "Bicycle": "Cyclist",
            "Motorbike": "Cyclist", "Non_motorized_vehicle": "Misc"}
TO_MOT = {"Pedestrian": 1, "Person_sitting": 7, "Person": 1, "Cyclist": 2, "Car": 3, "Van": 3, "Truck": 3,
          "Tram": 6, "Misc": 6, "DontCare": 8}
KNOWN_CLASSES = tuple(dict.fromkeys(kitti.KITTI_CLASSES + tuple(mot.MOT_CLASSES.values())))


def clip_prefix(clip_id: int) -> str:
    return f"clips/{clip_id}/"


def detections_key(clip_id: int) -> str:
    """Where a clip's uploaded detections (DETS.csv, `model.track.io.read_dets_csv`) are kept."""
    return f"{clip_prefix(clip_id)}detections.csv"


def name_holds(text: str) -> ColumnElement[bool]:
    """Clips whose name holds `text`, in any case: LIKE's wildcards in it match only themselves."""
    literal = re.sub(r"([%_\\])", r"\\\1", text)
    return Clip.name.ilike(f"%{literal}%", escape="\\")


def frame_ext(clip: Clip) -> str:
    """How the clip's frames are encoded: "png" or "jpg"."""
    return clip.meta.get("frame_ext", "png")


def frame_key(clip: Clip, frame: int) -> str:
    return f"clips/{clip.id}/frames/{CAMERA}/{frame:06d}.{frame_ext(clip)}"


def guessed_projection(width: int, height: int) -> np.ndarray:
    """P2 for footage without calibration: principal point at the centre, a ~60 degree horizontal field
    of view (typical of dashcams and phones); the clip's meta records that it is a guess."""
    focal = 0.87 * width
    return np.array([[focal, 0, width / 2, 0], [0, focal, height / 2, 0], [0, 0, 1, 0]], float)


def _find_camera(session: Session, clip: Clip) -> Camera | None:
    return session.scalar(select(Camera).where(Camera.clip_id == clip.id, Camera.name == CAMERA))


def set_camera(session: Session, clip: Clip, projection: np.ndarray, guessed: bool) -> Camera:
    """Create or replace the clip's image_02 camera from its 3x4 projection matrix."""
    camera = _find_camera(session, clip)
    if camera is None:
        camera = Camera(clip_id=clip.id, name=CAMERA)
        session.add(camera)
    k = projection[:, :3]
    camera.fx, camera.fy, camera.cx, camera.cy = (float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))
    camera.width, camera.height = clip.width, clip.height
    camera.projection = np.asarray(projection, float).tolist()
    clip.meta = {**clip.meta, "intrinsics_guessed": guessed}
    session.flush()
    return camera


def camera_of(session: Session, clip: Clip) -> Camera:
    camera = _find_camera(session, clip)
    if camera is None:
        return set_camera(session, clip, guessed_projection(clip.width, clip.height), guessed=True)
    return camera


def set_poses(session: Session, clip: Clip, camera: Camera, poses: np.ndarray) -> None:
    session.execute(delete(CameraPose).where(CameraPose.camera_id == camera.id))
    session.add_all(CameraPose(clip_id=clip.id, camera_id=camera.id, frame=i, world_from_camera=p.ravel().tolist())
                    for i, p in enumerate(np.asarray(poses, float)))
    session.flush()


def poses_of(session: Session, clip: Clip) -> np.ndarray | None:
    """(N,4,4) world_from_camera when every frame has a pose, else None."""
    rows = session.scalars(select(CameraPose).where(CameraPose.clip_id == clip.id).order_by(CameraPose.frame)).all()
    if not rows or len(rows) != clip.num_frames:
        return None
    return np.array([r.world_from_camera for r in rows], float).reshape(-1, 4, 4)


def annotation_from_kitti(obj: kitti.KittiObject) -> Annotation:
    has_3d = obj.has_3d
    return Annotation(frame=obj.frame, track_id=obj.track_id, cls=obj.type, x1=obj.bbox[0], y1=obj.bbox[1],
                      x2=obj.bbox[2], y2=obj.bbox[3], truncated=obj.truncated, occluded=obj.occluded,
                      score=obj.score, dims=list(obj.dims) if has_3d else None,
                      location=list(obj.location) if has_3d else None,
                      rotation_y=obj.rotation_y if has_3d else None)


def annotation_from_mot(row: mot.MotRow, class_names: dict[int, str] = mot.MOT_CLASSES) -> Annotation:
    """MOT rows are 1-based with x y w h boxes; class ids name MOT17's classes, or those `class_names` gives
    (CVAT's labels.txt); a gt row without a class column is a pedestrian."""
    x1, y1, x2, y2 = row.box
    return Annotation(frame=row.frame - 1, track_id=row.track_id, cls=class_names.get(row.cls, "Pedestrian"),
                      x1=x1, y1=y1, x2=x2, y2=y2, score=row.conf,
                      visibility=row.visibility if row.visibility >= 0 else None)


def replace_annotations(session: Session, clip: Clip, annotations: list[Annotation]) -> int:
    """Swap the clip's annotations in the caller's transaction: a failure later keeps the old ones."""
    camera = camera_of(session, clip)
    session.execute(delete(Annotation).where(Annotation.clip_id == clip.id))
    for ann in annotations:
        ann.clip_id, ann.camera_id = clip.id, camera.id
    session.add_all(annotations)
    session.flush()
    return len(annotations)


def annotations_of(session: Session, clip: Clip) -> list[Annotation]:
    return list(session.scalars(select(Annotation).where(Annotation.clip_id == clip.id)
                                .order_by(Annotation.frame, Annotation.track_id, Annotation.id)))


def to_kitti(ann: Annotation) -> kitti.KittiObject:
    obj = kitti.KittiObject(frame=ann.frame, track_id=ann.track_id, type=TO_KITTI.get(ann.cls, ann.cls),
                            bbox=(ann.x1, ann.y1, ann.x2, ann.y2), truncated=ann.truncated, occluded=ann.occluded)
    if obj.type not in kitti.KITTI_CLASSES:
        obj.type = "DontCare"
    if ann.dims is not None and ann.location is not None:
        obj.dims, obj.location = tuple(ann.dims), tuple(ann.location)  # type: ignore[assignment]
        obj.rotation_y = ann.rotation_y if ann.rotation_y is not None else -10.0
    return obj


def to_mot(ann: Annotation) -> mot.MotRow:
    cls = mot.MOT_CLASS_IDS.get(ann.cls, TO_MOT.get(ann.cls, 1))
    return mot.MotRow(ann.frame + 1, ann.track_id, ann.x1, ann.y1, ann.x2 - ann.x1, ann.y2 - ann.y1,
                      ann.score if ann.score is not None else 1.0, cls,
                      ann.visibility if ann.visibility is not None else 1.0)


def write_frames(storage: Storage, clip: Clip, folder: Path, first_number: int = 0) -> list[Path]:
    """Frames as `folder/NNNNNN.ext`, numbered from `first_number` (KITTI counts from 0, MOT from 1)."""
    folder.mkdir(parents=True, exist_ok=True)
    return [storage.download(frame_key(clip, f), folder / f"{f + first_number:06d}.{frame_ext(clip)}")
            for f in range(clip.num_frames)]


def write_kitti_sequence(session: Session, storage: Storage, clip: Clip, dest: Path) -> Path:
    """Write the clip as sequence 0000 of a KITTI tracking split under `dest/training`; returns that split."""
    split, seq = dest / "training", KITTI_SEQUENCE
    write_frames(storage, clip, split / "image_02" / seq)
    for sub in ("calib", "label_02"):
        (split / sub).mkdir(parents=True, exist_ok=True)
    kitti.write_calib(split / "calib" / f"{seq}.txt", np.array(camera_of(session, clip).projection))
    poses = poses_of(session, clip)
    if poses is not None:
        (split / "poses").mkdir(exist_ok=True)
        kitti.write_poses(split / "poses" / f"{seq}.txt", poses)
    kitti.write_labels(split / "label_02" / f"{seq}.txt", [to_kitti(a) for a in annotations_of(session, clip)])
    return split


def write_mot_sequence(session: Session, storage: Storage, clip: Clip, dest: Path) -> Path:
    """Write the clip as a MOTChallenge sequence folder `dest/<name>` (img1/, gt/gt.txt, seqinfo.ini)."""
    seq_dir = dest / (Path(clip.name).stem or f"clip{clip.id}")
    write_frames(storage, clip, seq_dir / "img1", first_number=1)
    (seq_dir / "gt").mkdir(parents=True, exist_ok=True)
    mot.write_rows(seq_dir / "gt" / "gt.txt", [to_mot(a) for a in annotations_of(session, clip)], "gt")
    mot.write_seqinfo(seq_dir / "seqinfo.ini", seq_dir.name, clip.num_frames, clip.width, clip.height, clip.fps,
                      im_ext="." + frame_ext(clip))
    return seq_dir
