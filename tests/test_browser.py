"""The page in a real browser: Debian's Chromium (``/usr/bin/chromium``, installed by ``.ci/run``),
driven by Playwright, against the real server (conftest's `server`). Without Chromium these tests
skip, unless ``JAXTALK_REQUIRE_BROWSER=1`` (set by CI), where they fail instead."""

import itertools
import os
import shutil

import numpy as np
import pytest

CHROMIUM = os.environ.get("JAXTALK_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
if not CHROMIUM:
    if os.environ.get("JAXTALK_REQUIRE_BROWSER") == "1":
        raise RuntimeError("JAXTALK_REQUIRE_BROWSER=1 but no chromium on the PATH (apt-get install chromium)")
    pytest.skip("no Chromium on the PATH (apt-get install chromium chromium-driver)", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api")

# Chromium as the probe of this machine's kind starts it: headless, no sandbox (root in CI), and no
# background networking (the network is closed); audio may start without a gesture.
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--autoplay-policy=no-user-gesture-required"]  # fmt: skip


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, server):
    """A fresh page of the server's site; any JS error or console error on it fails the test."""
    url, _ = server
    context = browser.new_context(viewport={"width": 1000, "height": 950})
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(f"page error: {e}"))
    pg.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    pg.goto(f"{url}/")
    pg.wait_for_function("window.jaxtalk && window.jaxtalk.state === 'ready'", timeout=30_000)
    pg.js_errors = errors  # a test that expects one takes it out
    yield pg
    context.close()
    assert not errors, errors


def _image(png: bytes) -> np.ndarray:
    import imageio.v3 as iio

    return iio.imread(png)[..., :3].astype(np.float64)


def test_speak_plays_the_stream_with_its_timeline(page, tmp_path):
    sentence = "Bob bought a big map of the old town for his trip."
    page.fill("#text", sentence)
    page.select_option("#motion", "still")  # the head keeps still: the screenshots compare the mouth
    page.uncheck("#blinks")
    page.click("#speak")
    page.wait_for_function("window.jaxtalk.state === 'playing'", timeout=30_000)
    video = page.locator("#video")
    shots = []
    for t in (0.45, 0.85, 1.25, 1.65):
        page.wait_for_function(f"document.getElementById('video').currentTime > {t}", timeout=15_000)
        shots.append(_image(video.screenshot()))
    page.wait_for_function("window.jaxtalk.state === 'ended'", timeout=30_000)
    page.screenshot(path=str(tmp_path / "page.png"))
    h, w = shots[0].shape[:2]
    # the GRID head's mouth is in the lower middle of its frame, its eyes in the upper third, and
    # the player's controls may cover the bottom sixth
    mouth = (slice(int(0.60 * h), int(0.80 * h)), slice(int(0.33 * w), int(0.67 * w)))
    eyes = (slice(int(0.25 * h), int(0.40 * h)), slice(int(0.20 * w), int(0.80 * w)))
    mouth_change = max(np.abs(a[mouth] - b[mouth]).mean() for a, b in itertools.pairwise(shots))
    eyes_change = max(np.abs(a[eyes] - b[eyes]).mean() for a, b in itertools.pairwise(shots))
    # the samples are whole frames of the recording, so the eyes differ a little from one to the next
    assert mouth_change > 5.0 and mouth_change > 1.3 * eyes_change, (mouth_change, eyes_change)

    timeline = page.evaluate("window.jaxtalk.timeline")
    shown = page.locator("#phones-track .seg").all_inner_texts()
    assert shown == [p["phone"] for p in timeline["phones"]]
    assert {"B", "AA", "M", "P"} <= set(shown)  # Bob, map, trip
    assert page.locator("#words-track .seg").all_inner_texts()[:2] == ["Bob", "bought"]
    box = page.locator("#timeline").bounding_box()
    assert box["width"] > 500 and box["height"] > 60 and box["y"] < 950
    track = _image(page.locator("#phones-track").screenshot())
    assert track.std() > 10  # drawn: labelled boxes, not an empty strip

    stats = page.evaluate("window.jaxtalk.stats")
    assert stats["firstFrameMs"] < stats["completeMs"]  # it played before the last bytes came
    sync = stats["sync"]
    assert sync["frames"] > 40 and abs(sync["meanMs"]) < 20 and sync["p95AbsMs"] < 45, sync
    assert page.locator("#stats").inner_text().count("A/V offset") == 1


def test_the_video_can_be_downloaded(page, tmp_path):
    from jaxtalk.render import is_complete

    page.fill("#text", "Five small fish.")
    page.click("#speak")
    page.wait_for_function(
        "!document.getElementById('download').classList.contains('disabled')", timeout=30_000
    )
    with page.expect_download() as info:
        page.click("#download")
    path = tmp_path / "download.mp4"
    info.value.save_as(path)
    assert info.value.suggested_filename == "jaxtalk.mp4" and is_complete(path)


@pytest.mark.parametrize(
    ("setup", "field", "says"),
    [
        (lambda pg: pg.fill("#text", "   "), "text", "expected something to say"),
        (lambda pg: pg.fill("#text", "x" * 299 + " y"), "text", "at most 300 characters"),
    ],
)
def test_bad_input_shows_the_error(page, setup, field, says):
    page.evaluate("document.getElementById('text').removeAttribute('maxlength')")  # let the server judge
    setup(page)
    page.click("#speak")
    page.wait_for_function("window.jaxtalk.state === 'error'", timeout=30_000)
    error = page.locator("#error")
    assert error.is_visible() and says in error.inner_text()
    assert "invalid" in page.locator(f"[name={field}]").get_attribute("class")
    assert not page.locator("#speak").is_disabled()  # the user can try again
    # Chromium logs the refused request itself; that one is expected, nothing else is
    expected = (
        "console error: Failed to load resource: the server responded with a status of 400 (Bad Request)"
    )
    assert page.js_errors.count(expected) == 1
    page.js_errors.remove(expected)
