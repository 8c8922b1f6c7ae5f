"""`p3dtrack track-dets` (any detector's output, no database) and `p3dtrack track CLIP --model VERSION`."""

from __future__ import annotations

import dataclasses
import json
from enum import Enum
from pathlib import Path

import typer

FILL_GAPS = typer.Option(0, "--fill-gaps", min=0, help="fill holes of up to N frames inside a track by "
                         "interpolation (0: off; the JSON format marks filled boxes)")
BACKFILL = typer.Option(False, "--backfill", help="also report each track's detections from before it was confirmed")
CONFIG = typer.Option("default", "--config", help="preset (default, kitti, kitti-mono) or a JSON file of settings")
ABLATION = typer.Option(None, "--ablation", help="one of the paper's ablation rows")
SETTINGS = typer.Option([], "--set", help="override one setting, e.g. --set alpha=0.3")


class OutFormat(str, Enum):
    kitti = "kitti"
    mot = "mot"
    json = "json"


def tracker_config(config: str, ablation: str | None, settings: list[str]):
    """A preset name or a JSON file of settings, then an ablation row, then `--set key=value` pairs."""
    from model.track import make_config, parse_settings

    preset, overrides = config, {}
    if config.endswith(".json"):
        data = json.loads(Path(config).read_text())
        preset, overrides = data.pop("preset", "default"), data
    return make_config(preset, ablation, **{**overrides, **parse_settings(settings)})


def register(app: typer.Typer) -> None:
    @app.command("track-dets")
    def track_dets(
        dets: Path = typer.Option(..., "--dets", help="DETS.csv: frame,x1,y1,x2,y2,score[,class][,X,Y,Z][,e0..eN]"),
        out: Path = typer.Option(..., "--out", help="result file"),
        fmt: OutFormat = typer.Option(OutFormat.kitti, "--format", help="kitti, mot (1-based frames) or json"),
        calib: Path = typer.Option(None, "--calib", help="KITTI calib file (with --oxts: camera poses)"),
        oxts: Path = typer.Option(None, "--oxts", help="KITTI oxts file, one row per frame"),
        poses: Path = typer.Option(None, "--poses", help="poses file: 12 numbers (3x4 world_from_camera) per frame"),
        config: str = CONFIG,
        ablation: str = ABLATION,
        settings: list[str] = SETTINGS,
        gaps: int = FILL_GAPS,
        backfill: bool = BACKFILL,
    ) -> None:
        """Track bring-your-own detections with the geometric scorer (3D Kalman term + embeddings)."""
        from model.formats.errors import FormatError
        from model.formats.kitti import oxts_to_poses, read_calib, read_oxts, read_poses
        from model.track import Tracker, track_sequence
        from model.track.gaps import fill_gaps
        from model.track.io import format_tracks, read_dets_csv

        if (calib is None) != (oxts is None):
            raise typer.BadParameter("--calib and --oxts go together")
        if poses is not None and oxts is not None:
            raise typer.BadParameter("give either --calib/--oxts or --poses, not both")
        try:
            cfg = tracker_config(config, ablation, settings)
            by_frame, num_frames, class_names = read_dets_csv(dets)
            pose_array = None
            if oxts is not None:
                pose_array = oxts_to_poses(read_oxts(oxts), read_calib(calib))
            elif poses is not None:
                pose_array = read_poses(poses)
            if pose_array is not None and len(pose_array) < num_frames:
                raise FormatError(dets, f"frame {num_frames - 1} has no pose ({len(pose_array)} poses given)",
                                  None, "frame")
            states, seconds = track_sequence(Tracker(cfg), by_frame, num_frames, pose_array, backfill)
            states = fill_gaps(states, gaps)
        except (FormatError, ValueError, OSError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(format_tracks(states, fmt.value, class_names))
        tracks = len({s.track_id for s in states})
        filled = sum(s.interpolated for s in states)
        typer.echo(f"{tracks} tracks, {len(states)} boxes ({filled} filled in gaps) over {num_frames} frames "
                   f"({num_frames / max(seconds, 1e-9):.0f} frames/s association) -> {out}")

    @app.command("track")
    def track(
        clip: int = typer.Argument(..., help="clip id"),
        model: int = typer.Option(..., "--model", help="model version id"),
        team: int = typer.Option(..., "--team", help="team id owning the clip and the model"),
        config: str = CONFIG,
        ablation: str = ABLATION,
        settings: list[str] = SETTINGS,
        gaps: int = FILL_GAPS,
        backfill: bool = BACKFILL,
    ) -> None:
        """Run the `track` job on a stored clip now, in this process; results go to a new TrackRun."""
        from server.db.models import Job
        from server.db.session import session_scope
        from server.jobs import new_job
        from worker.jobs.track import Params
        from worker.runner import execute_job

        try:
            cfg = tracker_config(config, ablation, settings)
        except (ValueError, OSError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        params = Params(clip_id=clip, model_version_id=model, settings=dataclasses.asdict(cfg), fill_gaps=gaps,
                        backfill=backfill)
        with session_scope() as session:
            job = new_job(session, team, "track", params.model_dump())
            session.flush()
            job_id = job.id
        execute_job(job_id)
        with session_scope() as session:
            job = session.get(Job, job_id)
            if job.state != "succeeded":
                typer.echo(f"job {job_id} {job.state}: {job.error}", err=True)
                raise typer.Exit(1)
            typer.echo(json.dumps(job.result, indent=2))
