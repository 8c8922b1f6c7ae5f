"""Render a synthetic drive and write it in the layouts real data comes in.

    training/image_02/SEQ/NNNNNN.png      front camera frames
    training/label_02/SEQ.txt             KITTI tracking labels of the front camera
    training/calib/SEQ.txt                KITTI calib, P2 = K [I | 0]
    training/poses/SEQ.txt                world_from_camera per frame (3x4, KITTI odometry style)
    training/instance_02/SEQ/NNNNNN.png   uint16 id buffer: track id + 1 where the actor is visible
    training/objects/SEQ.json             track id -> class, moving, look group, dims, world centre (static)
    training/rig/SEQ.json                 cameras, their folders and front_from_camera extrinsics
    image_03 / label_03 / calib_03 / poses_03 / instance_03   front-left camera (optional),
    image_04 / ... _04                                        front-right camera (optional)
    image_03 / ... _03, P3 in calib/SEQ.txt                   or the stereo right camera (optional)
    mot/train/SYN-SEQ/{img1, gt/gt.txt, seqinfo.ini}          MOTChallenge copy of the front camera
    video/SEQ.mp4                                             the front camera as a video

The world frame is the front camera's frame at frame 0, so poses[0] is the identity.
"""

from __future__ import annotations

import json
import math
import multiprocessing
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from model.formats import kitti, mot
from model.synth.config import CAMERAS, SynthConfig
from model.synth.layout import CameraPaths
from model.synth.render import Rendered, photometric, render, sky
from model.synth.scene import Actor, Scene, build_scene

STEREO = "stereo_right"  # the camera whose projection the front calib's P3 line gives

# Visible fraction >= 0.95: fully visible (KITTI occluded 0), >= 0.5: partly (1), less: largely occluded (2).
OCCLUSION_LEVELS = (0.95, 0.5)


def occlusion_level(visible_fraction: float) -> int:
    return sum(visible_fraction < level for level in OCCLUSION_LEVELS)


def wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def label_objects(rendered: Rendered, actors: list[Actor], frame: int, cam_from_road: np.ndarray,
                  config: SynthConfig) -> list[tuple[kitti.KittiObject, float]]:
    """KITTI rows (with visible fraction) for the actors visible enough in one rendered view."""
    counts = np.bincount(rendered.ids.ravel(), minlength=len(actors) + 1)
    out = []
    for track_id in sorted(rendered.amodal):
        visible = int(counts[track_id + 1])
        actor = actors[track_id]
        half_up = np.array([0.0, actor.dims[0] / 2, 0.0])
        centre = cam_from_road[:3, :3] @ (actor.centers[frame] - half_up) + cam_from_road[:3, 3]
        if visible < config.min_visible_pixels or not 0.0 < centre[2] <= config.max_depth:
            continue
        # KITTI boxes turn about the camera's y axis only; with the camera slightly tilted, the label keeps
        # the centre exact (what 3D scoring uses) and puts the "bottom centre" h/2 below it along camera y.
        bottom = centre + half_up
        x0, y0, x1, y1 = rendered.rects[track_id]
        own = rendered.ids[y0:y1 + 1, x0:x1 + 1] == track_id + 1
        rows, cols = np.flatnonzero(own.any(1)), np.flatnonzero(own.any(0))
        box = (max(x0 + cols[0] - 0.5, 0.0), max(y0 + rows[0] - 0.5, 0.0),
               min(x0 + cols[-1] + 0.5, config.width - 1.0), min(y0 + rows[-1] + 0.5, config.height - 1.0))
        heading = cam_from_road[:3, :3] @ np.array([math.cos(actor.heading), 0.0, -math.sin(actor.heading)])
        rotation = math.atan2(-heading[2], heading[0])
        fraction = visible / rendered.amodal[track_id]
        obj = kitti.KittiObject(
            frame=frame, track_id=track_id, type=actor.cls, bbox=box, truncated=rendered.truncation[track_id],
            occluded=occlusion_level(fraction), alpha=wrap_angle(rotation - math.atan2(bottom[0], bottom[2])),
            dims=actor.dims, location=tuple(float(v) for v in bottom), rotation_y=rotation)
        out.append((obj, fraction))
    return out


