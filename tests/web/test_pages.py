"""The web pages in a real headless Chromium against a real API server (PostgreSQL, local storage,
embedded job runner). Each test keeps a screenshot of its page under test-artifacts/web/."""

from __future__ import annotations

import io
import json
import re
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from web_service import FRAMES, HEIGHT, OBJECTS, WIDTH, Service, api, kitti_zip

from model.viz.data import track_colors

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "web"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
TIMEOUT_MS = 30_000

if not CHROMIUM.exists():
    pytest.skip("Debian's chromium is not installed (make browser)", allow_module_level=True)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


def open_page(browser: object, service: Service, key: str | None = None) -> object:
    context = browser.new_context(viewport={"width": 1360, "height": 900}, base_url=service.url)
    context.set_default_timeout(TIMEOUT_MS)
    context.add_init_script(f"localStorage.setItem('p3dtrack.apiKey', {(key or service.key)!r});")
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.js_errors = errors
    return page


def keep(page: object, name: str) -> None:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    assert not page.js_errors, page.js_errors


def test_clip_list_shows_an_uploaded_clip(browser: object, service: Service, tmp_path: Path) -> None:
    upload = tmp_path / "uploaded-kitti.zip"
    upload.write_bytes(kitti_zip(frames=3))
    page = open_page(browser, service)
    page.goto("/web/clips.html")
    page.get_by_test_id("upload-file").set_input_files(str(upload))
    page.get_by_role("button", name="Upload").click()
    page.get_by_test_id("upload-status").filter(has_text="Uploaded clip").wait_for()
    row = page.locator("tr[data-clip]", has_text="uploaded-kitti-0000")
    row.wait_for()
    assert "3" in row.inner_text() and "ready" in row.inner_text()
    keep(page, "clips")


def test_bad_upload_shows_the_error_plainly(browser: object, service: Service, tmp_path: Path) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("not a clip")
    page = open_page(browser, service)
    page.goto("/web/clips.html")
    page.get_by_test_id("upload-file").set_input_files(str(bad))
    page.get_by_role("button", name="Upload").click()
    error = page.get_by_test_id("error")
    error.wait_for()
    assert "unsupported file type" in error.inner_text() and "notes.txt" in error.inner_text()
    keep(page, "clips-upload-error")


def test_several_files_upload_one_after_another_and_a_refused_one_is_named(browser: object, service: Service,
                                                                           tmp_path: Path) -> None:
    files = [tmp_path / "batch-a.zip", tmp_path / "batch-notes.txt", tmp_path / "batch-b.zip"]
    files[0].write_bytes(kitti_zip(frames=2))
    files[1].write_text("not a clip")
    files[2].write_bytes(kitti_zip(frames=3))
    page = open_page(browser, service)
    page.goto("/web/clips.html")
    page.get_by_test_id("upload-file").set_input_files([str(f) for f in files])
    page.get_by_role("button", name="Upload").click()
    page.get_by_test_id("upload-status").filter(has_text="Uploaded 2 of 3 clips").wait_for()
    errors = page.get_by_test_id("error")
    assert errors.count() == 1 and errors.inner_text().startswith("batch-notes.txt: field 'file': unsupported file type")
    for name, frames in (("batch-a-0000", 2), ("batch-b-0000", 3)):
        row = page.locator("tr[data-clip]", has_text=name)
        row.wait_for()
        assert row.locator("td").nth(3).inner_text() == str(frames)
    keep(page, "clips-several")


def canvas_pixel(page: object, test_id: str, x: int, y: int) -> list[int]:
    return page.evaluate(
        "([id, x, y]) => Array.from(document.querySelector(`[data-testid=${id}]`).getContext('2d')"
        ".getImageData(x, y, 1, 1).data.slice(0, 3))", [test_id, x, y])


# The share of the frame canvas's pixels at column x, rows y1..y2, that are exactly the colour c.
EDGE_SHARE = ("([x, y1, y2, c]) => { const d = document.querySelector('[data-testid=frame-canvas]').getContext('2d')"
              ".getImageData(x, y1, 1, y2 - y1).data; let n = 0; for (let i = 0; i < d.length; i += 4) "
              "n += d[i] === c[0] && d[i + 1] === c[1] && d[i + 2] === c[2]; return n / (d.length / 4); }")


def wait_for_pixel(page: object, x: int, y: int, color: list[int]) -> None:
    """Until the frame canvas shows `color` at (x, y): frames and boxes are drawn asynchronously."""
    page.wait_for_function(
        "([x, y, c]) => { const d = document.querySelector('[data-testid=frame-canvas]').getContext('2d')"
        ".getImageData(x, y, 1, 1).data; return d[0] === c[0] && d[1] === c[1] && d[2] === c[2]; }",
        arg=[x, y, color])


