"""`p3dtrack render`: tracks drawn over a clip's frames as a WebM video, of a KITTI folder (its labels, or
a tracker's results) or of a stored run, as the service's render job draws them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer

TARGET_HELP = "a KITTI tracking folder (with --sequence), or run:ID (a stored run, drawn over its clip)"


def _read_tracks(path: Path, num_frames: int, size: tuple[int, int]) -> list[tuple[int, int, str, tuple, bool]]:
    """(frame 0-based, track id, class, box, filled in a gap) of a result file: the service's JSON export, a
    MOTChallenge file (commas) or KITTI tracking lines."""
    from model.formats import kitti, mot
    from model.track.io import read_tracks_json

    if path.suffix.lower() == ".json":
        states, names = read_tracks_json(path)
        return [(s.frame, s.track_id, names.get(s.cls, ""), s.box, s.interpolated) for s in states]
    if "," in path.read_text(errors="replace").split("\n", 1)[0]:
        return [(r.frame - 1, r.track_id, "", r.box, False) for r in mot.read_gt(path, num_frames, size)]
    return [(o.frame, o.track_id, o.type, o.bbox, False) for o in kitti.read_labels(path, num_frames, size)]


def register(app: typer.Typer) -> None:
    @app.command()
    def render(target: Annotated[str, typer.Argument(help=TARGET_HELP)],
               out: Annotated[Path, typer.Option(help="The video to write (.webm).")],
               sequence: Annotated[str, typer.Option(help="KITTI sequence, for a folder target.")] = "0000",
               tracks: Annotated[Path | None, typer.Option(
                   exists=True, dir_okay=False, help="A tracker's results (KITTI, MOT or the JSON export) to draw "
                   "instead of the folder's labels.")] = None,
               scale: Annotated[float, typer.Option(min=0.05, max=1.0, help="Video size / frame size.")] = 1.0,
               fps: Annotated[float | None, typer.Option(min=0.1, help="Default: the clip's (10 for KITTI).")] = None,
               ) -> None:
        """Draw tracks over the frames, in the colours of the web pages and the 3D viewer, into a WebM video."""
        import cv2
        from tqdm import tqdm

        from model.formats.errors import FormatError
        from model.viz.video import frame_boxes, write_video

        if out.suffix.lower() != ".webm":
            raise typer.BadParameter(f"{out.name} is not a .webm file (the video is WebM, VP9)", param_hint="--out")
        if Path(target).exists():
            from model.formats.kitti import load_sequence

            try:
                seq = load_sequence(target, sequence)
                rows = (_read_tracks(tracks, seq.num_frames, seq.image_size) if tracks is not None else
                        [(o.frame, o.track_id, o.type, o.bbox, False) for o in seq.labels])
            except FormatError as error:
                typer.echo(f"error: {error}", err=True)
                raise typer.Exit(2) from None
            by_frame = frame_boxes(rows)

            def frames() -> Iterator:
                for frame, image_path in enumerate(seq.image_paths):
                    yield cv2.imread(str(image_path), cv2.IMREAD_COLOR), by_frame.get(frame, [])

            num_frames, size, rate, frame_iter = seq.num_frames, seq.image_size, fps or 10.0, frames()
        else:
            kind, _, ident = target.rpartition(":")
            if kind != "run" or not ident.isdigit():
                raise typer.BadParameter(f"{target!r} is neither {TARGET_HELP}", param_hint="TARGET")
            from server.db.models import TrackRun
            from server.db.session import new_session
            from server.storage import get_storage
            from worker.jobs.base import JobFailed
            from worker.jobs.render import run_frames

            with new_session() as session:  # the boxes are read here; the frames, from storage, as they are drawn
                run = session.get(TrackRun, int(ident))
                if run is None:
                    raise typer.BadParameter(f"no run {ident} in the database", param_hint="TARGET")
                try:
                    clip, frame_iter = run_frames(session, get_storage(), run)
                except JobFailed as error:
                    typer.echo(f"error: {error}", err=True)
                    raise typer.Exit(2) from None
                num_frames, size, rate = clip.num_frames, (clip.width, clip.height), fps or clip.fps
        with tqdm(total=num_frames, unit="frame", desc="rendering") as bar:
            write_video(out, frame_iter, num_frames, size, rate, scale, lambda n: bar.update(n - bar.n))
        typer.echo(out)
