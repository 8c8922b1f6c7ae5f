"""The team's webhooks: URLs told when its jobs end (`server.webhooks`), each with its last delivery."""

from __future__ import annotations

import secrets

from fastapi import APIRouter, Response, status
from sqlalchemy import select

from server.api.deps import SessionDep, TeamDep, owned
from server.api.schemas import WebhookCreatedOut, WebhookIn, WebhookOut
from server.db.models import Webhook
from server.webhooks import Delivery, deliver

router = APIRouter(prefix="/v1/team/webhooks", tags=["team"])


@router.get("", response_model=list[WebhookOut])
def list_webhooks(session: SessionDep, team: TeamDep) -> list[Webhook]:
    return list(session.scalars(select(Webhook).where(Webhook.team_id == team.id).order_by(Webhook.id.desc())))


@router.post("", status_code=status.HTTP_201_CREATED, response_model=WebhookCreatedOut)
def add_webhook(body: WebhookIn, session: SessionDep, team: TeamDep) -> Webhook:
    """A webhook with a new secret (returned this once) that signs each body it is sent."""
    hook = Webhook(team_id=team.id, url=str(body.url), secret=secrets.token_hex(32), events=list(dict.fromkeys(body.events)))
    session.add(hook)
    session.commit()
    return hook


@router.post("/{webhook_id}/test", response_model=WebhookOut)
def test_webhook(webhook_id: int, session: SessionDep, team: TeamDep) -> Webhook:
    """Send a `ping` now, once, and answer with its outcome (last_status, last_error), to check an endpoint."""
    hook = owned(session, Webhook, webhook_id, team)
    ping = Delivery.of(hook, "ping", {"webhook": {"id": hook.id, "events": hook.events}})
    session.commit()  # no transaction held open while the endpoint answers and the outcome is written
    deliver(ping, retry_delays_s=())
    session.refresh(hook)
    return hook


@router.delete("/{webhook_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_webhook(webhook_id: int, session: SessionDep, team: TeamDep) -> Response:
    session.delete(owned(session, Webhook, webhook_id, team))
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)
