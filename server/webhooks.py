"""Webhooks: when a job ends, it is POSTed to each of its team's webhooks that asks for that event, so that
a pipeline learns its tracks are ready (or why not) without polling.

The body is JSON: `{"event": "job.succeeded", "delivery": UUID, "sent_at": ISO time, "job": the job as
GET /v1/jobs/{id} gives it}` (`ping` from the test route has no job). Headers: `X-P3DTrack-Event`,
`X-P3DTrack-Delivery` and `X-P3DTrack-Signature: sha256=HEX`, the HMAC-SHA256 of the body under the
webhook's secret, which the receiver recomputes to know the service sent it. A delivery is tried again
after 1 s and 4 s until the endpoint answers 2xx; the webhook keeps the last outcome. Deliveries run on
their own thread, off the job's and the request's path; a process waits for them before it exits.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import threading
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass

import httpx2
from sqlalchemy import select

from server.db.models import Job, Webhook, utcnow
from server.db.session import session_scope

RETRY_DELAYS_S = (1.0, 4.0)
TIMEOUT_S = 5.0
SIGNATURE_HEADER = "X-P3DTrack-Signature"


def sign(secret: str, body: bytes) -> str:
    return "sha256=" + hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class Delivery:
    """One event for one webhook: the same body (and delivery id) on every try."""

    webhook_id: int
    url: str
    secret: str
    event: str
    body: bytes
    delivery_id: str

    @classmethod
    def of(cls, hook: Webhook, event: str, payload: dict) -> Delivery:
        delivery_id = str(uuid.uuid4())
        body = json.dumps({"event": event, "delivery": delivery_id, "sent_at": utcnow().isoformat(), **payload}).encode()
        return cls(hook.id, hook.url, hook.secret, event, body, delivery_id)


def _attempt(delivery: Delivery) -> tuple[int | None, str | None]:
    """(the endpoint's HTTP status, why it failed); status None when no answer came."""
    headers = {"Content-Type": "application/json", "User-Agent": "p3dtrack-webhooks", "X-P3DTrack-Event": delivery.event,
               "X-P3DTrack-Delivery": delivery.delivery_id, SIGNATURE_HEADER: sign(delivery.secret, delivery.body)}
    try:
        response = httpx2.post(delivery.url, content=delivery.body, headers=headers, timeout=TIMEOUT_S)
    except httpx2.HTTPError as error:
        return None, f"{type(error).__name__}: {error}"
    if response.is_success:
        return response.status_code, None
    return response.status_code, f"HTTP {response.status_code}: {response.text[:200]}"


def deliver(delivery: Delivery, retry_delays_s: tuple[float, ...] = RETRY_DELAYS_S) -> tuple[int | None, str | None]:
    """Try until a 2xx or out of retries, and keep the outcome on the webhook."""
    for delay in (0.0, *retry_delays_s):
        time.sleep(delay)
        status, error = _attempt(delivery)
        if error is None:
            break
    with session_scope() as session:
        hook = session.get(Webhook, delivery.webhook_id)
        if hook is not None:
            hook.last_at, hook.last_event, hook.last_status, hook.last_error = utcnow(), delivery.event, status, error
    return status, error


def job_ended(job_ids: Iterable[int]) -> threading.Thread | None:
    """Deliver each ended job (its final state committed) to its team's webhooks for that event, on a thread."""
    from server.api.schemas import JobOut

    ids = list(job_ids)
    if not ids:
        return None
    deliveries = []
    with session_scope() as session:
        for job in session.scalars(select(Job).where(Job.id.in_(ids)).order_by(Job.id)):
            event = f"job.{job.state}"
            hooks = [h for h in session.scalars(select(Webhook).where(Webhook.team_id == job.team_id)) if event in h.events]
            payload = {"job": JobOut.model_validate(job).model_dump(mode="json")} if hooks else {}
            deliveries += [Delivery.of(hook, event, payload) for hook in hooks]
    if not deliveries:
        return None
    thread = threading.Thread(target=lambda: [deliver(d) for d in deliveries], name="p3d-webhooks")
    thread.start()
    return thread
