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
    assert [r[1] for r in rows] == ["annotation station", "-"] and [r[4] for r in rows] == ["active", "active"]
    assert [r[2] for r in rows] == ["full", "full"]
    prefix = second.split("_")[1]
    assert rows[0][0] == prefix
    assert invoke("team", "revoke", "lab", prefix).strip() == f"revoked {prefix}"
    assert invoke("team", "keys", "lab").splitlines()[0].split("\t")[4].startswith("revoked ")
    viewer = invoke("team", "key", "lab", "--read-only", "--label", "viewer").strip().split("_")[1]
    assert invoke("team", "keys", "lab").splitlines()[0].split("\t")[:3] == [viewer, "viewer", "read-only"]
    assert "last active key" in invoke("team", "revoke", "lab", rows[1][0], ok=False)  # a read-only one is left
    assert "has no key 'nope'" in invoke("team", "revoke", "lab", "nope", ok=False)


def test_a_read_only_key_browses_and_changes_nothing(api_client: TestClient, team_key: str, tiny_video,
                                                     tmp_path: Path) -> None:
    full = bearer(team_key)
    made = api_client.post("/v1/team/keys", headers=full, json={"label": "viewer", "read_only": True})
    assert made.status_code == 201 and made.json()["read_only"], made.text
    viewer = bearer(made.json()["key"])
    with open(tiny_video(tmp_path / "v.mp4", frames=2, size=(32, 24)), "rb") as handle:
        clip = api_client.post("/v1/clips", headers=full, files={"file": ("v.mp4", handle)}).json()
    assert [c["id"] for c in api_client.get("/v1/clips", headers=viewer).json()] == [clip["id"]]  # it reads
    assert api_client.get(f"/v1/clips/{clip['id']}/frames/0", headers=viewer).status_code == 200
    assert [api_client.get("/v1/team", headers=h).json()["read_only"] for h in (viewer, full)] == [True, False]
    refused = [api_client.patch(f"/v1/clips/{clip['id']}", headers=viewer, json={"name": "x"}),
               api_client.delete(f"/v1/clips/{clip['id']}", headers=viewer),
               api_client.post("/v1/jobs", headers=viewer, json={"kind": "probe", "params": {"clip_id": clip["id"]}}),
               api_client.post("/v1/team/keys", headers=viewer, json={"label": "mine"}),
               api_client.delete(f"/v1/team/keys/{made.json()['id']}", headers=viewer)]
    for response in refused:
        assert response.status_code == 403 and "is read-only" in response.json()["detail"], response.text
    assert api_client.get(f"/v1/clips/{clip['id']}", headers=full).json()["name"] == clip["name"]  # nothing changed
    assert api_client.get("/v1/jobs", headers=full).json() == []
    listed = {k["id"]: k for k in api_client.get("/v1/team/keys", headers=viewer).json()}
    assert listed[made.json()["id"]]["read_only"] and listed[made.json()["id"]]["current"]
    own = next(k for k in listed.values() if not k["read_only"])  # the last full key stays, read-only ones aside
    last = api_client.delete(f"/v1/team/keys/{own['id']}", headers=full)
    assert last.status_code == 409 and "last active key with full access" in last.json()["detail"]
    assert api_client.delete(f"/v1/team/keys/{made.json()['id']}", headers=full).status_code == 200
