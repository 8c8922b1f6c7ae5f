"""MOTChallenge layout: gt.txt / det.txt / result files and seqinfo.ini.

Rows keep the file's conventions (1-based frames, top-left x y plus width and
height) so a read-write round trip is lossless; converting to 0-based frames and
x1 y1 x2 y2 boxes is the caller's business.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from model.formats.errors import FormatError
from model.formats.kitti import parse_float, parse_int

# MOT16/17 class ids of the `cls` column (gt files only).
MOT_CLASSES = {
    1: "Pedestrian", 2: "Person_on_vehicle", 3: "Car", 4: "Bicycle", 5: "Motorbike",
    6: "Non_motorized_vehicle", 7: "Static_person", 8: "Distractor", 9: "Occluder",
    10: "Occluder_on_the_ground", 11: "Occluder_full", 12: "Reflection",
}
MOT_CLASS_IDS = {name: cid for cid, name in MOT_CLASSES.items()}
ROW_FIELDS = ("frame", "track_id", "x", "y", "w", "h", "conf", "cls", "visibility")
# The 10-column layout is the MOT15 one: the last three columns are world x y z, unused in 2D tracking.
TEN_COLUMN_FIELDS = ROW_FIELDS[:7] + ("world_x", "world_y", "world_z")


def row_fields(count: int) -> tuple[str, ...]:
    """The names of a row's columns, given how many it has."""
    return TEN_COLUMN_FIELDS if count == 10 else ROW_FIELDS


@dataclass
class MotRow:
    """One line of a MOTChallenge file; cls and visibility are -1 where the file has no such column."""

    frame: int  # 1-based, as in the files
    track_id: int  # -1 in detection files
    x: float
    y: float
    w: float
    h: float
    conf: float = 1.0
    cls: int = -1
    visibility: float = -1.0

    @property
    def box(self) -> tuple[float, float, float, float]:
        """x1 y1 x2 y2."""
        return (self.x, self.y, self.x + self.w, self.y + self.h)


def read_gt(path: str | Path, num_frames: int | None = None,
            image_size: tuple[int, int] | None = None) -> list[MotRow]:
    """Parse a gt.txt, det.txt or result file (6 to 10 comma-separated columns).

    `num_frames` and `image_size` (width, height) check the rows against the clip. A box
    may reach past the border (MOTChallenge labels people cut by it) but must overlap the image.
    """
    path = Path(path)
    rows: list[MotRow] = []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        if not raw.strip():
            continue
        tokens = [t.strip() for t in raw.split(",")]
        if not 6 <= len(tokens) <= 10:
            raise FormatError(path, f"expected 6 to 10 comma-separated columns, got {len(tokens)}", lineno)
        values = [parse_float(path, lineno, name, token) for name, token in zip(row_fields(len(tokens)), tokens)]
        frame = parse_int(path, lineno, "frame", tokens[0])
        if frame < 1 or (num_frames is not None and frame > num_frames):
            raise FormatError(path, f"frame {frame} is outside the clip (1..{num_frames or 'N'}; "
                              "MOT frames are 1-based)", lineno, "frame")
        x, y, w, h = values[2:6]
        if w <= 0 or h <= 0:
            raise FormatError(path, f"box width and height must be positive, got {w} x {h}", lineno,
                              "w" if w <= 0 else "h")
        if image_size is not None:
            width, height = image_size
            if x >= width or y >= height or x + w <= 0 or y + h <= 0:
                raise FormatError(path, f"box ({x}, {y}, {w}, {h}) does not overlap the "
                                  f"{width}x{height} image", lineno, "x")
        row = MotRow(frame, parse_int(path, lineno, "track_id", tokens[1]), x, y, w, h)
        if len(tokens) >= 7:
            row.conf = values[6]
        if len(tokens) in (8, 9):
            row.cls = parse_int(path, lineno, "cls", tokens[7])
        if len(tokens) == 9:
            row.visibility = values[8]
            if not (0.0 <= row.visibility <= 1.0 or row.visibility == -1.0):
                raise FormatError(path, f"visibility must lie in 0..1, got {row.visibility}", lineno,
                                  "visibility")
        rows.append(row)
    return rows


def _number(value: float) -> str:
    """Integers without a decimal point (as MOTChallenge writes them), others with 3 decimals."""
    return str(int(value)) if float(value).is_integer() else f"{value:.3f}"