def test_clip_detail_draws_the_boxes(browser: object, service: Service, clip: dict) -> None:
    page = open_page(browser, service)
    page.goto(f"/web/clip.html?id={clip['id']}")
    page.get_by_test_id("frame-counter").filter(has_text=f"1 / {FRAMES}").wait_for()
    page.get_by_test_id("track-detail").filter(has_text="2 tracks").wait_for()
    for track_id, _cls, (x1, y1, _x2, y2), _loc, _step in OBJECTS:
        color = track_colors(np.array([track_id]))[0].tolist()
        wait_for_pixel(page, x1, (y1 + y2) // 2, color)
    background = canvas_pixel(page, "frame-canvas", 300, 20)
    assert background == [50, 60, 70]  # the frame itself (BGR 70,60,50 written by OpenCV) is drawn under the boxes
    page.locator("input[aria-label=Frame]").fill(str(FRAMES - 1))
    page.get_by_test_id("frame-counter").filter(has_text=f"{FRAMES} / {FRAMES}").wait_for()
    moved = OBJECTS[0][2][0] + round(OBJECTS[0][4] * 10 * (FRAMES - 1))
    car = track_colors(np.array([OBJECTS[0][0]]))[0].tolist()
    wait_for_pixel(page, moved, (OBJECTS[0][2][1] + OBJECTS[0][2][3]) // 2, car)
    assert canvas_pixel(page, "frame-canvas", OBJECTS[0][2][0], HEIGHT // 2) != car  # the old position is clear
    keep(page, "clip")
    page.once("dialog", lambda dialog: dialog.accept("harbour, first pass"))
    page.get_by_test_id("rename").click()
    page.get_by_role("heading", name="harbour, first pass").wait_for()
    assert page.title() == "harbour, first pass · P3DTrack"
    with api(service) as client:
        assert client.get(f"/v1/clips/{clip['id']}").json()["name"] == "harbour, first pass"
        client.patch(f"/v1/clips/{clip['id']}", json={"name": clip["name"]})


def test_clip_labels_download_and_corrected_ones_replace_them(browser: object, service: Service,
                                                              tmp_path: Path) -> None:
    with api(service) as client:
        corrected = client.post("/v1/clips", files={"file": ("corrected.zip", kitti_zip(frames=3), "application/zip")},
                                data={"name": "corrected"}).json()
    page = open_page(browser, service)
    page.goto(f"/web/clip.html?id={corrected['id']}")
    with page.expect_download() as download:
        page.get_by_role("button", name="MOT", exact=True).click()
    gt = Path(download.value.path()).read_text().splitlines()
    assert len(gt) == 3 * len(OBJECTS) and gt[0].startswith("1,3,40,80,80,70,")
    bad = tmp_path / "gt.txt"  # frame 9 of a 3-frame clip: refused, naming the line
    bad.write_text("\n".join(gt[:2] + ["9,3,40,80,80,70,1,3,1"]) + "\n")
    page.get_by_label("Labels file").set_input_files(str(bad))
    page.get_by_role("button", name="Replace labels").click()
    page.get_by_test_id("labels-status").filter(has_text="Not replaced: the old labels stay.").wait_for()
    assert "gt.txt:3" in page.get_by_test_id("error").inner_text()
    fixed = tmp_path / "fixed.txt"
    fixed.write_text("\n".join(gt[:2]) + "\n")  # the first frame's boxes only
    page.get_by_label("Labels file").set_input_files(str(fixed))
    page.get_by_role("button", name="Replace labels").click()
    page.get_by_test_id("labels-status").filter(has_text="Replaced with 2 labels.").wait_for()
    page.locator('dl.facts dt:text-is("Labels") + dd:text-is("2")').wait_for()  # reloaded: the new labels
    with api(service) as client:
        assert len(client.get(f"/v1/clips/{corrected['id']}/annotations").json()) == 2

    dets = tmp_path / "dets.csv"  # any detector's boxes of the car, in every frame: tracked without a model
    dets.write_text("frame,x1,y1,x2,y2,score\n" + "".join(f"{f},{40 + 6 * f},80,{120 + 6 * f},150,0.9\n" for f in range(3)))
    page.get_by_label("Detections file").set_input_files(str(dets))
    page.get_by_role("button", name="Replace detections").click()
    page.get_by_test_id("detections-held").filter(has_text="3 detections in 3 frames (dets.csv)").wait_for()
    keep(page, "clip-labels")
    page.get_by_role("link", name="Track them…").click()
    form = page.get_by_test_id("new-job")
    form.get_by_label("model_version_id").wait_for()
    assert page.get_by_test_id("job-kind").input_value() == "track" and form.get_by_label("model_version_id").input_value() == ""
    form.get_by_label("backfill").check()
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    page.locator(".badge.succeeded").wait_for()
    run_id = int(page.get_by_role("link", name=re.compile(r"^Run \d+$")).inner_text().split()[1])
    with api(service) as client:
        assert len(client.get(f"/v1/runs/{run_id}/tracks").json()) == 3
        client.delete(f"/v1/runs/{run_id}")
        client.delete(f"/v1/clips/{corrected['id']}")


def test_job_page_shows_live_progress(browser: object, service: Service, clip: dict) -> None:
    with api(service) as client:
        job = client.post("/v1/jobs", json={"kind": "probe", "params": {"clip_id": clip["id"], "frame_delay_s": 0.4}})
    assert job.status_code == 201, job.text
    page = open_page(browser, service)
    page.goto(f"/web/job.html?id={job.json()['id']}")
    page.get_by_test_id("job-stage").filter(has_text="reading frame").wait_for()
    page.locator(".badge.succeeded").wait_for()
    assert page.get_by_test_id("job-progress").inner_text() == "100%"
    assert page.get_by_test_id("job-stages").locator("li").count() >= 2
    assert "thumbnail_key" in page.get_by_test_id("job-result").inner_text()
    keep(page, "job")
    page.reload()  # opened after the job ended: its stages and their durations come from the server
    stages = page.get_by_test_id("job-stages").locator("li")
    stages.first.wait_for()
    assert stages.count() == 2 and f"reading frame {FRAMES}/{FRAMES}" in stages.nth(1).inner_text()
    assert page.get_by_test_id("stage-duration").nth(1).inner_text().endswith(" s")  # 0.4 s a frame
    page.goto(f"/web/clip.html?id={clip['id']}")  # the clip lists its jobs
    page.get_by_test_id("clip-job-list").locator("li", has_text=f"Job {job.json()['id']} probe").locator(
        ".badge.succeeded").wait_for()
    from server.db.models import Clip, Job
    from server.db.session import session_scope

    with session_scope() as session:  # a job of no clip: the clip's own list leaves it out
        elsewhere = Job(team_id=session.get(Clip, clip["id"]).team_id, kind="probe", state="succeeded", params={})
        session.add(elsewhere)
        session.flush()
        elsewhere_id = elsewhere.id
    page.get_by_role("link", name=re.compile("^(On the jobs page|All its jobs)…$")).click()
    page.locator(f"tr[data-job='{job.json()['id']}']").wait_for()
    assert "clip=" in page.url and page.locator(f"tr[data-job='{elsewhere_id}']").count() == 0
    page.get_by_role("button", name=f"clip {clip['id']} ×").click()  # every clip's jobs again
    page.locator(f"tr[data-job='{elsewhere_id}']").wait_for()
    assert "clip=" not in page.url


def test_jobs_page_builds_its_form_from_each_kinds_schema_and_submits(browser: object, service: Service,
                                                                     clip: dict) -> None:
    page = open_page(browser, service)
    page.goto(f"/web/clip.html?id={clip['id']}")
    page.get_by_test_id("clip-jobs").get_by_role("link", name="Pseudo-label…").click()
    page.wait_for_url(f"**/web/jobs.html?kind=pseudolabel&clip_id={clip['id']}")
    form = page.get_by_test_id("new-job")
    form.wait_for()
    assert page.get_by_test_id("job-kind").input_value() == "pseudolabel"
    assert form.get_by_label("clip_id").input_value() == str(clip["id"])  # prefilled from the link
    assert form.get_by_label("center").input_value() == "barycentre"  # the schema's default
    assert "street" in form.get_by_label("clip_id").inner_text()  # the clip offered by name
    page.get_by_test_id("job-kind").select_option("track")
    form.get_by_label("settings").fill("{alpha: 1")
    form.get_by_role("button", name="Submit job").click()
    page.get_by_test_id("error").filter(has_text="field 'settings': not JSON").wait_for()
    keep(page, "new-job")
    page.get_by_test_id("job-kind").select_option("probe")
    form.get_by_label("max_thumbnails").fill("2")
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    page.locator(".badge.succeeded").wait_for()
    job_id = int(page.url.rsplit("=", 1)[1])
    with api(service) as client:
        params = client.get(f"/v1/jobs/{job_id}").json()["params"]
    assert params == {"clip_id": clip["id"], "thumbnail_height": 64, "max_thumbnails": 2, "frame_delay_s": 0.0}
    page.get_by_role("link", name="Run again…").click()  # the same kind and parameters, to change and resubmit
    page.wait_for_url(f"**/web/jobs.html?from={job_id}")
    form.get_by_label("max_thumbnails").wait_for()
    assert page.get_by_test_id("job-kind").input_value() == "probe"
    assert form.get_by_label("max_thumbnails").input_value() == "2"
    assert form.get_by_label("clip_id").input_value() == str(clip["id"])


def test_jobs_page_submits_one_job_per_clip_and_a_train_jobs_labels_per_clip(browser: object, service: Service,
                                                                             clip: dict) -> None:
    from server.db.models import Clip, Job, TrackBox, TrackRun
    from server.db.session import session_scope

    with api(service) as client:
        avenue = client.post("/v1/clips", files={"file": ("avenue.zip", kitti_zip(frames=3), "application/zip")},
                             data={"name": "avenue"}).json()
    with session_scope() as session:  # a finished pseudo-label job of the clip: the train form offers its labels
        labels = Job(team_id=session.get(Clip, clip["id"]).team_id, kind="pseudolabel", state="succeeded", clip_id=clip["id"],
                     params={"feature": "sift", "center": "cuboid"}, result={"labels": 42})
        session.add(labels)
        session.flush()
        label_job = labels.id
    page = open_page(browser, service)
    page.goto("/web/clips.html")
    page.get_by_test_id("clip-jobs").get_by_role("link", name="Track all…").click()
    form = page.get_by_test_id("new-job")
    picker = form.get_by_label("clip_id")
    picker.wait_for()
    every = "s => s.options.length > 1 && [...s.options].every(o => o.selected)"
    assert page.get_by_test_id("job-kind").input_value() == "track" and picker.evaluate(every)
    page.get_by_test_id("job-kind").select_option("probe")
    assert not picker.evaluate(every)
    form.get_by_role("button", name="All clips").click()
    assert picker.evaluate(every)
    picker.select_option([str(clip["id"]), str(avenue["id"])])
    form.get_by_label("max_thumbnails").fill("1")
    form.get_by_role("button", name="Submit job").click()
    links = page.get_by_test_id("submitted").get_by_role("link")
    links.first.wait_for()
    assert links.count() == 2 and "Submitted 2 probe jobs" in page.get_by_test_id("submitted").inner_text()
    job_ids = [int(links.nth(i).get_attribute("href").rsplit("=", 1)[1]) for i in range(2)]
    for job_id in job_ids:
        page.locator(f"tr[data-job='{job_id}']").wait_for()  # the list shows the new jobs at once
    page.get_by_label("Kind", exact=True).select_option("pseudolabel")  # the list narrowed to a kind
    page.locator(f"tr[data-job='{job_ids[0]}']").wait_for(state="detached")
    assert page.locator(f"tr[data-job='{label_job}']").count() == 1
    page.get_by_label("Kind", exact=True).select_option("")
    with api(service) as client:
        probes = [client.get(f"/v1/jobs/{i}").json() for i in job_ids]
    assert sorted((j["clip_id"], j["params"]["max_thumbnails"]) for j in probes) == sorted(
        [(clip["id"], 1), (avenue["id"], 1)])

    page.get_by_test_id("job-kind").select_option("train")
    form.get_by_text("choose clips first").wait_for()
    form.get_by_label("clip_ids").select_option([str(clip["id"]), str(avenue["id"])])
    mine = form.get_by_label(f"labels of clip {clip['id']}")
    assert "42 labels" in mine.inner_text() and form.get_by_label(f"labels of clip {avenue['id']}").input_value() == ""
    mine.select_option(str(label_job))
    form.get_by_label("net").select_option("tiny")
    keep(page, "new-job-batch")
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    train_id = int(page.url.rsplit("=", 1)[1])
    with api(service) as client:
        params = client.get(f"/v1/jobs/{train_id}").json()["params"]
        client.delete(f"/v1/jobs/{train_id}")
    chosen = dict(zip(params["clip_ids"], params["pseudolabel_job_ids"], strict=True))
    assert chosen == {clip["id"]: label_job, avenue["id"]: None}
    page.goto(f"/web/jobs.html?from={train_id}")  # run again: each clip keeps its labels
    form.get_by_label(f"labels of clip {clip['id']}").wait_for()
    assert form.get_by_label(f"labels of clip {clip['id']}").input_value() == str(label_job)

    with session_scope() as session:  # a run to evaluate: one run_id, and the runs list left empty
        scored = TrackRun(team_id=session.get(Clip, clip["id"]).team_id, clip_id=clip["id"], source="upload")
        session.add(scored)
        session.flush()
        session.add(TrackBox(run_id=scored.id, frame=0, track_id=1, cls="Car", score=0.9, x1=1, y1=2, x2=30, y2=40))
        scored_id = scored.id
    page.goto(f"/web/jobs.html?kind=evaluate&run_id={scored_id}")
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    page.locator(".badge.succeeded").wait_for()
    with api(service) as client:
        evaluated = client.get(f"/v1/jobs/{int(page.url.rsplit('=', 1)[1])}").json()
    assert evaluated["params"]["run_id"] == scored_id and evaluated["params"]["run_ids"] is None


def test_jobs_page_cancels_a_running_job(browser: object, service: Service, clip: dict) -> None:
    with api(service) as client:
        job = client.post("/v1/jobs", json={"kind": "probe", "params": {"clip_id": clip["id"], "frame_delay_s": 5}})
        job_id = job.json()["id"]
        page = open_page(browser, service)
        page.on("dialog", lambda dialog: dialog.accept())
        page.goto("/web/jobs.html")
        row = page.locator(f"tr[data-job='{job_id}']")
        row.locator(".badge.running, .badge.queued").wait_for()
        row.get_by_test_id(f"cancel-{job_id}").click()
        row.locator(".badge.cancelled").wait_for()
        assert client.get(f"/v1/jobs/{job_id}").json()["state"] == "cancelled"
        more = [client.post("/v1/jobs", json={"kind": "probe", "params": {"clip_id": clip["id"], "frame_delay_s": 5}}).json()["id"]
                for _ in range(2)]
        page.reload()
        page.get_by_role("button", name="Cancel 2 unfinished").click()  # every unfinished job listed, at once
        for other_id in more:
            page.locator(f"tr[data-job='{other_id}'] .badge.cancelled").wait_for()
        assert {client.get(f"/v1/jobs/{i}").json()["state"] for i in more} == {"cancelled"}
    from server.db.models import Clip, Job
    from server.db.session import session_scope

    with session_scope() as session:  # a finished train job: its clips are a list, and all are shown
        trained = Job(team_id=session.get(Clip, clip["id"]).team_id, kind="train", state="succeeded",
                      params={"clip_ids": [clip["id"], clip["id"] + 1000]})
        session.add(trained)
        session.flush()
        trained_id = trained.id
    page.reload()
    clips_cell = page.locator(f"tr[data-job='{trained_id}'] td").nth(2)
    assert clips_cell.inner_text() == f"{clip['id']}, {clip['id'] + 1000}"
    keep(page, "jobs")


def test_another_team_sees_nothing(browser: object, service: Service, clip: dict) -> None:
    page = open_page(browser, service, service.other_key)
    page.goto("/web/clips.html")
    page.get_by_text("No clips yet").wait_for()
    page.goto(f"/web/clip.html?id={clip['id']}")
    assert "not found" in page.get_by_test_id("error").inner_text()
    with api(service, service.other_key) as client:
        assert client.get(f"/v1/viewer/clips/{clip['id']}/scene.viser").status_code == 404
    keep(page, "other-team")


def test_a_long_list_pages_and_its_zip_holds_every_page(browser: object, service: Service) -> None:
    from server.db.models import Clip, TrackRun
    from server.db.session import session_scope

    with api(service, service.other_key) as client:
        team_id = client.get("/v1/team").json()["id"]
    with session_scope() as session:
        clips = [Clip(team_id=team_id, name=f"drive {i:04d}", source_kind="video", status="ready") for i in range(1001)]
        session.add_all(clips)
        session.flush()
        oldest = clips[0].id  # older than the newest 1000, which the pickers list
        session.add_all(TrackRun(team_id=team_id, source="upload", config={}) for _ in range(1000))
        session.add(TrackRun(team_id=team_id, clip_id=oldest, source="upload", config={}))
    page = open_page(browser, service, service.other_key)
    page.goto("/web/runs.html")
    pager = page.get_by_test_id("pager")
    pager.filter(has_text="Showing runs 1–1000 of 1001, newest first; the zips hold every page's").wait_for()
    assert page.locator("tr[data-run]").count() == 1000
    pager.get_by_role("button", name="Older ›").click()
    pager.filter(has_text="Showing runs 1001–1001 of 1001, newest first").wait_for()
    assert page.locator("tr[data-run]").count() == 1 and "offset=1000" in page.url
    assert pager.get_by_role("button", name="Older ›").is_disabled()
    keep(page, "runs-older-page")
    page.reload()  # the address keeps the page
    pager.filter(has_text="Showing runs 1001–1001 of 1001, newest first").wait_for()
    pager.get_by_role("button", name="‹ Newer").click()
    pager.filter(has_text="Showing runs 1–1000").wait_for()
    with page.expect_download() as download:
        page.get_by_role("button", name="Tracks (MOT zip)").click()
    with zipfile.ZipFile(download.value.path()) as archive:
        assert len(json.loads(archive.read("runs.json"))) == 1001

    page.goto(f"/web/runs.html?clip={oldest}")  # a link to an old clip's runs keeps its filter
    page.locator("tr[data-run]").first.wait_for()
    assert page.get_by_label("Clip").input_value() == str(oldest) and page.locator("tr[data-run]").count() == 1
    page.goto(f"/web/jobs.html?kind=probe&clip_id={oldest}")  # and the job form still picks it
    picker = page.get_by_test_id("new-job").get_by_label("clip_id")
    picker.wait_for()
    assert picker.evaluate("s => [...s.selectedOptions].map(o => Number(o.value))") == [oldest]
    with session_scope() as session:
        session.query(TrackRun).filter(TrackRun.team_id == team_id).delete()
        session.query(Clip).filter(Clip.team_id == team_id).delete()


def test_clips_are_found_by_name_and_picked_by_a_find_box(browser: object, service: Service, clip: dict) -> None:
    with api(service) as client:
        harbour = {side: client.post("/v1/clips", files={"file": (f"{side}.zip", kitti_zip(frames=2), "application/zip")},
                                     data={"name": f"harbour-{side}"}).json()["id"] for side in ("east", "west")}
    page = open_page(browser, service)
    page.goto("/web/clips.html")
    page.locator(f"tr[data-clip='{clip['id']}']").wait_for()
    page.get_by_label("Find clips by name").fill("HARBOUR")
    page.locator(f"tr[data-clip='{clip['id']}']").wait_for(state="detached")
    assert sorted(int(r.get_attribute("data-clip")) for r in page.locator("tr[data-clip]").all()) == sorted(harbour.values())
    assert "q=HARBOUR" in page.url
    keep(page, "clips-found")
    page.get_by_label("Find clips by name").fill("harbour-nowhere")
    page.get_by_text("No clip's name holds “harbour-nowhere”.").wait_for()
    page.get_by_label("Find clips by name").fill("harbour")
    page.get_by_test_id("clip-jobs").get_by_role("link", name="Track these 2…").click()
    form = page.get_by_test_id("new-job")
    picker = form.get_by_label("clip_id")
    picker.wait_for()
    chosen = "s => [...s.selectedOptions].map(o => Number(o.value)).sort((a, b) => a - b)"
    assert picker.evaluate(chosen) == sorted(harbour.values())
    page.get_by_test_id("job-kind").select_option("probe")
    form.get_by_label("Find clips").fill("WEST")
    form.get_by_role("button", name="All 1 shown").click()
    assert picker.evaluate(chosen) == [harbour["west"]]
    assert form.get_by_test_id("chosen-clip_id").inner_text().startswith("1 of ")
    keep(page, "job-form-find")
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    page.locator(".badge.succeeded").wait_for()
    with api(service) as client:
        job = client.get(f"/v1/jobs/{int(page.url.rsplit('=', 1)[1])}").json()
        assert job["kind"] == "probe" and job["clip_id"] == harbour["west"]
        assert all(client.delete(f"/v1/clips/{i}").status_code == 204 for i in harbour.values())


def test_the_train_form_finds_a_clips_labels_past_the_newest_thousand(browser: object, service: Service) -> None:
    from server.db.models import Clip, Job
    from server.db.session import session_scope
    from server.jobs import new_job

    with api(service, service.other_key) as client:
        team_id = client.get("/v1/team").json()["id"]
    with session_scope() as session:
        old, busy = (Clip(team_id=team_id, name=n, source_kind="video", status="ready") for n in ("old", "busy"))
        session.add_all([old, busy])
        session.flush()

        def labelled(clip: Clip, labels: int) -> Job:
            job = new_job(session, team_id, "pseudolabel", {"clip_id": clip.id, "feature": "sift", "center": "cuboid"})
            job.state, job.result = "succeeded", {"labels": labels}
            session.flush()
            return job

        old_id, labelled_id = old.id, labelled(old, 7).id
        for _ in range(1000):  # newer
            labelled(busy, 1)
    page = open_page(browser, service, service.other_key)
    page.goto(f"/web/jobs.html?kind=train&clip_ids={old_id}")
    choice = page.get_by_test_id("new-job").get_by_label(f"labels of clip {old_id}")
    choice.locator(f"option[value='{labelled_id}']").wait_for(state="attached")  # asked for by itself
    assert "7 labels" in choice.inner_text()
    with session_scope() as session:
        session.query(Job).filter(Job.team_id == team_id).delete()
        session.query(Clip).filter(Clip.team_id == team_id).delete()


def test_live_3d_viewer_opens_from_the_clip_page(browser: object, service: Service, clip: dict) -> None:
    page = open_page(browser, service)
    page.goto(f"/web/clip.html?id={clip['id']}")
    with page.context.expect_page() as opened:
        page.get_by_role("button", name="Open 3D viewer").click()
    viewer = opened.value
    viewer.js_errors = []
    viewer.get_by_text("Selected track").wait_for()  # the timeline GUI arrived over the websocket
    viewer.get_by_text("Ground truth").first.wait_for()
    viewer.locator("canvas").first.wait_for()
    keep(viewer, "viewer-3d")


def runs_api_missing(service: Service, run: dict) -> bool:
    with api(service) as client:
        return client.get(f"/v1/runs/{run['id']}").status_code == 404


def test_run_page_shows_metrics_and_exports(browser: object, service: Service, run: dict) -> None:
    if runs_api_missing(service, run):
        pytest.skip("GET /v1/runs/{id} (the tracker's runs API) is not in this tree")
    page = open_page(browser, service)
    page.goto("/web/runs.html")
    row = page.locator(f"tr[data-run='{run['id']}']")
    row.wait_for()
    assert "71.0" in row.inner_text() and "80.0" in row.inner_text()  # HOTA and MOTA in percent
    clip_id = page.locator(f"tr[data-run='{run['id']}'] td").nth(1).inner_text()
    page.get_by_label("Clip").select_option(clip_id)  # narrowed to one clip, and the URL says so
    page.wait_for_url(f"**/web/runs.html?clip={clip_id}")
    shown = [int(r.get_attribute("data-run")) for r in page.locator("tr[data-run]").all()]
    assert run["id"] in shown
    with page.expect_download() as download:
        page.get_by_role("button", name="Tracks (MOT zip)").click()
    with zipfile.ZipFile(download.value.path()) as archive:  # the listed runs' tracks, a file each
        manifest = json.loads(archive.read("runs.json"))
        assert sorted(m["run_id"] for m in manifest) == sorted(shown)
        mine = next(m["file"] for m in manifest if m["run_id"] == run["id"])
        assert len(archive.read(mine).decode().splitlines()) == FRAMES
    keep(page, "runs")
    page.get_by_role("link", name="Evaluate together…").click()  # the evaluate form with the listed runs
    chosen = page.get_by_test_id("new-job").get_by_label("run_ids")
    chosen.wait_for()
    assert sorted(chosen.evaluate("s => [...s.selectedOptions].map(o => Number(o.value))")) == sorted(shown)
    from server.db.models import ModelVersion, TrackRun
    from server.db.session import session_scope

    with session_scope() as session:  # a model that tracked nothing: its runs are none, and nothing to export
        idle = ModelVersion(team_id=session.get(TrackRun, run["id"]).team_id, name="idle", checkpoint_key="none", config={})
        session.add(idle)
        session.flush()
        idle_id = idle.id
    page.goto(f"/web/runs.html?clip={clip_id}&model={idle_id}")
    page.get_by_text("No runs of this clip and model").wait_for()
    assert page.get_by_role("button", name="Tracks (MOT zip)").is_disabled()
    page.goto("/web/runs.html")
    row.click()
    page.get_by_test_id("metrics-table").first.wait_for()
    tables = page.get_by_test_id("metrics-table")
    assert tables.count() == 2
    assert "71.00" in tables.nth(0).inner_text() and "80.00" in tables.nth(0).inner_text()
    depth = tables.nth(1).inner_text()
    assert all(part in depth for part in ("all", "static", "moving")) and "0.050" in depth and "97.00" in depth
    charts = page.get_by_test_id("metrics-chart")
    # The wide tracking table takes the panel's whole width (its chart goes below), so that IDF1 is in view
    # rather than behind a scroll beside the chart.
    held, row, idf1_shown = tables.nth(0).locator("table").evaluate("""t => {
        const idf1 = [...t.querySelectorAll("th")].find((th) => th.textContent.startsWith("IDF1"));
        return [t.parentElement.clientWidth, t.closest(".row").clientWidth,
                idf1.getBoundingClientRect().right <= t.parentElement.getBoundingClientRect().right];
    }""")
    assert held == row and idf1_shown
    assert charts.nth(0).bounding_box()["y"] > tables.nth(0).locator("table").bounding_box()["y"]
    assert charts.nth(0).locator("rect").count() == 3  # HOTA, MOTA, IDF1
    assert charts.nth(1).locator("rect").count() == 3  # delta1 of all, static, moving
    with page.expect_download() as download:
        page.get_by_role("button", name="3D scene (HTML)").click()
    html = Path(download.value.path()).read_text(encoding="utf-8")
    assert "__VISER_EMBED_DATA__" in html
    keep(page, "run")


def test_a_run_renders_as_a_video_that_plays_on_the_job_page(browser: object, service: Service, run: dict) -> None:
    page = open_page(browser, service)
    page.goto(f"/web/run.html?id={run['id']}")
    page.get_by_role("link", name="Render video…").click()
    form = page.get_by_test_id("new-job")
    form.get_by_label("run_id").wait_for()
    assert page.get_by_test_id("job-kind").input_value() == "render"
    assert form.get_by_label("run_id").input_value() == str(run["id"])
    form.get_by_label("scale").fill("0.5")
    form.get_by_role("button", name="Submit job").click()
    page.wait_for_url("**/web/job.html?id=*")
    video = page.get_by_test_id("job-video")
    video.wait_for()
    page.wait_for_function("v => v.readyState >= 1 && v.duration > 0 && v.videoWidth === 160", arg=video.element_handle())
    assert f"run-{run['id']}.webm" in page.get_by_test_id("job-files").inner_text()
    assert not page.evaluate("() => [...document.querySelectorAll('main *')].some((e) => [...e.childNodes].some("
                             "(n) => n.nodeType === 3 && n.textContent === 'null'))")  # no part missing, as "null"
    with page.expect_download() as download:
        page.get_by_test_id("job-files").get_by_role("button", name="Download").click()
    assert Path(download.value.path()).read_bytes()[:4] == b"\x1a\x45\xdf\xa3"  # a WebM (Matroska) file
    keep(page, "job-render")
    job_id = int(page.url.rsplit("=", 1)[1])
    page.goto("/web/jobs.html")  # the jobs list says what the job worked on: the run
    assert page.locator(f"tr[data-job='{job_id}'] td").nth(2).inner_text() == f"run {run['id']}"


def test_models_page_lists_downloads_streams_with_and_deletes_a_model(browser: object, service: Service,
                                                                      tmp_path: Path) -> None:
    import torch

    from model.nets import NetConfig, P3DTrackModel, save_checkpoint

    torch.manual_seed(0)
    path = save_checkpoint(tmp_path / "tiny.pt", P3DTrackModel(NetConfig.tiny()))
    with api(service) as client, path.open("rb") as handle:
        uploaded = client.post("/v1/models", files={"file": ("tiny.pt", handle)}, data={"name": "uploaded tiny"})
    assert uploaded.status_code == 201, uploaded.text
    model_id = uploaded.json()["id"]
    page = open_page(browser, service)
    page.goto("/web/models.html")
    row = page.locator(f"tr[data-model='{model_id}']")
    row.wait_for()
    assert "uploaded tiny" in row.inner_text() and "uploaded" in row.locator("td").nth(8).inner_text()
    with page.expect_download() as download:
        row.get_by_test_id("checkpoint").click()
    assert Path(download.value.path()).read_bytes() == path.read_bytes()
    from server.db.models import Job, ModelVersion
    from server.db.session import session_scope
    from server.model_versions import log_key
    from server.storage import get_storage

    log = [{"stage": stage, "step": step, "total": scale / step, "lr": 1e-3, **({"3d": 2.0 / step} if stage == "3drl" else {})}
           for stage, scale in (("det", 8.0), ("3drl", 4.0)) for step in range(1, 61)]  # a trained model's log
    get_storage().put_bytes(log_key(model_id), "".join(json.dumps(r) + "\n" for r in log).encode())
    row.get_by_role("button", name="Curves").click()
    curves = page.locator(f"tr[data-curves='{model_id}'] [data-testid=curve]")
    curves.nth(1).wait_for()
    assert [curves.nth(i).get_attribute("data-stage") for i in range(2)] == ["det", "3drl"]
    assert curves.nth(1).locator("path[data-series]").count() == 2  # total and 3d; lr is no loss
    assert "det · 60 steps" in curves.nth(0).inner_text() and "total 0.13" in curves.nth(0).inner_text()
    keep(page, "models")
    with session_scope() as session:  # the train job that made it shows the same curves
        job = Job(team_id=session.get(ModelVersion, model_id).team_id, kind="train", state="succeeded",
                  params={"clip_ids": []}, result={"model_version_id": model_id})
        session.add(job)
        session.flush()
        job_id = job.id
    page.goto(f"/web/job.html?id={job_id}")
    page.get_by_test_id("training-curves").locator("[data-testid=curve]").nth(1).wait_for()
    keep(page, "job-train-curves")
    page.goto("/web/models.html")
    row.get_by_role("link", name="Stream").click()
    page.wait_for_url(f"**/web/stream.html?model={model_id}")
    page.locator(f"[data-testid=model-version] option[value='{model_id}']").wait_for(state="attached")
    assert page.get_by_test_id("model-version").input_value() == str(model_id)
    page.goto("/web/models.html")
    row.get_by_role("link", name="Track…").click()  # the new-job form, tracking with this model
    page.get_by_test_id("new-job").get_by_label("model_version_id").wait_for()
    assert page.get_by_test_id("new-job").get_by_label("model_version_id").input_value() == str(model_id)
    page.goto("/web/models.html")
    row.get_by_role("link", name="Runs").click()
    page.get_by_label("Model").filter(has=page.locator(f"option:checked[value='{model_id}']")).wait_for()
    page.goto("/web/models.html")
    page.once("dialog", lambda dialog: dialog.accept("harbour model"))
    row.get_by_test_id("rename").click()
    row.filter(has_text="harbour model").wait_for()
    page.on("dialog", lambda dialog: dialog.accept())
    row.get_by_test_id("delete").click()
    row.wait_for(state="detached")
    with api(service) as client:
        assert client.get(f"/v1/models/{model_id}").status_code == 404


def test_runs_and_clips_pages_delete_after_asking(browser: object, service: Service) -> None:
    from server.db.models import Clip, TrackBox, TrackRun
    from server.db.session import session_scope

    with api(service) as client:
        response = client.post("/v1/clips", files={"file": ("spare.zip", kitti_zip(), "application/zip")},
                               data={"name": "spare"})
    assert response.status_code == 201, response.text
    spare = response.json()
    with session_scope() as session:
        streamed = TrackRun(team_id=session.get(Clip, spare["id"]).team_id, clip_id=spare["id"], source="stream")
        session.add(streamed)
        session.flush()
        session.add(TrackBox(run_id=streamed.id, frame=0, track_id=1, cls="Car", score=0.9, x1=1, y1=2, x2=30, y2=40))
        run_id = streamed.id
    page = open_page(browser, service)
    answers = iter([False, True, True])  # the first confirmation is declined
    page.on("dialog", lambda dialog: dialog.accept() if next(answers) else dialog.dismiss())
    page.goto("/web/runs.html")
    listed = page.locator(f"tr[data-run='{run_id}']")
    listed.get_by_test_id("delete").click()
    page.wait_for_timeout(300)
    assert listed.count() == 1 and page.url.endswith("/web/runs.html")  # declined: nothing happened
    page.goto(f"/web/run.html?id={run_id}")
    page.get_by_test_id("delete").click()
    page.wait_for_url("**/web/runs.html")
    page.locator("main .panel").wait_for()  # the list, or "No runs yet"
    assert listed.count() == 0
    page.goto("/web/clips.html")
    page.locator(f"tr[data-clip='{spare['id']}']").get_by_test_id("delete").click()
    page.locator(f"tr[data-clip='{spare['id']}']").wait_for(state="detached")
    with api(service) as client:
        assert client.get(f"/v1/runs/{run_id}").status_code == 404
        assert client.get(f"/v1/clips/{spare['id']}").status_code == 404
    keep(page, "clips-after-delete")


def test_team_page_makes_a_labelled_key_shows_it_once_and_revokes_it(browser: object, service: Service, clip: dict) -> None:
    page = open_page(browser, service)
    dialogs: list[str] = []
    page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.accept()))
    page.goto("/web/team.html")
    own = page.locator("tr", has_text="this browser")
    own.wait_for()
    page.get_by_label("Key label").fill("station")
    page.get_by_role("button", name="Create key").click()
    key = page.get_by_test_id("new-key").locator("code").inner_text()
    assert key.startswith("p3d_") and "shown only this once" in page.get_by_test_id("new-key").inner_text()
    station = page.locator("tr", has_text="station")
    station.wait_for()
    assert key.split("_")[1] in station.inner_text() and key not in page.get_by_test_id("key-table").inner_text()
    keep(page, "team")
    station.get_by_test_id("revoke").click()
    page.locator("tr", has_text="station").filter(has_text="revoked").wait_for()
    with api(service, key) as client:
        assert client.get("/v1/team").status_code == 401
    own.get_by_test_id("revoke").click()  # the team's last active key: refused, and the page says why
    for _ in range(100):  # its confirmation, then the alert
        if len(dialogs) == 3:
            break
        page.wait_for_timeout(50)
    assert "This browser uses it" in dialogs[1] and "last active key" in dialogs[2]
    assert "revoked" not in own.inner_text()

    page.get_by_label("Key label").fill("wall screen")  # a read-only key: the pages browse with it, change nothing
    page.get_by_label("Read-only").check()
    page.get_by_role("button", name="Create key").click()
    page.locator("tr", has_text="wall screen").filter(has_text="read-only").wait_for()
    viewer = page.get_by_test_id("new-key").locator("code").inner_text()
    browsing = open_page(browser, service, viewer)  # it browses; what it may not do is hidden, not refused
    browsing.goto("/web/team.html")
    browsing.locator("tr", has_text="wall screen").filter(has_text="this browser").wait_for()
    assert browsing.get_by_test_id("read-only").is_visible()
    assert not browsing.get_by_label("Key label").is_visible() and not browsing.get_by_test_id("revoke").first.is_visible()
    keep(browsing, "team-read-only")
    browsing.goto("/web/clips.html")
    browsing.locator(f"tr[data-clip='{clip['id']}']").wait_for()
    assert not browsing.get_by_test_id("upload-file").is_visible() and not browsing.get_by_test_id("delete").first.is_visible()
    browsing.goto(f"/web/clip.html?id={clip['id']}")
    browsing.get_by_role("button", name="Open 3D viewer").first.wait_for()
    for hidden in ("Rename…", "Replace labels", "Replace detections"):
        assert not browsing.get_by_role("button", name=hidden).is_visible(), hidden
    assert not browsing.get_by_test_id("clip-jobs").is_visible()
    keep(browsing, "clip-read-only")
    browsing.goto("/web/jobs.html?kind=probe")
    browsing.get_by_role("heading", name="All jobs").wait_for()
    assert not browsing.get_by_test_id("new-job").is_visible()
    with api(service) as client:
        keys = client.get("/v1/team/keys").json()
        client.delete(f"/v1/team/keys/{next(k['id'] for k in keys if k['prefix'] == viewer.split('_')[1])}")


def test_team_page_adds_tests_and_deletes_a_webhook(browser: object, service: Service, webhook_receiver) -> None:
    page = open_page(browser, service)
    page.on("dialog", lambda dialog: dialog.accept())
    with webhook_receiver() as rx:
        page.goto("/web/team.html")
        page.get_by_label("Webhook URL").fill(f"{rx.url}/hook")
        page.get_by_label("job.cancelled").uncheck()
        page.get_by_role("button", name="Add webhook").click()
        secret = page.get_by_test_id("new-webhook").locator("code").inner_text()
        row = page.locator("tr", has_text=f"{rx.url}/hook")
        row.wait_for()
        assert "job.succeeded, job.failed" in row.inner_text() and "none yet" in row.inner_text()
        assert secret not in page.get_by_test_id("webhook-table").inner_text()
        row.get_by_role("button", name="Send test").click()
        row.get_by_test_id("last-delivery").filter(has_text="ping · 200").wait_for()
        assert rx.got[-1][0] == "/hook"
        keep(page, "team-webhooks")
        row.get_by_test_id("delete").click()
        row.wait_for(state="detached")
    with api(service) as client:
        assert client.get("/v1/team/webhooks").json() == []


def test_clip_page_draws_a_runs_boxes(browser: object, service: Service, clip: dict, run: dict) -> None:
    if runs_api_missing(service, run):
        pytest.skip("GET /v1/runs/{id}/tracks (the tracker's runs API) is not in this tree")
    page = open_page(browser, service)
    page.goto(f"/web/clip.html?id={clip['id']}&run={run['id']}")
    assert page.get_by_test_id("box-source").input_value() == str(run["id"])
    listed = page.get_by_test_id("clip-runs").locator("li", has_text=f"Run {run['id']}")
    assert "HOTA 71.0 · MOTA 80.0 · IDF1 77.0" in listed.inner_text()  # the clip's runs with their headline figures
    x1, y1, _x2, y2 = OBJECTS[0][2]
    color = track_colors(np.array([run["track_id"]]))[0].tolist()
    wait_for_pixel(page, x1, (y1 + y2) // 2, color)
    page.get_by_test_id("track-detail").filter(has_text="1 track —").wait_for()
    assert page.evaluate(EDGE_SHARE, [x1, y1 + 2, y2 - 2, color]) == 1.0  # a detection: a solid box
    page.locator("input[aria-label=Frame]").fill(str(FRAMES - 1))
    page.get_by_test_id("frame-counter").filter(has_text=f"{FRAMES} / {FRAMES}").wait_for()
    moved = x1 + round(OBJECTS[0][4] * 10 * (FRAMES - 1))
    page.wait_for_function(f"(a) => {{ const s = ({EDGE_SHARE})(a); return s > 0.3 && s < 0.8; }}",
                           arg=[moved, y1 + 2, y2 - 2, color])  # filled in a gap: a dashed box
    keep(page, "clip-run")


def test_job_page_tables_runs_scored_together(browser: object, service: Service, clip: dict) -> None:
    from server.db.models import Clip, Job
    from server.db.session import session_scope

    figures = {"HOTA": 0.7, "DetA": 0.7, "AssA": 0.7, "MOTA": 0.8, "IDF1": 0.75, "IDSW": 3, "depth_abs_rel": 0.08,
               "depth_delta1": 0.9, "depth_count": 40}
    with session_scope() as session:  # the result an evaluate job with run_ids stores
        job = Job(team_id=session.get(Clip, clip["id"]).team_id, kind="evaluate", state="succeeded", params={"run_ids": [7, 8]},
                  result={"run_ids": [7, 8], **figures, "MOTA": 0.85, "combined": {"tracking": {}, "depth": {}},
                          "runs": {"7": figures, "8": {**figures, "MOTA": 0.9}}})
        session.add(job)
        session.flush()
        job_id = job.id
    page = open_page(browser, service)
    page.goto(f"/web/job.html?id={job_id}")
    table = page.get_by_test_id("metrics-table")
    table.wait_for()
    rows = [r.inner_text().split("\t")[:5] for r in table.locator("tbody tr").all()]
    assert rows == [["run 7", "70.00", "70.00", "70.00", "80.00"], ["run 8", "70.00", "70.00", "70.00", "90.00"],
                    ["COMBINED", "70.00", "70.00", "70.00", "85.00"]]
    keep(page, "job-scored-together")


def test_failed_job_shows_its_error(browser: object, service: Service) -> None:
    images = io.BytesIO()
    with zipfile.ZipFile(images, "w") as archive:
        for f in range(2):
            _, png = cv2.imencode(".png", np.full((48, 64, 3), 40 * f, np.uint8))
            archive.writestr(f"{f:06d}.png", png.tobytes())
    with api(service) as client:
        bare = client.post("/v1/clips", files={"file": ("bare.zip", images.getvalue(), "application/zip")}).json()
        job = client.post("/v1/jobs", json={"kind": "pseudolabel", "params": {"clip_id": bare["id"]}}).json()
    page = open_page(browser, service)
    page.goto("/web/jobs.html")
    row = page.locator(f"tr[data-job='{job['id']}']")
    row.locator(".badge.failed").wait_for()
    assert "no 2D boxes" in row.inner_text()
    row.click()
    error = page.get_by_test_id("job-error")
    error.wait_for()
    assert f"clip {bare['id']} has no 2D boxes with track ids" in error.inner_text()
    keep(page, "job-failed")


def test_clip_page_shows_where_an_evaluated_run_errs(browser: object, service: Service) -> None:
    """A run that misses the car once, switches its id and adds a box on nothing: after an evaluate job the
    clip page counts those errors, draws them and steps from one to the next."""
    from server.db.models import TrackBox, TrackRun
    from server.db.session import session_scope

    with api(service, service.other_key) as client:
        made = client.post("/v1/clips", files={"file": ("errs.zip", kitti_zip(), "application/zip")}, data={"name": "errs"})
        assert made.status_code == 201, made.text
        clip = made.json()
        car = [b for b in client.get(f"/v1/clips/{clip['id']}/annotations").json() if b["cls"] == "Car"]
        team_id = client.get("/v1/team").json()["id"]
    with session_scope() as session:
        run = TrackRun(team_id=team_id, clip_id=clip["id"], source="upload", config={})
        session.add(run)
        session.flush()
        session.add_all(TrackBox(run_id=run.id, frame=b["frame"], track_id=5 if b["frame"] < 4 else 6, cls="Car", score=0.9,
                                 x1=b["x1"], y1=b["y1"], x2=b["x2"], y2=b["y2"]) for b in car if b["frame"] != 2)
        session.add(TrackBox(run_id=run.id, frame=6, track_id=9, cls="Car", score=0.8, x1=250, y1=20, x2=300, y2=70))
        run_id = run.id
    with api(service, service.other_key) as client:
        job = client.post("/v1/jobs", json={"kind": "evaluate", "params": {"run_id": run_id}}).json()
        for _ in range(600):
            if client.get(f"/v1/jobs/{job['id']}").json()["state"] in ("succeeded", "failed"):
                break
            time.sleep(0.1)
        assert client.get(f"/v1/jobs/{job['id']}").json()["state"] == "succeeded"
    page = open_page(browser, service, service.other_key)
    page.goto(f"/web/clip.html?id={clip['id']}&run={run_id}")
    page.get_by_test_id("frame-counter").filter(has_text=f"1 / {FRAMES}").wait_for()  # loaded: the first frame shown
    counts = page.get_by_test_id("error-counts")
    assert counts.inner_text() == "1 missed · 1 false positive · 1 ID switch in 3 frames"
    errors = page.get_by_test_id("run-errors")
    for frame in (3, 5, 7):  # 1-based, as the counter shows them: the miss, the switch, the false positive
        errors.get_by_role("button", name="Next error ›").click()
        page.get_by_test_id("frame-counter").filter(has_text=f"{frame} / ").wait_for()
        if frame == 3:
            wait_for_pixel(page, int(car[2]["x1"]) - 1, int(car[2]["y2"]) + 5, [220, 38, 38])  # the missed box's red label
            keep(page, "clip-run-errors")
    errors.get_by_role("button", name="‹ Previous error").click()
    page.get_by_test_id("frame-counter").filter(has_text="5 / ").wait_for()
    page.goto(f"/web/run.html?id={run_id}")  # the run page counts them and links to them
    assert page.get_by_test_id("run-error-counts").inner_text() == "1 FN · 1 FP · 1 IDSW (see them)"

    page.on("dialog", lambda dialog: dialog.accept())  # then the reviewer corrects the tracks and keeps them as labels
    page.goto(f"/web/clip.html?id={clip['id']}&run={run_id}")
    canvas, edits = page.get_by_test_id("frame-canvas"), page.get_by_test_id("run-edits")
    page.get_by_test_id("frame-counter").filter(has_text=f"1 / {FRAMES}").wait_for()  # loaded: the first frame shown
    edits.get_by_role("button", name="Edit a copy").click()  # the tracker's run stays as it is
    page.wait_for_url(re.compile(rf"run=(?!{run_id}\b)\d+"))
    original, run_id = run_id, int(re.search(r"run=(\d+)", page.url).group(1))
    page.get_by_test_id("frame-counter").filter(has_text=f"1 / {FRAMES}").wait_for()

    def choose(frame: int, x: float, y: float) -> None:
        page.locator("input[aria-label=Frame]").fill(str(frame))
        page.get_by_test_id("frame-counter").filter(has_text=f"{frame + 1} / ").wait_for()
        scale = canvas.bounding_box()["width"] / WIDTH
        canvas.click(position={"x": x * scale, "y": y * scale})

    box = car[4]
    choose(4, (box["x1"] + box["x2"]) / 2, (box["y1"] + box["y2"]) / 2)
    edits.get_by_test_id("chosen-track").filter(has_text="Track #6 (Car)").wait_for()
    edits.get_by_label("Merge into").select_option("5")
    edits.get_by_role("button", name="Merge into").click()
    page.get_by_test_id("track-detail").filter(has_text="2 tracks").wait_for()  # 5 and the false one, 9
    page.get_by_test_id("run-errors").filter(has_text="once it is evaluated").wait_for()
    choose(6, 275, 45)
    edits.get_by_test_id("chosen-track").filter(has_text="Track #9").wait_for()
    keep(page, "clip-run-edits")
    edits.get_by_role("button", name="Delete track").click()
    page.get_by_test_id("track-detail").filter(has_text="1 track").wait_for()
    edits.get_by_role("button", name="Use as the clip's labels").click()
    page.get_by_role("option", name="Ground truth (7 boxes)").wait_for(state="attached")
    with api(service, service.other_key) as client:
        labels = client.get(f"/v1/clips/{clip['id']}/annotations").json()
        assert sorted(b["frame"] for b in labels) == [0, 1, 3, 4, 5, 6, 7] and {b["track_id"] for b in labels} == {5}
        assert [e["op"] for e in client.get(f"/v1/runs/{run_id}").json()["config"]["edits"]] == ["merge", "delete"]
        assert len(client.get(f"/v1/runs/{original}/tracks").json()) == 8  # the copy's source: untouched
    page.goto(f"/web/run.html?id={run_id}")  # the run page and the list tell the corrected copy from the original
    assert page.get_by_test_id("run-origin").inner_text() == f" (copy of run {original} · 2 edits)"
    page.goto(f"/web/runs.html?clip={clip['id']}")
    page.locator(f"tr[data-run='{run_id}']").get_by_test_id("run-origin").filter(has_text="copy of run").wait_for()
    assert page.locator(f"tr[data-run='{original}']").get_by_test_id("run-origin").count() == 0
    keep(page, "runs-copy")
    with api(service, service.other_key) as client:
        assert client.delete(f"/v1/runs/{run_id}").status_code == 204
        assert client.delete(f"/v1/runs/{original}").status_code == 204
        assert client.delete(f"/v1/clips/{clip['id']}").status_code == 204
