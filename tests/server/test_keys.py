"""A team's API keys: labelled, listed without their secrets, revoked one at a time (API and CLI)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fastapi.testclient import TestClient
from typer.testing import CliRunner


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def test_keys_are_labelled_listed_and_revoked_one_at_a_time(api_client: TestClient, team_key: str,
                                                            make_team: Callable[[str], str]) -> None:
    first = bearer(team_key)
    made = api_client.post("/v1/team/keys", headers=first, json={"label": "laptop"})
    assert made.status_code == 201, made.text
    laptop = made.json()
    assert laptop["label"] == "laptop" and not laptop["current"] and laptop["key"].startswith(f"p3d_{laptop['prefix']}_")
    unlabelled = api_client.post("/v1/team/keys", headers=first)  # no body at all
    assert unlabelled.status_code == 201 and unlabelled.json()["label"] is None
    listed = api_client.get("/v1/team/keys", headers=bearer(laptop["key"])).json()
    assert [k["id"] for k in listed] == sorted((k["id"] for k in listed), reverse=True) and len(listed) == 3
    assert [k["current"] for k in listed] == [False, True, False] and all("key" not in k for k in listed)
    too_long = api_client.post("/v1/team/keys", headers=first, json={"label": "x" * 101})
    assert too_long.status_code == 422 and too_long.json()["detail"][0]["loc"] == ["body", "label"]

    other_team_key = api_client.get("/v1/team/keys", headers=bearer(make_team("other"))).json()[0]
    assert api_client.delete(f"/v1/team/keys/{other_team_key['id']}", headers=first).status_code == 404
    revoked = api_client.delete(f"/v1/team/keys/{laptop['id']}", headers=first)
    assert revoked.status_code == 200 and revoked.json()["revoked_at"] is not None
    assert api_client.get("/v1/team", headers=bearer(laptop["key"])).status_code == 401
    assert api_client.delete(f"/v1/team/keys/{laptop['id']}", headers=first).json()["revoked_at"] == \
        revoked.json()["revoked_at"]  # revoking again changes nothing
    api_client.delete(f"/v1/team/keys/{unlabelled.json()['id']}", headers=first)
    own = next(k for k in api_client.get("/v1/team/keys", headers=first).json() if k["current"])
    last = api_client.delete(f"/v1/team/keys/{own['id']}", headers=first)
    assert last.status_code == 409 and "last active key" in last.json()["detail"]
    assert api_client.get("/v1/team", headers=first).status_code == 200


def test_cli_lists_and_revokes_keys(configure: Callable, tmp_path: Path) -> None:
    from server.cli import app

    configure(data_dir=tmp_path / "data")
    runner = CliRunner()

    def invoke(*args: str, ok: bool = True) -> str:
        result = runner.invoke(app, list(args))
        assert (result.exit_code == 0) == ok, result.output
        return result.output

    invoke("db", "upgrade")
    invoke("team", "create", "lab")
    second = invoke("team", "key", "lab", "--label", "annotation station").strip()
    rows = [line.split("\t") for line in invoke("team", "keys", "lab").splitlines()]
    assert [r[1] for r in rows] == ["annotation station", "-"] and [r[3] for r in rows] == ["active", "active"]
    prefix = second.split("_")[1]
    assert rows[0][0] == prefix
    assert invoke("team", "revoke", "lab", prefix).strip() == f"revoked {prefix}"
    assert invoke("team", "keys", "lab").splitlines()[0].split("\t")[3].startswith("revoked ")
    assert "last active key" in invoke("team", "revoke", "lab", rows[1][0], ok=False)
    assert "has no key 'nope'" in invoke("team", "revoke", "lab", "nope", ok=False)
