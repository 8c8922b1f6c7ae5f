"""`p3dtrack team create|list|key|keys|revoke`: teams and their API keys, straight in the database."""

from __future__ import annotations

from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from server.db.models import Team


def team_named(session: Session, name: str, param_hint: str = "--team") -> Team:
    """The team named `name`, or the CLI's usage error naming it (and the argument that gave it)."""
    from sqlalchemy import select

    from server.db.models import Team

    row = session.scalar(select(Team).where(Team.name == name))
    if row is None:
        raise typer.BadParameter(f"no team named {name!r}", param_hint=param_hint)
    return row


def register(app: typer.Typer) -> None:
    team = typer.Typer(help="Teams and API keys.", no_args_is_help=True)

    @team.command()
    def create(name: str = typer.Argument(..., help="Team name (unique).")) -> None:
        """Create a team and print its first API key (shown only once)."""
        from server.auth import create_team
        from server.db.session import session_scope

        try:
            with session_scope() as session:
                _, key = create_team(session, name)
        except ValueError as error:
            raise typer.BadParameter(str(error), param_hint="NAME") from None
        typer.echo(key)

    @team.command("list")
    def list_teams() -> None:
        """Teams with their number of active keys."""
        from sqlalchemy import func, select

        from server.db.models import ApiKey, Team
        from server.db.session import session_scope

        with session_scope() as session:
            rows = session.execute(select(Team.id, Team.name, func.count(ApiKey.id))
                                   .outerjoin(ApiKey, (ApiKey.team_id == Team.id) & ApiKey.revoked_at.is_(None))
                                   .group_by(Team.id, Team.name).order_by(Team.id)).all()
        for team_id, team_name, keys in rows:
            typer.echo(f"{team_id}\t{team_name}\t{keys} key(s)")

    @team.command()
    def key(name: str = typer.Argument(..., help="Team name."),
            label: str | None = typer.Option(None, help="Which machine or person holds the key, e.g. 'laptop'."),
            revoke_others: bool = typer.Option(False, help="Revoke the team's existing keys first."),
            read_only: bool = typer.Option(False, help="Browse only: the API refuses the key any change.")) -> None:
        """Print a new API key for an existing team (also the way back in for a team with no key left)."""
        from server.auth import issue_key, revoke_keys
        from server.db.session import session_scope

        with session_scope() as session:
            row = team_named(session, name, "NAME")
            if revoke_others:
                revoke_keys(session, row)
            new = issue_key(session, row, label, read_only)[1]
        typer.echo(new)

    @team.command()
    def keys(name: str = typer.Argument(..., help="Team name.")) -> None:
        """The team's keys, newest first: prefix, label, access, created, and when revoked."""
        from server.auth import team_keys
        from server.db.session import session_scope

        with session_scope() as session:
            for row in team_keys(session, team_named(session, name, "NAME")):
                revoked = f"revoked {row.revoked_at:%Y-%m-%d %H:%M}" if row.revoked_at else "active"
                access = "read-only" if row.read_only else "full"
                typer.echo(f"{row.prefix}\t{row.label or '-'}\t{access}\t{row.created_at:%Y-%m-%d %H:%M}\t{revoked}")

    @team.command()
    def revoke(name: str = typer.Argument(..., help="Team name."),
               prefix: str = typer.Argument(..., help="The key's prefix, as `team keys` lists it.")) -> None:
        """Revoke one key at once (a leaked or retired one); the team's last active key stays."""
        from sqlalchemy import select

        from server.auth import revoke_key
        from server.db.models import ApiKey
        from server.db.session import session_scope

        with session_scope() as session:
            team_row = team_named(session, name, "NAME")
            row = session.scalar(select(ApiKey).where(ApiKey.team_id == team_row.id, ApiKey.prefix == prefix))
            if row is None:
                raise typer.BadParameter(f"team {name!r} has no key {prefix!r} (see `p3dtrack team keys {name}`)",
                                         param_hint="PREFIX")
            try:
                revoke_key(session, row)
            except ValueError as error:
                raise typer.BadParameter(f"{error}: `p3dtrack team key {name}`", param_hint="PREFIX") from None
        typer.echo(f"revoked {prefix}")

    app.add_typer(team, name="team")
