"""`p3dtrack clip add|list|rename|export`: ingest local files straight into the service's database and storage."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from server.cli.team import team_named


def register(app: typer.Typer) -> None:
    clip = typer.Typer(help="Clips: add local videos and sequences, list, rename, export.", no_args_is_help=True)

    @clip.command()
    def add(path: Annotated[Path, typer.Argument(exists=True, dir_okay=False, help="Video or zip (images, KITTI, MOT).")],
            team: Annotated[str, typer.Option(help="Owning team's name.")],
            name: Annotated[str | None, typer.Option(help="Clip name (default: from the file).")] = None,
            sequence: Annotated[str | None, typer.Option(help="KITTI sequence inside the zip, e.g. 0003.")] = None,
            fps: Annotated[float | None, typer.Option(help="Frame rate, overriding the file's.")] = None) -> None:
        """Validate and store a clip, with a progress bar over its frames; prints the new clip id."""
        import tempfile

        from tqdm import tqdm

        from model.formats.errors import FormatError
        from server.config import get_settings
        from server.db.session import new_session
        from server.ingest import stage_upload, store_clip
        from server.storage import get_storage

        settings = get_settings()
        with new_session() as session, tempfile.TemporaryDirectory(prefix="p3d-add-") as tmp:
            owner = team_named(session, team)
            try:
                typer.echo(f"decoding and checking {path.name} ...", err=True)
                staged = stage_upload(path, path.name, Path(tmp), settings, sequence, fps)
                with tqdm(total=len(staged.frame_paths), unit="frame", desc="storing") as bar:
                    stored = store_clip(session, get_storage(), owner, staged, name,
                                        on_frame=lambda n: bar.update(n - bar.n))
            except FormatError as error:
                typer.echo(f"error: {error}", err=True)
                raise typer.Exit(2) from None
            typer.echo(stored.id)

    @clip.command("list")
    def list_clips(team: Annotated[str, typer.Option(help="Team name.")],
                   find: Annotated[str | None, typer.Option(help="Only clips whose name holds this, in any case.")] = None,
                   ) -> None:
        """The team's clips: id, name, kind, frames, size."""
        from sqlalchemy import select

        from server.clips import name_holds
        from server.db.models import Clip
        from server.db.session import session_scope

        with session_scope() as session:
            query = select(Clip).where(Clip.team_id == team_named(session, team).id)
            for row in session.scalars((query.where(name_holds(find)) if find else query).order_by(Clip.id)):
                typer.echo(f"{row.id}\t{row.name}\t{row.source_kind}\t{row.num_frames} frames\t{row.width}x{row.height}")

    @clip.command()
    def rename(clip_id: Annotated[int, typer.Argument(help="Clip id.")],
               name: Annotated[str, typer.Argument(help="Its new name.")],
               team: Annotated[str, typer.Option(help="Owning team's name.")]) -> None:
        """Rename a clip (as PATCH /v1/clips/{id}); its jobs and runs name it by id."""
        from pydantic import ValidationError

        from server.api.schemas import RenameIn
        from server.db.models import Clip
        from server.db.session import session_scope

        try:
            wanted = RenameIn(name=name).name
        except ValidationError as error:
            raise typer.BadParameter(error.errors()[0]["msg"], param_hint="NAME") from None
        with session_scope() as session:
            row = session.get(Clip, clip_id)
            if row is None or row.team_id != team_named(session, team).id:
                raise typer.BadParameter(f"team {team!r} has no clip {clip_id}", param_hint="CLIP_ID")
            row.name = wanted
        typer.echo(f"{clip_id}\t{wanted}")

    @clip.command()
    def export(clip_id: Annotated[int, typer.Argument(help="Clip id.")],
               out: Annotated[Path, typer.Option(help="Folder to write into.")],
               format: Annotated[str, typer.Option(help="kitti (a training/ split) or mot (a sequence folder).")] = "kitti",
               ) -> None:
        """Write a stored clip as a KITTI split or a MOTChallenge sequence folder."""
        from server.clips import write_kitti_sequence, write_mot_sequence
        from server.db.models import Clip
        from server.db.session import session_scope
        from server.storage import get_storage

        if format not in ("kitti", "mot"):
            raise typer.BadParameter("must be kitti or mot", param_hint="--format")
        with session_scope() as session:
            row = session.get(Clip, clip_id)
            if row is None:
                raise typer.BadParameter(f"no clip {clip_id}", param_hint="CLIP_ID")
            writer = write_kitti_sequence if format == "kitti" else write_mot_sequence
            typer.echo(writer(session, get_storage(), row, out))

    app.add_typer(clip, name="clip")
