"""Liveness and readiness, for load balancers and compose healthchecks: `/health` answers while the process
serves; `/health/ready` also reaches what requests need (the database, the storage, the broker and the
streams' Redis when configured) and says which one fails."""

from __future__ import annotations

from collections.abc import Callable

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from sqlalchemy import text

from server.config import get_settings, stream_settings
from server.db.session import new_session
from server.storage import get_storage

router = APIRouter(tags=["health"])
TIMEOUT_S = 2.0  # a dependency slower than this to answer is down, for a readiness probe


@router.get("/health")
def health() -> dict[str, str]:
    return {"status": "ok"}


def _database() -> str:
    with new_session() as session:
        session.execute(text("SELECT 1"))
    return "ok"


def _storage() -> str:
    get_storage().exists("health/probe")
    return "ok"


def _broker(url: str) -> Callable[[], str]:
    def connect() -> str:
        from kombu import Connection

        with Connection(url, connect_timeout=TIMEOUT_S) as connection:
            connection.ensure_connection(max_retries=1, timeout=TIMEOUT_S)
        return "ok"

    return connect


def _redis(url: str) -> Callable[[], str]:
    def ping() -> str:
        import redis

        redis.Redis.from_url(url, socket_timeout=TIMEOUT_S, socket_connect_timeout=TIMEOUT_S).ping()
        return "ok"

    return ping


@router.get("/health/ready", responses={503: {"description": "a dependency is unreachable; the body says which"}})
def ready() -> JSONResponse:
    """Each dependency's state: "ok", "embedded" (none configured: the in-process shape) or its error."""
    broker, streams = get_settings().broker_url, stream_settings().resolved_redis_url
    checks: dict[str, Callable[[], str] | str] = {
        "database": _database, "storage": _storage,
        "broker": _broker(broker) if broker else "embedded",
        "streams": _redis(streams) if streams.startswith("redis") else "embedded"}
    states: dict[str, str] = {}
    for name, check in checks.items():
        try:
            states[name] = check() if callable(check) else check
        except Exception as error:  # noqa: BLE001 - any failure of a dependency is its state, reported as such
            states[name] = f"error: {type(error).__name__}: {error}"
    healthy = not any(state.startswith("error") for state in states.values())
    return JSONResponse({"status": "ok" if healthy else "unavailable", **states}, status_code=200 if healthy else 503)
