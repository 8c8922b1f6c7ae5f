"""`p3dtrack model import|list`: trained checkpoints as the service's model versions."""

from __future__ import annotations

import json
from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    model = typer.Typer(help="Model versions (trained checkpoints).", no_args_is_help=True)

    @model.command("import")
    def import_model(
        checkpoint: Path = typer.Argument(..., help="a P3DTrack checkpoint, e.g. checkpoints/kitti-like/train/model.pt"),
        team: str = typer.Option(..., "--team", help="team that owns the model"),
        name: str = typer.Option(..., "--name", help="model name shown in the API and pages"),
        metrics: Path = typer.Option(None, "--metrics", help="a metrics.json to record with it "
                                                             "(`make checkpoint` writes one beside the checkpoint)"),
    ) -> None:
        """Register a checkpoint trained outside the service, so track jobs and streams can use it."""
        from model.formats.errors import FormatError
        from server.cli.team import team_named
        from server.db.session import session_scope
        from server.model_versions import import_checkpoint
        from server.storage import get_storage

        extra = json.loads(metrics.read_text()) if metrics is not None else None
        log = checkpoint.parent / "log.jsonl"  # the training's own, beside the checkpoint it wrote
        try:
            with session_scope() as session:
                owner = team_named(session, team)
                version = import_checkpoint(session, get_storage(), owner.id, name, checkpoint,
                                            {"recipe": extra} if extra else None, log=log if log.is_file() else None)
                version_id = version.id  # register_model flushed: the id is known
        except FormatError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        typer.echo(f"model version {version_id} ({name}) for team {team}{', with its training log' if log.is_file() else ''}")

    @model.command("list")
    def list_models(team: str = typer.Option(None, "--team", help="only this team's models")) -> None:
        """Model versions: id, team, name, training steps."""
        from sqlalchemy import select

        from server.db.models import ModelVersion, Team
        from server.db.session import session_scope

        with session_scope() as session:
            query = select(ModelVersion.id, Team.name, ModelVersion.name, ModelVersion.metrics).join(
                Team, Team.id == ModelVersion.team_id).order_by(ModelVersion.id)
            if team is not None:
                query = query.where(Team.name == team)
            for version_id, team_name, name, metrics in session.execute(query):
                typer.echo(f"{version_id}\t{team_name}\t{name}\t{(metrics or {}).get('steps', '?')} steps")

    app.add_typer(model, name="model")
