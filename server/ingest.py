"""Turning uploads into stored clips, in two steps so bad input never leaves half a clip behind:

1. `stage_*`: decode and validate everything on local disk (video frames, zip members, labels,
   calibration), raising `FormatError` that names file, line and field;
2. `store_clip`: only then create the rows and upload the frames, in one transaction; on any
   failure the rows roll back and the clip's storage prefix is deleted.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from sqlalchemy.orm import Session

from model.formats import kitti, mot
from model.formats.errors import FormatError
from server import clips, safezip
from server.config import Settings
from server.db.models import Annotation, Clip, Team
from server.safezip import LimitExceeded
from server.storage import Storage

VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
AnnotationFormat = Literal["kitti", "mot", "json"]


@dataclass
class StagedClip:
    """A clip decoded and validated on local disk; nothing stored yet."""

    name: str
    source_kind: str
    frame_paths: list[Path]
    frame_ext: str
    width: int
    height: int
    fps: float
    projection: np.ndarray | None = None
    poses: np.ndarray | None = None
    annotations: list[Annotation] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


def _natural(path: Path) -> list[object]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _check_size(settings: Settings, file: str, width: int, height: int) -> None:
    if width > settings.max_width or height > settings.max_height:
        raise LimitExceeded(file, f"resolution {width}x{height} exceeds the limit of "
                            f"{settings.max_width}x{settings.max_height}", None, "resolution")


def _check_frames(settings: Settings, file: str, count: int) -> None:
    if count > settings.max_frames:
        raise LimitExceeded(file, f"more than {settings.max_frames} frames (the configured limit)", None, "frames")


def _check_images(settings: Settings, paths: list[Path], names: list[str] | None = None) -> tuple[int, int]:
    """All frames decodable and of one size; returns (width, height). Reads headers only (PIL is lazy)."""
    from PIL import Image, UnidentifiedImageError

    _check_frames(settings, paths[0].parent.name + "/", len(paths))
    size = None
    for path, name in zip(paths, names or [p.name for p in paths]):
        try:
            with Image.open(path) as image:
                image.verify()
                this = image.size
        except (UnidentifiedImageError, OSError, SyntaxError):
            raise FormatError(name, "cannot be decoded as an image", None, "file") from None
        if size is None:
            size = this
            _check_size(settings, name, *size)
        elif this != size:
            raise FormatError(name, f"size {this[0]}x{this[1]} differs from the first frame's {size[0]}x{size[1]}",
                              None, "size")
    assert size is not None
    return size


def stage_video(path: Path, filename: str, workdir: Path, settings: Settings) -> StagedClip:
    """Decode with OpenCV frame by frame into PNG files (lossless, so tracking sees the decoded pixels)."""
    import cv2

    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise FormatError(filename, "not a video OpenCV can decode (wrong container, unknown codec or not a video)",
                          None, "file")
    try:
        fps = capture.get(cv2.CAP_PROP_FPS)
        declared = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        width, height = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        _check_size(settings, filename, width, height)
        frames_dir = workdir / "frames"
        frames_dir.mkdir(parents=True)
        paths: list[Path] = []
        while True:
            ok, image = capture.read()
            if not ok:
                break
            _check_frames(settings, filename, len(paths) + 1)
            paths.append(frames_dir / f"{len(paths):06d}.png")
            cv2.imwrite(str(paths[-1]), image)
    finally:
        capture.release()
    if not paths:
        raise FormatError(filename, "no frame could be decoded (corrupt or empty video)", None, "file")
    if declared > 0 and len(paths) < 0.98 * declared - 1:
        raise FormatError(filename, f"only {len(paths)} of the {declared} frames its header announces could be "
                          "decoded (truncated or corrupt video)", None, "file")
    return StagedClip(Path(filename).stem, "video", paths, "png", width, height, fps if 0 < fps < 1000 else 10.0,
                      meta={"original_name": filename, "declared_frames": declared})


def _unzip(path: Path, filename: str, workdir: Path, settings: Settings) -> Path:
    root = safezip.extract(path, workdir / "unzipped", filename, settings.max_zip_entries,
                           settings.max_unzipped_bytes, settings.max_zip_ratio)
    entries = [p for p in root.iterdir()] if root.is_dir() else []
    return entries[0] if len(entries) == 1 and entries[0].is_dir() else root


def _stage_frames(paths: list[Path], names: list[str], settings: Settings) -> tuple[list[Path], str, int, int]:
    """Validate frames; keep their encoding when they share one, else re-encode all as PNG."""
    width, height = _check_images(settings, paths, names)
    suffixes = {p.suffix.lower().replace(".jpeg", ".jpg") for p in paths}
    if len(suffixes) == 1:
        return paths, suffixes.pop().lstrip("."), width, height
    from PIL import Image

    converted = []
    for path in paths:
        target = path.with_name(path.stem + ".converted.png")
        with Image.open(path) as image:
            image.save(target)
        converted.append(target)
    return converted, "png", width, height


def stage_kitti(root: Path, filename: str, settings: Settings, sequence: str | None) -> StagedClip:
    split = kitti.find_split(root)
    seqs = sorted(p.name for p in (split / "image_02").iterdir() if p.is_dir()) if (split / "image_02").is_dir() else []
    if sequence is None:
        if len(seqs) != 1:
            raise FormatError(filename, f"holds {len(seqs)} sequences ({', '.join(seqs) or 'none'} under image_02/); "
                              "upload one, or name it with the 'sequence' field", None, "sequence")
        sequence = seqs[0]
    elif sequence not in seqs:
        raise FormatError(filename, f"no sequence {sequence!r} under image_02/ (found: {', '.join(seqs)})", None,
                          "sequence")
    seq = kitti.load_sequence(split, sequence)
    names = [f"image_02/{sequence}/{p.name}" for p in seq.image_paths]
    paths, ext, width, height = _stage_frames(seq.image_paths, names, settings)
    return StagedClip(f"{Path(filename).stem}-{sequence}", "kitti", paths, ext, width, height, 10.0,
                      projection=seq.p2, poses=seq.poses, annotations=[clips.annotation_from_kitti(o) for o in seq.labels],
                      meta={"original_name": filename, "sequence": sequence})


def _cvat_labels(gt: Path) -> dict[int, str] | None:
    """The class names of CVAT's labels.txt beside `gt` (its MOT 1.1 export), as the service's class names
    (any case); None without one: the ids are MOT17's."""
    path = gt.parent / "labels.txt"
    if not path.is_file():
        return None
    known = {c.lower(): c for c in clips.KNOWN_CLASSES}
    names = mot.read_labels(path)
    for lineno, name in names.items():
        if name.lower() not in known:
            raise FormatError(path, f"unknown class {name!r} (known: {', '.join(clips.KNOWN_CLASSES)})", lineno, "name")
    return {i: known[name.lower()] for i, name in names.items()}


