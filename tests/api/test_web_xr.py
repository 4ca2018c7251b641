"""A WebXR page in headless Chromium, with IWER (Meta's WebXR emulation runtime, an
npm devDependency of web/) providing an emulated Quest 3 with hand tracking: the page
enters an immersive session and streams the right hand with cgahand-client to a real
``cgahand serve``; the test reads what the page received.

The page is the server's own ``/healthz`` document (so that the page, its fetches and
its WebSocket share the server's origin) with the test's module script added; IWER's
ES build is handed to it from ``web/node_modules`` by the test (the service never
serves it)."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest
from api_support import ROOT, free_port, serve, stop, wait_ready
from browser_support import offline_page

from api import webassets

pytestmark = pytest.mark.slow

IWER = ROOT / "web" / "node_modules" / "iwer" / "build" / "iwer.module.js"
_KEY = "k-xr"

_MODULE = """
import { XRDevice, metaQuest3 } from "/__test__/iwer.module.js";
import { CgahandClient } from "/static/cgahand-client.js";
const device = new XRDevice(metaQuest3);
device.installRuntime({ forceInstall: true });  // over Chromium's own navigator.xr
device.primaryInputMode = "hand";
window.runXR = async ({ apiKey, frames, pinchAt }) => {
  const results = [], errors = [];
  const client = await CgahandClient.connect(location.origin, {
    session: { handedness: "right", objects: [] }, apiKey,
    onResult: (r) => results.push(r), onError: (e) => errors.push(e),
  });
  const gl = document.createElement("canvas").getContext("webgl2", { xrCompatible: true });
  const session = await navigator.xr.requestSession("immersive-vr", {
    requiredFeatures: ["hand-tracking"],
  });
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
  const space = await session.requestReferenceSpace("local");
  let n = 0, read = 0;
  await new Promise((resolve) => {
    session.requestAnimationFrame(function onFrame(time, frame) {
      n += 1;
      if (n === pinchAt) device.hands.right.poseId = "pinch";
      for (const source of session.inputSources) {
        if (source.hand && source.handedness === "right"
            && client.sendHand(frame, space, source.hand, source.handedness)) read += 1;
      }
      if (n >= frames) resolve(); else session.requestAnimationFrame(onFrame);
    });
  });
  const start = performance.now();
  while (client.inFlight > 0 && performance.now() - start < 20000) {
    await new Promise((r) => setTimeout(r, 20));
  }
  await session.end();
  client.close();
  return {
    read, stats: client.stats, errors,
    results: results.map((r) => ({
      frame: r.frame, state: r.hand_state, gesture: r.gesture.label,
      input: r.tracking && r.tracking.input, layout: r.tracking && r.tracking.layout,
    })),
  };
};
window.cgahandReady = true;
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not (webassets.is_built() and webassets.asset("cgahand-client.js") and IWER.is_file()):
        if shutil.which("npm") is None:
            pytest.skip("npm is not installed, so web/ is not built (make web)")
        pytest.fail("web/ is not built (or its node_modules lacks iwer): run `make web`")
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = serve(Path(tmp_path_factory.mktemp("xr")), port, CGAHAND_API_KEY=_KEY)
    try:
        wait_ready(proc, base)
        yield base
    finally:
        stop(proc)


def test_iwer_hands_stream_through_the_client(server):
    frames, pinch_at = 60, 30
    with offline_page() as (page, seen):
        page.route(
            f"{server}/__test__/iwer.module.js",
            lambda r: r.fulfill(path=str(IWER), content_type="text/javascript"),
        )
        page.goto(f"{server}/healthz")
        page.add_script_tag(type="module", content=_MODULE)
        page.wait_for_function("window.cgahandReady === true", timeout=30_000)
        out = page.evaluate("runXR", {"apiKey": _KEY, "frames": frames, "pinchAt": pinch_at})
    assert seen.external == [] and seen.errors == []
    stats, results = out["stats"], out["results"]
    # the emulated hand was read every frame; each frame sent was validated
    assert out["read"] == frames
    assert out["errors"] == [] and stats["errors"] == 0
    assert stats["sent"] + stats["dropped"] == frames and stats["sent"] >= frames // 2
    assert stats["results"] == stats["sent"] == len(results)
    assert [r["frame"] for r in results] == sorted(r["frame"] for r in results)
    assert {(r["input"], r["layout"]) for r in results} == {("joints", "webxr")}
    # nothing to hold: the hand stays free; IWER's pinch pose is recognised as one
    assert {r["state"] for r in results} == {"free"}
    gestures = [r["gesture"] for r in results]
    assert gestures[0] != "pinch" and gestures[-1] == "pinch", Counter(gestures)
