"""``GET /viewer`` in headless Chromium against a real ``cgahand serve``: a recorded
sequence replayed and drawn (the canvas, read back as pixels: the hand is drawn, red
where its segments touch the rod and nowhere else), the panel's text, the timeline;
and a live session watched while the test sends it frames over HTTP."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from api_support import ROOT
from browser_support import offline_page, web_server
from PIL import Image

pytestmark = pytest.mark.slow

SEQUENCE = ROOT / "examples" / "sequences" / "hold-rod.jsonl"
_KEY = "k-viewer"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with web_server(tmp_path_factory.mktemp("viewer"), _KEY, "viewer.js") as base:
        yield base


def phases() -> dict[str, list[int]]:
    header = json.loads(SEQUENCE.read_text().splitlines()[0])
    return header["recording"]["phases"]


def canvas_pixels(page) -> np.ndarray:
    """The canvas as drawn, ``(H, W, 3)`` uint8 (a screenshot of its element)."""
    shot = page.locator("#view").screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))


def red(pixels: np.ndarray) -> np.ndarray:
    """Where the touching colour is (lit or shaded: red dominates by far)."""
    p = pixels.astype(int)
    return (p[..., 0] > 120) & (p[..., 0] > 2.5 * p[..., 1]) & (p[..., 0] > 2.5 * p[..., 2])


def skin(pixels: np.ndarray) -> np.ndarray:
    """Where the skin colour is: warm, red over green over blue."""
    p = pixels.astype(int)
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    return (r > 90) & (r > g + 12) & (g > b + 5) & ~red(pixels)


def panel(page) -> dict[str, str]:
    ids = ("state", "frame", "gesture", "mismatches", "rules", "reasons", "contacts",
           "timings", "events", "status")  # fmt: skip
    return {i: page.locator(f"#{i}").inner_text() for i in ids}


def open_recording(page, server: str) -> None:
    page.goto(f"{server}/viewer?api_key={_KEY}")
    page.locator("#recording").set_input_files(str(SEQUENCE))
    page.wait_for_function("window.cgahandViewer.ready || window.cgahandViewer.error",
                           timeout=60_000)  # fmt: skip
    assert page.evaluate("window.cgahandViewer.error") is None


def show(page, frame: int) -> None:
    page.evaluate("(i) => window.cgahandViewer.show(i)", frame)
    page.wait_for_function("(i) => window.cgahandViewer.shown === i", arg=frame)


def test_a_recording_is_drawn_red_where_the_hand_touches(server):
    frames = len(SEQUENCE.read_text().splitlines()) - 1
    hold = phases()["hold"]
    with offline_page() as (page, seen):
        open_recording(page, server)
        assert page.evaluate("window.cgahandViewer.frames") == frames
        # before the hand reaches the rod: a hand, no red
        show(page, 0)
        before = canvas_pixels(page)
        text = panel(page)
        assert text["state"] == "free" and text["frame"].startswith("frame 0")
        assert text["contacts"] == ""
        # held: red where the fingers touch, the panel says why it is a grasp
        show(page, hold[0] + 10)
        held = canvas_pixels(page)
        text = panel(page)
        contacts = page.evaluate("window.cgahandViewer.result.contacts")
        drawn_at = [page.evaluate("(p) => window.cgahandViewer.project(p)", c["point"])
                    for c in contacts]  # fmt: skip
    assert seen.external == [] and seen.errors == []
    area = before.shape[0] * before.shape[1]
    assert skin(before).sum() > 0.01 * area, "the hand is not drawn"
    assert red(before).sum() == 0
    assert skin(held).sum() > 0.01 * area
    assert red(held).sum() > 0.0005 * area, "no red where the hand touches the rod"
    # red around the contacts: most contact points have red within 15 px on screen (a
    # contact on the far side of the hand can be hidden behind it)
    ys, xs = np.nonzero(red(held))
    near = [np.hypot(xs - x, ys - y).min() <= 15 for x, y in drawn_at]
    assert len(contacts) >= 3 and sum(near) >= (len(near) + 1) // 2, (drawn_at, near)
    # and red nowhere else: every red pixel on a touching segment, within a phalanx's
    # length on screen (about 100 px here) of its contact
    far = np.min([np.hypot(xs - x, ys - y) for x, y in drawn_at], axis=0)
    assert far.max() <= 120, far.max()
    assert text["state"] == "manipulating"
    assert text["gesture"] in ("grasp", "hold")
    assert "✓ gesture recognized" in text["rules"] and "✗" not in text["rules"]
    assert "thumb-DP on" in text["contacts"] and "mm deep" in text["contacts"]
    assert "grasp_start" in text["events"]
    assert "skinning" in text["timings"] and "collision" in text["timings"]
    assert f"{frames} frames" in text["status"]


def test_the_timeline_scrubs_and_marks_the_events(server):
    with offline_page() as (page, seen):
        open_recording(page, server)
        timeline = page.locator("#timeline")
        frames = page.evaluate("window.cgahandViewer.frames")
        assert timeline.get_attribute("max") == str(frames - 1)
        marks = page.locator("#marks .mark")
        titles = [marks.nth(i).get_attribute("title") for i in range(marks.count())]
        timeline.fill(str(phases()["after"][0] + 5))  # a range input takes fill()
        page.wait_for_function("window.cgahandViewer.shown > 200")
        text = panel(page)
    assert seen.errors == []
    assert any("grasp_start" in t for t in titles) and any("release" in t for t in titles)
    assert text["state"] in ("released", "free")
    assert "release" in text["events"]


def test_a_live_session_is_watched(server):
    import httpx

    from api.schemas.frames import EXAMPLE_FRAME, EXAMPLE_OBJECTS

    headers = {"X-API-Key": _KEY}
    with httpx.Client(base_url=server, headers=headers, timeout=30) as http:
        sid = http.post("/v1/sessions", json={"objects": EXAMPLE_OBJECTS}).json()["session_id"]
        with offline_page() as (page, seen):
            page.goto(f"{server}/viewer?api_key={_KEY}&session={sid}")
            page.wait_for_function(
                "document.getElementById('status').textContent.startsWith('watching session')"
                " && !document.getElementById('status').textContent.includes('waiting')",
                timeout=30_000,
            )
            assert http.post(f"/v1/sessions/{sid}/frames", json=EXAMPLE_FRAME).status_code == 200
            page.wait_for_function("window.cgahandViewer.ready", timeout=30_000)
            pixels = canvas_pixels(page)
            text = panel(page)
    assert seen.errors == []
    assert text["frame"].startswith("frame 0")
    assert text["state"] in ("free", "manipulating") and text["gesture"] == "grasp"
    area = pixels.shape[0] * pixels.shape[1]
    assert skin(pixels).sum() > 0.01 * area and red(pixels).sum() > 0
