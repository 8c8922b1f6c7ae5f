"""The whole P3DTrack loop, driven through the service's HTTP API as a user would drive it.

Synthesise driving clips, upload them, pseudo-label the training clips with SfM, train the
network, track the held-out clip and evaluate it. `p3dtrack demo` runs it against an
embedded server it starts itself; the end-to-end test runs it against a test server.
"""

from __future__ import annotations

import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx2

# Folders of a KITTI split that the service ingests (the synthetic extras stay on disk).
KITTI_PARTS = ("image_02/{seq}", "label_02/{seq}.txt", "calib/{seq}.txt", "poses/{seq}.txt", "oxts/{seq}.txt")


@dataclass
class LoopConfig:
    """What the loop generates and how long it trains; the defaults fit 15 minutes on 2 CPU cores."""

    train_clips: int = 4
    frames: int = 40
    width: int = 624
    height: int = 188
    seed: int = 0
    net: str = "tiny"
    train_overrides: dict[str, Any] = field(default_factory=lambda: {
        "max_steps": 1000, "batch_size": 2, "input_size": [192, 640], "warmup_iters": 50, "lr": 1e-3,
        "resize_range": [1.0, 1.0], "epochs_reid": 2, "epochs_det": 12, "epochs_3drl": 6, "epochs_assoc": 3,
        "reid_max_crops_per_track": 8, "max_objects": 24,
    })
    tracker_preset: str = "kitti-mono"
    job_timeout_s: float = 3600.0


@dataclass
class LoopResult:
    train_clip_ids: list[int]
    heldout_clip_id: int
    pseudolabels: list[dict[str, Any]]
    model_version_id: int
    run_id: int
    metrics: dict[str, Any]
    seconds: dict[str, float]


class JobError(RuntimeError):
    """A job of the loop failed or was cancelled; the message is the job's own error."""


class ServiceClient:
    """The handful of API calls the loop makes, with the service's error text kept on failure."""

    def __init__(self, http: httpx2.Client):
        self.http = http

    def _check(self, response: httpx2.Response) -> Any:
        if response.is_error:
            raise RuntimeError(f"{response.request.method} {response.request.url.path} -> {response.status_code}: "
                               f"{response.text[:2000]}")
        return response.json()

    def upload_kitti(self, zip_path: Path, seq: str, name: str) -> dict[str, Any]:
        with open(zip_path, "rb") as handle:
            return self._check(self.http.post("/v1/clips", files={"file": (zip_path.name, handle, "application/zip")},
                                              data={"name": name, "sequence": seq}))

    def submit(self, kind: str, params: dict[str, Any]) -> int:
        return int(self._check(self.http.post("/v1/jobs", json={"kind": kind, "params": params}))["id"])

    def wait(self, job_id: int, on_progress: Callable[[dict[str, Any]], None], timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            job = self._check(self.http.get(f"/v1/jobs/{job_id}"))
            on_progress(job)
            if job["state"] == "succeeded":
                return job["result"] or {}
            if job["state"] in ("failed", "cancelled"):
                raise JobError(f"{job['kind']} job {job_id} {job['state']}: {job.get('error') or ''}")
            if time.monotonic() > deadline:
                raise JobError(f"{job['kind']} job {job_id} still {job['state']} after {timeout_s:.0f} s")
            time.sleep(0.5)

    def run_job(self, kind: str, params: dict[str, Any], on_progress: Callable[[dict[str, Any]], None],
                timeout_s: float) -> dict[str, Any]:
        return self.wait(self.submit(kind, params), on_progress, timeout_s)


def zip_sequence(split: Path, seq: str, dest: Path) -> Path:
    """Zip the parts of one KITTI sequence the service ingests, keeping the KITTI folder names."""
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_STORED) as archive:
        for part in KITTI_PARTS:
            path = split / part.format(seq=seq)
            for file in sorted(path.rglob("*")) if path.is_dir() else [path] if path.is_file() else []:
                archive.write(file, Path("training") / file.relative_to(split))
    return dest


def synthesise(workdir: Path, config: LoopConfig) -> list[tuple[Path, str]]:
    """Render the training clips and the held-out clip (the last one), each from its own seed."""
    from model.synth import generate, preset

    clips = []
    for index in range(config.train_clips + 1):
        seq = f"{index:04d}"
        synth = preset("kitti-like", seq=seq, frames=config.frames, width=config.width, height=config.height,
                       seed=config.seed + index, write_video=False, write_mot=False)
        clips.append((generate(synth, workdir / f"synth{index}"), seq))
    return clips


def run_loop(client: ServiceClient, workdir: Path, config: LoopConfig, say: Callable[[str], None],
             on_progress: Callable[[dict[str, Any]], None]) -> LoopResult:
    """Synthesise -> upload -> pseudo-label -> train -> track the held-out clip -> evaluate."""
    seconds: dict[str, float] = {}
    workdir.mkdir(parents=True, exist_ok=True)

    def timed(name: str, start: float) -> None:
        seconds[name] = round(time.perf_counter() - start, 1)

    start = time.perf_counter()
    say(f"Synthesising {config.train_clips} training clips and 1 held-out clip "
        f"({config.frames} frames, {config.width}x{config.height})")
    clips = synthesise(workdir, config)
    timed("synthesise", start)

    start = time.perf_counter()
    clip_ids = []
    for index, (split, seq) in enumerate(clips):
        role = "held-out" if index == config.train_clips else "train"
        uploaded = client.upload_kitti(zip_sequence(split, seq, workdir / f"clip{index}.zip"), seq,
                                       f"demo {role} {index}")
        clip_ids.append(int(uploaded["id"]))
        say(f"Uploaded clip {uploaded['id']} ({role}): {uploaded['num_frames']} frames")
    timed("upload", start)
    train_ids, heldout = clip_ids[:-1], clip_ids[-1]

    start = time.perf_counter()
    pseudolabels = []
    for clip_id in train_ids:
        result = client.run_job("pseudolabel", {"clip_id": clip_id}, on_progress, config.job_timeout_s)
        pseudolabels.append(result)
        say(f"Pseudo labels of clip {clip_id}: {result['labels']} labels, {result['tracks_labelled']} of "
            f"{result['tracks']} tracks, {result['points']} SfM points")
    timed("pseudolabel", start)

    start = time.perf_counter()
    trained = client.run_job("train", {"clip_ids": train_ids, "net": config.net, "name": "demo",
                                       "overrides": config.train_overrides}, on_progress, config.job_timeout_s)
    model_version_id = int(trained["model_version_id"])
    say(f"Trained model version {model_version_id} in {trained['steps']} steps")
    timed("train", start)

    start = time.perf_counter()
    tracked = client.run_job("track", {"clip_id": heldout, "model_version_id": model_version_id,
                                       "preset": config.tracker_preset}, on_progress, config.job_timeout_s)
    run_id = int(tracked["run_id"])
    say(f"Tracked clip {heldout}: run {run_id}, {tracked['tracks']} tracks")
    timed("track", start)

    start = time.perf_counter()
    metrics = client.run_job("evaluate", {"run_id": run_id, "protocol": "kitti"}, on_progress, config.job_timeout_s)
    timed("evaluate", start)
    return LoopResult(train_ids, heldout, pseudolabels, model_version_id, run_id, metrics, seconds)