def mot_row(obj: kitti.KittiObject, visibility: float) -> mot.MotRow:
    x1, y1, x2, y2 = obj.bbox
    cls = mot.MOT_CLASS_IDS["Pedestrian" if obj.type == "Pedestrian" else "Car"]
    return mot.MotRow(obj.frame + 1, obj.track_id + 1, round(x1, 2), round(y1, 2), round(x2 - x1, 2),
                      round(y2 - y1, 2), 1.0, cls, round(visibility, 4))


def stereo_calib(K: np.ndarray) -> dict[str, np.ndarray]:
    """P3 of the front camera's calib when the stereo camera is rendered: K [I | t] with t the
    front camera's origin seen from the stereo one, as in KITTI (where P3 has t_x = -0.54 m)."""
    offset = np.asarray(CAMERAS[STEREO][2], np.float64)
    return {"P3": K @ np.c_[np.eye(3), -offset]}


def write_json(path: Path, data: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def objects_table(scene: Scene) -> dict[str, dict[str, object]]:
    """track id -> what the labels cannot say: moving or not, look group, world centre of static ones."""
    table = {}
    for actor in scene.actors:
        entry: dict[str, object] = {"class": actor.cls, "moving": actor.moving,
                                    "look_group": actor.look_group, "dims": [round(v, 6) for v in actor.dims]}
        if not actor.moving:
            centre = actor.centers[0] - np.array([0.0, actor.dims[0] / 2, 0.0])
            world = scene.world_from_road[:3, :3] @ centre + scene.world_from_road[:3, 3]
            entry["world_center"] = [round(float(v), 6) for v in world]
        table[str(actor.track_id)] = entry
    return table


@dataclass
class Job:
    """Everything one frame's rendering needs; shared with forked workers, never pickled."""

    config: SynthConfig
    scene: Scene
    background: np.ndarray
    paths: dict[str, CameraPaths]
    mot_dir: Path


@dataclass
class FrameOutput:
    labels: dict[str, list[tuple[kitti.KittiObject, float]]]  # camera -> rows with visible fraction
    video_frame: np.ndarray | None  # BGR front image, when a video is written


def render_frame(job: Job, frame: int) -> FrameOutput:
    """Render and write one frame of every camera; the labels go back to the caller."""
    config, scene = job.config, job.scene
    faces = scene.faces_at(frame)
    gain = 1.0 + config.lighting * math.sin(2 * math.pi * frame / config.fps / max(config.duration, 4.0))
    labels, video_frame = {}, None
    for index, cam in enumerate(config.cameras):
        cam_from_road = np.linalg.inv(scene.rig[cam][frame])
        rendered = render(faces, cam_from_road, scene.K, config.width, config.height, job.background)
        image = photometric(rendered.image, config.blur, config.noise, gain,
                            np.random.default_rng([config.seed, frame, index]))
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        ok, png = cv2.imencode(".png", bgr)
        if not ok:
            raise RuntimeError(f"PNG encoding failed for frame {frame}")
        (job.paths[cam].image / f"{frame:06d}.png").write_bytes(png.tobytes())
        if config.write_instances:
            cv2.imwrite(str(job.paths[cam].instance / f"{frame:06d}.png"), rendered.ids)
        labels[cam] = label_objects(rendered, scene.actors, frame, cam_from_road, config)
        if cam == "front":
            if config.write_mot:
                (job.mot_dir / "img1" / f"{frame + 1:06d}.png").write_bytes(png.tobytes())
            video_frame = bgr if config.write_video else None
    return FrameOutput(labels, video_frame)


_FORKED_JOB: Job | None = None  # set before forking workers, so they inherit the scene instead of pickling it


def _render_forked(frame: int) -> FrameOutput:
    assert _FORKED_JOB is not None
    return render_frame(_FORKED_JOB, frame)


def render_all(job: Job, workers: int) -> Iterator[FrameOutput]:
    """Frame outputs in frame order, rendered in this process or in `workers` forked ones."""
    global _FORKED_JOB
    if workers <= 1:
        yield from (render_frame(job, frame) for frame in range(job.config.frames))
        return
    _FORKED_JOB = job
    try:
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(_render_forked, range(job.config.frames))
    finally:
        _FORKED_JOB = None


def generate(config: SynthConfig, out: str | Path, workers: int = 1,
             progress: Callable[[float], None] | None = None) -> Path:
    """Render the clip described by `config` into `out`; returns the KITTI split root (`out/training`).

    `workers` > 1 renders frames in parallel processes; the bytes written do not depend on it.
    `progress` gets the fraction of frames done after each frame (for job progress or a bar).
    """
    out = Path(out)
    split = out / "training"
    scene = build_scene(config)
    paths = {cam: CameraPaths.of(split, config.seq, cam) for cam in config.cameras}
    mot_dir = out / "mot" / "train" / f"SYN-{config.seq}"
    frame_dirs = [p.image for p in paths.values()]
    frame_dirs += [p.instance for p in paths.values()] if config.write_instances else []
    frame_dirs += [mot_dir / "img1"] if config.write_mot else []
    for directory in frame_dirs:  # a longer earlier render of this sequence must not leave frames behind
        for stale in directory.glob("*.png"):
            stale.unlink()
    file_dirs = [f.parent for p in paths.values() for f in (p.label, p.calib, p.poses)]
    for directory in frame_dirs + file_dirs + ([mot_dir / "gt"] if config.write_mot else []):
        directory.mkdir(parents=True, exist_ok=True)
    job = Job(config, scene, sky(config.width, config.height), paths, mot_dir)
    video = None
    if config.write_video:
        (out / "video").mkdir(parents=True, exist_ok=True)
        video = cv2.VideoWriter(str(out / "video" / f"{config.seq}.mp4"), cv2.VideoWriter.fourcc(*"mp4v"),
                                config.fps, (config.width, config.height))
    labels: dict[str, list[kitti.KittiObject]] = {cam: [] for cam in config.cameras}
    mot_rows: list[mot.MotRow] = []
    for done, output in enumerate(render_all(job, workers), start=1):
        if progress is not None:
            progress(done / config.frames)
        for cam, rows in output.labels.items():
            labels[cam].extend(obj for obj, _ in rows)
        if config.write_mot:
            mot_rows.extend(mot_row(obj, fraction) for obj, fraction in output.labels["front"])
        if video is not None:
            video.write(output.video_frame)
    if video is not None:
        video.release()

    p2 = scene.K @ np.eye(3, 4)
    rig = {}
    for cam in config.cameras:
        kitti.write_labels(paths[cam].label, labels[cam])
        kitti.write_calib(paths[cam].calib, p2, stereo_calib(scene.K) if cam == "front" and STEREO in config.cameras
                          else None)
        kitti.write_poses(paths[cam].poses, scene.world_from_road @ scene.rig[cam])
        front_from_cam = np.linalg.inv(scene.rig["front"][0]) @ scene.rig[cam][0]
        rig[cam] = {"folder": paths[cam].image.parent.name,
                    "front_from_camera": np.round(front_from_cam, 9).tolist()}
    write_json(split / "objects" / f"{config.seq}.json", objects_table(scene))
    write_json(split / "rig" / f"{config.seq}.json", {"cameras": rig, "config": asdict(config)})
    if config.write_mot:
        mot.write_rows(job.mot_dir / "gt" / "gt.txt", mot_rows)
        mot.write_seqinfo(mot_dir / "seqinfo.ini", mot_dir.name, config.frames, config.width, config.height,
                          config.fps, im_ext=".png")
    return split
