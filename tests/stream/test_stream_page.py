"""The live-stream page in a real headless Chromium against the real service: its fake webcam, and a
local video file."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from server.db.models import TrackBox, TrackRun
from server.db.session import session_scope

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts" / "stream"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
        "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream", "--autoplay-policy=no-user-gesture-required"]

if not CHROMIUM.exists():
    pytest.skip("Debian's chromium is not installed (make browser)", allow_module_level=True)


@pytest.fixture
def page(service, model_version) -> Iterator[object]:
    """The page with the team's key, its model version and thresholds a random-weight model passes."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        context = browser.new_context(base_url=service.url.replace("ws://", "http://"))
        context.set_default_timeout(60_000)
        context.add_init_script(f"localStorage.setItem('p3dtrack.apiKey', {service.key!r});")
        page = context.new_page()
        page.js_errors = []
        page.on("pageerror", lambda error: page.js_errors.append(str(error)))
        page.goto("/web/stream.html")
        page.get_by_test_id("model-version").select_option(str(model_version))  # the team's models, listed
        page.get_by_test_id("max-width").fill("160")  # a tiny model on a shared CPU: keep frames small
        page.get_by_test_id("low-score").fill("0.02")  # random weights score low: let them start tracks
        page.get_by_test_id("high-score").fill("0.05")
        yield page
        browser.close()


def _finish(page: object, name: str) -> int:
    """Wait for the `ended` answer; keep a screenshot; return the number of answered frames."""
    page.get_by_text("Ended:").wait_for()
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)
    assert page.get_by_test_id("error").count() == 0, page.get_by_test_id("stream-status").inner_text()
    assert page.get_by_test_id("stat-dropped").inner_text() == "0", "the page keeps queue_size in flight"
    assert not page.js_errors, page.js_errors
    return int(page.get_by_test_id("stat-frames").inner_text())


def test_the_page_streams_the_webcam_draws_tracks_and_saves_a_run(page, service, model_version) -> None:
    presets = page.get_by_test_id("preset").locator("option").all_inner_texts()
    assert presets == ["default", "kitti", "kitti-mono"] and page.get_by_test_id("preset").input_value() == "default"
    page.get_by_test_id("preset").select_option("kitti-mono")  # the protocol's presets, listed
    page.get_by_test_id("save-run").check()
    page.get_by_test_id("webcam").click()
    page.wait_for_function("document.querySelector('[data-testid=error]') || "
                           "Number(document.querySelector('[data-testid=stat-frames]')?.textContent) >= 3")
    assert page.get_by_test_id("error").count() == 0, page.get_by_test_id("stream-status").inner_text()
    page.get_by_test_id("stop").click()
    assert _finish(page, "webcam") >= 3
    width, height, lit = page.evaluate("""() => {
        const c = document.querySelector('[data-testid=stream-canvas]');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let lit = 0; for (let i = 0; i < d.length; i += 4) lit += d[i] + d[i + 1] + d[i + 2] > 0;
        return [c.width, c.height, lit];
    }""")
    assert (width, height) == (160, 120) and lit > width * height // 2, "the answered frames are drawn"
    run_id = int(page.get_by_test_id("run-link").inner_text().split()[-1])
    with session_scope() as session:
        run = session.get(TrackRun, run_id)
        assert run.source == "stream" and run.team_id == service.team_id and run.model_version_id == model_version
        assert run.config["preset"] == "kitti-mono"
        assert session.query(TrackBox).filter_by(run_id=run_id).count() > 0


def test_the_page_streams_a_local_video_file_to_its_end(page, tmp_path) -> None:
    video = tmp_path / "clip.webm"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"VP80"), 10, (160, 120))
    for f in range(10):
        image = np.full((120, 160, 3), 60, np.uint8)
        cv2.rectangle(image, (10 + 6 * f, 30), (50 + 6 * f, 90), (40, 40, 220), -1)
        writer.write(image)
    writer.release()
    page.get_by_test_id("video-file").set_input_files(str(video))
    assert _finish(page, "video-file") >= 1