def _mot_annotations(path: Path, rows: list[mot.MotRow]) -> list[Annotation]:
    """MOT rows to annotations; class ids, MOT17's or the lines of CVAT's labels.txt beside the file, are
    checked here (the reader keeps any integer)."""
    labels = _cvat_labels(path)
    names = mot.MOT_CLASSES if labels is None else labels
    known = f"1..{max(names)}{', the lines of labels.txt' if labels else ''}"
    linenos = [i for i, line in enumerate(path.read_text().splitlines(), start=1) if line.strip()]
    for lineno, row in zip(linenos, rows):
        if row.cls != -1 and row.cls not in names:
            raise FormatError(path, f"unknown class id {row.cls} (known: {known})", lineno, "cls")
    return [clips.annotation_from_mot(r, names) for r in rows]


def _find_gt(root: Path) -> Path | None:
    """A MOT zip's gt.txt: `gt/gt.txt` (MOTChallenge's and CVAT's layout) or a bare `gt.txt`."""
    return next(iter(sorted(root.rglob("gt/gt.txt")) or sorted(root.rglob("gt.txt"))), None)


def stage_mot(root: Path, filename: str, settings: Settings) -> StagedClip:
    """A MOTChallenge sequence (seqinfo.ini, img1/, gt/gt.txt) or CVAT's MOT 1.1 export with its images
    (img1/, gt/gt.txt, gt/labels.txt; no seqinfo.ini, so 10 fps unless the upload says)."""
    info = next(iter(sorted(root.rglob("seqinfo.ini"))), None)
    if info is None:
        gt = _find_gt(root)
        seq_dir = gt.parent.parent if gt.parent.name == "gt" else gt.parent
        images = sorted((p for p in (seq_dir / "img1").glob("*") if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural)
        if not images:
            raise FormatError(filename, f"{(seq_dir / 'img1').relative_to(root).as_posix()}/ holds no images (a MOT "
                              "sequence without seqinfo.ini, as CVAT exports one, keeps its frames there)", None, "img1")
        paths, ext, width, height = _stage_frames(images, [f"img1/{p.name}" for p in images], settings)
        annotations = _mot_annotations(gt, mot.read_gt(gt, len(images), (width, height)))
        return StagedClip(Path(filename).stem, "mot", paths, ext, width, height, 10.0, annotations=annotations,
                          meta={"original_name": filename})
    seq = mot.load_sequence(info.parent)
    if len(seq.image_paths) != seq.num_frames:
        raise FormatError(info, f"seqLength is {seq.num_frames} but the image folder holds "
                          f"{len(seq.image_paths)} images", None, "seqLength")
    names = [f"{p.parent.name}/{p.name}" for p in seq.image_paths]
    paths, ext, width, height = _stage_frames(seq.image_paths, names, settings)
    if (width, height) != seq.image_size:
        raise FormatError(info, f"says {seq.image_size[0]}x{seq.image_size[1]} but the images are "
                          f"{width}x{height}", None, "imWidth")
    annotations = _mot_annotations(info.parent / "gt" / "gt.txt", seq.gt) if seq.gt else []
    return StagedClip(seq.name, "mot", paths, ext, width, height, float(seq.frame_rate), annotations=annotations,
                      meta={"original_name": filename})


def stage_images(root: Path, filename: str, settings: Settings) -> StagedClip:
    images = sorted((p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES), key=_natural)
    if not images:
        raise FormatError(filename, "holds no .png or .jpg images", None, "file")
    names = [p.relative_to(root).as_posix() for p in images]
    paths, ext, width, height = _stage_frames(images, names, settings)
    return StagedClip(Path(filename).stem, "images", paths, ext, width, height, 10.0, meta={"original_name": filename})


def stage_upload(path: Path, filename: str, workdir: Path, settings: Settings, sequence: str | None = None,
                 fps: float | None = None) -> StagedClip:
    """Pick the reader from the name and, for zips, the layout inside (KITTI, MOT or plain images)."""
    suffix = Path(filename).suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        staged = stage_video(path, filename, workdir, settings)
    elif suffix == ".zip":
        root = _unzip(path, filename, workdir, settings)
        if any(root.rglob("seqinfo.ini")) or any(root.rglob("gt/gt.txt")):
            staged = stage_mot(root, filename, settings)
        elif (root / "image_02").is_dir() or (root / "training" / "image_02").is_dir():
            staged = stage_kitti(root, filename, settings, sequence)
        else:
            staged = stage_images(root, filename, settings)
    else:
        raise FormatError(filename, f"unsupported file type {suffix or '(none)'!r}: send a video "
                          f"({', '.join(VIDEO_SUFFIXES)}) or a .zip of images, a KITTI or a MOTChallenge sequence",
                          None, "file")
    if fps is not None:
        staged.fps = fps
    return staged


def store_clip(session: Session, storage: Storage, team: Team, staged: StagedClip, name: str | None = None,
               on_frame: Callable[[int], None] | None = None) -> Clip:
    """Create the clip with its frames, camera, poses and annotations, then commit; all or nothing.
    `on_frame(n)` is told after each stored frame (the CLI's progress bar)."""
    clip = Clip(team_id=team.id, name=name or staged.name, source_kind=staged.source_kind,
                num_frames=len(staged.frame_paths), fps=staged.fps, width=staged.width, height=staged.height,
                status="ingesting", meta={**staged.meta, "frame_ext": staged.frame_ext})
    session.add(clip)
    session.flush()
    try:
        for frame, path in enumerate(staged.frame_paths):
            storage.put_file(clips.frame_key(clip, frame), path)
            if on_frame is not None:
                on_frame(frame + 1)
        guessed = staged.projection is None
        projection = clips.guessed_projection(clip.width, clip.height) if guessed else staged.projection
        camera = clips.set_camera(session, clip, projection, guessed)
        if staged.poses is not None:
            clips.set_poses(session, clip, camera, staged.poses)
        clips.replace_annotations(session, clip, staged.annotations)
        clip.status = "ready"
        session.commit()
    except BaseException:
        session.rollback()
        storage.delete_prefix(clips.clip_prefix(clip.id))
        raise
    return clip


class AnnotationIn(BaseModel):
    """One annotation of the JSON format: 0-based frame, pixel box x1 y1 x2 y2, optional 3D box."""

    model_config = ConfigDict(extra="forbid")
    frame: int
    track_id: int
    cls: str
    x1: float
    y1: float
    x2: float
    y2: float
    truncated: float = 0.0
    occluded: int = 0
    score: float | None = None
    visibility: float | None = None
    dims: tuple[float, float, float] | None = None
    location: tuple[float, float, float] | None = None
    rotation_y: float | None = None
    moving: bool | None = None

    @model_validator(mode="before")
    @classmethod
    def _from_a_runs_export(cls, data: Any) -> Any:
        """A run's JSON export (`box`, the tracker's 3D centres, `interpolated`) reads as annotations, so that
        tracks corrected in another tool come back in the format they left in; the centres are the tracker's
        guesses, not a box's location, and are dropped."""
        if not isinstance(data, dict) or "box" not in data:
            return data
        box = data["box"]
        if not isinstance(box, list) or len(box) != 4:
            raise ValueError("box must be [x1, y1, x2, y2]")
        rest = {k: v for k, v in data.items() if k not in ("box", "center_cam", "center_world", "interpolated")}
        return {**rest, **dict(zip(("x1", "y1", "x2", "y2"), box, strict=True))}


def _check_annotation(file: str, clip: Clip, ann: AnnotationIn, line: int | None, where: str) -> None:
    if ann.cls not in clips.KNOWN_CLASSES:
        raise FormatError(file, f"{where}unknown class {ann.cls!r}", line, "cls")
    if not 0 <= ann.frame < clip.num_frames:
        raise FormatError(file, f"{where}frame {ann.frame} is outside the clip (0..{clip.num_frames - 1})", line,
                          "frame")
    if ann.x2 < ann.x1 or ann.y2 < ann.y1:
        raise FormatError(file, f"{where}box has x2 < x1 or y2 < y1", line, "x2")
    if ann.x1 < -1 or ann.y1 < -1 or ann.x2 > clip.width + 1 or ann.y2 > clip.height + 1:
        raise FormatError(file, f"{where}box ({ann.x1}, {ann.y1}, {ann.x2}, {ann.y2}) lies outside the "
                          f"{clip.width}x{clip.height} image", line, "x1")


def _json_items(text: str, filename: str) -> list[tuple[int | None, object]]:
    """The items of a top-level JSON list with the line each starts on (of {"annotations": [...]}: no lines)."""
    decoder = json.JSONDecoder()
    try:
        whole = decoder.decode(text)
    except json.JSONDecodeError as error:
        raise FormatError(filename, f"invalid JSON: {error.msg}", error.lineno) from None
    if isinstance(whole, dict) and isinstance(whole.get("annotations"), list):
        return [(None, item) for item in whole["annotations"]]
    if not isinstance(whole, list):
        raise FormatError(filename, 'expected a list of annotations (or {"annotations": [...]})', 1, "annotations")
    items: list[tuple[int | None, object]] = []
    pos = text.index("[") + 1
    for _ in whole:
        while text[pos] in " \t\r\n,":
            pos += 1
        item, end = decoder.raw_decode(text, pos)
        items.append((text.count("\n", 0, pos) + 1, item))
        pos = end
    return items


def parse_json_annotations(path: Path, filename: str, clip: Clip) -> list[Annotation]:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise FormatError(filename, "not UTF-8 text", None, "file") from None
    out = []
    for i, (lineno, item) in enumerate(_json_items(text, filename)):
        try:
            ann = AnnotationIn.model_validate(item)
        except ValidationError as error:
            first = error.errors()[0]
            raise FormatError(filename, f"annotation {i}: {first['msg']}", lineno,
                              ".".join(str(p) for p in first["loc"]) or None) from None
        _check_annotation(filename, clip, ann, lineno, f"annotation {i}: ")
        out.append(Annotation(**ann.model_dump(exclude={"dims", "location"}),
                              dims=list(ann.dims) if ann.dims else None,
                              location=list(ann.location) if ann.location else None))
    return out


def parse_annotations(path: Path, filename: str, fmt: AnnotationFormat | None, clip: Clip,
                      settings: Settings) -> list[Annotation]:
    """Annotations for an existing clip, checked against its frame count and image size; `path` is the
    uploaded file saved under its own name, so errors name it. A zip is a MOT one: CVAT's MOT 1.1 export
    (gt/gt.txt, gt/labels.txt, with or without its images) or a MOTChallenge sequence's."""
    size = (clip.width, clip.height)
    if filename.lower().endswith(".zip"):
        gt = _find_gt(_unzip(path, filename, path.parent, settings))
        if gt is None:
            raise FormatError(filename, "holds no gt.txt (a MOT zip: gt/gt.txt, and CVAT's gt/labels.txt)", None, "file")
        return _mot_annotations(gt, mot.read_gt(gt, clip.num_frames, size))
    fmt = fmt or ("json" if filename.lower().endswith(".json") else
                  "mot" if "," in path.read_text(errors="replace").split("\n", 1)[0] else "kitti")
    if fmt == "json":
        return parse_json_annotations(path, filename, clip)
    if fmt == "mot":
        return _mot_annotations(path, mot.read_gt(path, clip.num_frames, size))
    return [clips.annotation_from_kitti(o) for o in kitti.read_labels(path, clip.num_frames, size)]


def check_detections(path: Path, clip: Clip) -> tuple[int, int, list[str]]:
    """A DETS.csv for an existing clip, its frames inside the clip (every error names its line and field):
    (detections, frames with any, its class names)."""
    from model.track.io import read_dets_csv

    dets = read_dets_csv(path, clip.num_frames)
    return sum(len(d.scores) for d in dets.by_frame.values()), len(dets.by_frame), list(dets.class_names.values())


def parse_calibration(calib: Path, motion: Path | None, clip: Clip) -> tuple[np.ndarray, np.ndarray | None]:
    """P2 from a KITTI calib file and poses from a KITTI poses or oxts file (told apart by the column count)."""
    values = kitti.read_calib(calib)
    if motion is None:
        return values["P2"], None
    first = next((line.split() for line in motion.read_text(errors="replace").splitlines() if line.strip()), [])
    if len(first) == 12:
        return values["P2"], kitti.read_poses(motion, clip.num_frames)
    oxts = kitti.read_oxts(motion)
    if len(oxts) != clip.num_frames:
        raise FormatError(motion, f"{len(oxts)} oxts rows for a clip of {clip.num_frames} frames")
    return values["P2"], kitti.oxts_to_poses(oxts, values)
