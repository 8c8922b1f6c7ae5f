"""Renaming a clip or a model (`PATCH /v1/clips/{id}`, `PATCH /v1/models/{id}`): the new name is kept,
a blank one is refused naming the field, and another team's row is a 404 and keeps its name."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from fastapi.testclient import TestClient


def _new_clip(client: TestClient, headers: dict, tmp_path: Path, tiny_video: Callable[..., Path]) -> str:
    with open(tiny_video(tmp_path / "VID_0001.mp4", frames=2, size=(32, 24)), "rb") as handle:
        response = client.post("/v1/clips", headers=headers, files={"file": ("VID_0001.mp4", handle)})
    assert response.status_code == 201, response.text
    return f"/v1/clips/{response.json()['id']}"


def _new_model(client: TestClient, headers: dict, tmp_path: Path, _tiny_video: object) -> str:
    from model.nets import NetConfig, P3DTrackModel, save_checkpoint

    with save_checkpoint(tmp_path / "model.pt", P3DTrackModel(NetConfig.tiny())).open("rb") as handle:
        response = client.post("/v1/models", headers=headers, files={"file": ("model.pt", handle)}, data={"name": "model.pt"})
    assert response.status_code == 201, response.text
    return f"/v1/models/{response.json()['id']}"


@pytest.mark.parametrize("make", [_new_clip, _new_model], ids=["clip", "model"])
def test_a_clip_or_a_model_is_renamed(api_client: TestClient, auth_headers: dict, make_team: Callable[[str], str],
                                      tiny_video: Callable[..., Path], tmp_path: Path, make: Callable[..., str]) -> None:
    path = make(api_client, auth_headers, tmp_path, tiny_video)
    renamed = api_client.patch(path, headers=auth_headers, json={"name": "  Harbour, morning run  "})
    assert renamed.status_code == 200, renamed.text
    assert renamed.json()["name"] == "Harbour, morning run"
    assert api_client.get(path, headers=auth_headers).json()["name"] == "Harbour, morning run"
    for bad in ({"name": "   "}, {"name": "x" * 201}, {}):
        refused = api_client.patch(path, headers=auth_headers, json=bad)
        assert refused.status_code == 422 and refused.json()["detail"][0]["loc"] == ["body", "name"], refused.text
    other = {"Authorization": f"Bearer {make_team('renamer')}"}
    assert api_client.patch(path, headers=other, json={"name": "taken"}).status_code == 404
    assert api_client.get(path, headers=auth_headers).json()["name"] == "Harbour, morning run"