def format_rows(rows: list[MotRow], layout: Literal["gt", "det", "results"] = "gt") -> str:
    """Rows sorted by frame and track: gt has 9 columns, det 7, results 10 (TrackEval's layout)."""
    lines = []
    for r in sorted(rows, key=lambda r: (r.frame, r.track_id)):
        cols = [str(r.frame), str(r.track_id), *(_number(v) for v in (r.x, r.y, r.w, r.h, r.conf))]
        if layout == "gt":
            cols += [str(r.cls), _number(r.visibility)]
        elif layout == "results":
            cols += ["-1", "-1", "-1"]
        lines.append(",".join(cols) + "\n")
    return "".join(lines)


def write_rows(path: str | Path, rows: list[MotRow], layout: Literal["gt", "det", "results"] = "gt") -> None:
    Path(path).write_text(format_rows(rows, layout))


def read_labels(path: str | Path) -> dict[int, str]:
    """CVAT's `labels.txt` beside a gt.txt: one class name a line, and a row's class id is its line number."""
    path = Path(path)
    names = {}
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        if not raw.strip():
            raise FormatError(path, "an empty class name (each line names the class of id = its line number)",
                              lineno, "name")
        names[lineno] = raw.strip()
    if not names:
        raise FormatError(path, "names no class")
    return names


SEQINFO_INT_KEYS = ("frameRate", "seqLength", "imWidth", "imHeight")
SEQINFO_KEYS = ("name", "imDir", *SEQINFO_INT_KEYS, "imExt")


def read_seqinfo(path: str | Path) -> dict[str, str | int]:
    """Parse seqinfo.ini's [Sequence] section; numbers come back as ints."""
    path = Path(path)
    info: dict[str, str | int] = {}
    in_sequence = False
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith((";", "#")):
            continue
        if line.startswith("["):
            if not line.endswith("]"):
                raise FormatError(path, f"malformed section header {line!r}", lineno)
            in_sequence = line[1:-1].strip() == "Sequence"
            continue
        if "=" not in line:
            raise FormatError(path, f"expected key=value, got {line!r}", lineno)
        if not in_sequence:
            continue
        key, value = (part.strip() for part in line.split("=", 1))
        if key in SEQINFO_INT_KEYS:
            number = parse_int(path, lineno, key, value)
            if number <= 0:
                raise FormatError(path, f"must be positive, got {number}", lineno, key)
            info[key] = number
        elif key in SEQINFO_KEYS:
            info[key] = value
    for key in SEQINFO_KEYS:
        if key not in info:
            raise FormatError(path, "missing from the [Sequence] section", None, key)
    return info


def write_seqinfo(path: str | Path, name: str, seq_length: int, width: int, height: int, frame_rate: float,
                  im_dir: str = "img1", im_ext: str = ".jpg") -> None:
    values = {"name": name, "imDir": im_dir, "frameRate": round(frame_rate), "seqLength": seq_length,
              "imWidth": width, "imHeight": height, "imExt": im_ext}
    Path(path).write_text("[Sequence]\n" + "".join(f"{k}={v}\n" for k, v in values.items()) + "\n")


@dataclass
class MotSequence:
    """One MOTChallenge sequence folder (seqinfo.ini, img1/, gt/gt.txt, det/det.txt)."""

    root: Path
    name: str
    image_paths: list[Path]
    frame_rate: int
    image_size: tuple[int, int]  # width, height
    num_frames: int  # seqLength: gt may cover frames whose images are not shipped
    gt: list[MotRow]
    det: list[MotRow]


def load_sequence(seq_dir: str | Path, require_images: bool = True) -> MotSequence:
    """Load a sequence folder, checking gt and det rows against seqinfo.ini."""
    seq_dir = Path(seq_dir)
    info_path = seq_dir / "seqinfo.ini"
    if not info_path.is_file():
        raise FormatError(info_path, "seqinfo.ini is missing (not a MOTChallenge sequence folder)")
    info = read_seqinfo(info_path)
    image_dir = seq_dir / str(info["imDir"])
    image_paths = sorted(image_dir.glob(f"*{info['imExt']}")) if image_dir.is_dir() else []
    if require_images and not image_paths:
        raise FormatError(image_dir, f"no {info['imExt']} images")
    size = (int(info["imWidth"]), int(info["imHeight"]))
    num_frames = int(info["seqLength"])
    rows = {name: read_gt(seq_dir / name / f"{name}.txt", num_frames, size)
            if (seq_dir / name / f"{name}.txt").is_file() else [] for name in ("gt", "det")}
    return MotSequence(seq_dir, str(info["name"]), image_paths, int(info["frameRate"]), size, num_frames,
                       rows["gt"], rows["det"])
