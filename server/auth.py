"""API keys: `p3d_<prefix>_<secret>`. Only a hash is stored; the prefix finds the row without a scan.

The secret carries 256 random bits, so a fast hash (SHA-256) is enough: there is nothing to brute-force.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.db.models import ApiKey, Team, utcnow


def _hash(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def issue_key(session: Session, team: Team, label: str | None = None, read_only: bool = False) -> tuple[ApiKey, str]:
    """Create a key for `team`; returns its row and the key, which is shown once and cannot be recovered.
    A read-only key reads everything the team has and changes nothing (the API refuses its writes)."""
    prefix = secrets.token_hex(6)
    key = f"p3d_{prefix}_{secrets.token_urlsafe(32)}"
    row = ApiKey(team_id=team.id, prefix=prefix, key_hash=_hash(key), label=label, read_only=read_only)
    session.add(row)
    session.flush()
    return row, key


def create_team(session: Session, name: str) -> tuple[Team, str]:
    if session.scalar(select(Team).where(Team.name == name)) is not None:
        raise ValueError(f"a team named {name!r} exists already")
    team = Team(name=name)
    session.add(team)
    session.flush()
    return team, issue_key(session, team)[1]


def active_key(session: Session, key: str) -> ApiKey | None:
    """The unrevoked row of `key`, None for anything else (malformed, unknown, revoked, wrong secret)."""
    parts = key.split("_", 2)
    if len(parts) != 3 or parts[0] != "p3d":
        return None
    row = session.scalar(select(ApiKey).where(ApiKey.prefix == parts[1], ApiKey.revoked_at.is_(None)))
    if row is None or not hmac.compare_digest(row.key_hash, _hash(key)):
        return None
    return row


def team_for_key(session: Session, key: str) -> Team | None:
    row = active_key(session, key)
    return None if row is None else row.team


def team_keys(session: Session, team: Team) -> list[ApiKey]:
    """The team's keys, revoked ones too, newest first."""
    return list(session.scalars(select(ApiKey).where(ApiKey.team_id == team.id).order_by(ApiKey.id.desc())))


def revoke_key(session: Session, row: ApiKey) -> None:
    """Revoke one key; the team's last active key with full access is refused (ValueError), since a team
    with none can only get one back from the CLI, and revoking twice changes nothing."""
    if row.revoked_at is not None:
        return
    # Locked, so that two revocations at once cannot take a team's last two keys.
    active = session.scalars(select(ApiKey).where(ApiKey.team_id == row.team_id, ApiKey.revoked_at.is_(None))
                             .with_for_update()).all()
    if not row.read_only and [k for k in active if not k.read_only] == [row]:
        raise ValueError(f"key {row.prefix} is the team's last active key with full access: issue another one first")
    row.revoked_at = utcnow()


def revoke_keys(session: Session, team: Team) -> int:
    rows = [k for k in team_keys(session, team) if k.revoked_at is None]
    for row in rows:
        row.revoked_at = utcnow()
    return len(rows)
