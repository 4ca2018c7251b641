"""A WebXR page in headless Chromium, with IWER (Meta's WebXR emulation runtime, an
npm devDependency of web/) providing an emulated Quest 3 with hand tracking: the page
enters an immersive session and streams the right hand with cgahand-client to a real
``cgahand serve``; the tests read what the page received.

The page is the server's own ``/healthz`` document (so that the page, its fetches and
its WebSocket share the server's origin) with the test's module script added; IWER's
ES build is handed to it from ``web/node_modules`` by the test (the service never
serves it).

Both tests drive the emulated hand with the same page code: a list of steps, one per
animation frame, each applied before its frame starts: ``pose`` (an IWER hand pose id)
and ``pinch`` (IWER's pinch value, from the pose, 0, to its pinch pose, 1) keep their
value until a step changes them; ``offset`` moves the hand from where IWER puts it
(metres, along the ``local`` space's axes; none when left out). Each result the page
received comes back with the index of its step."""

from __future__ import annotations

from collections import Counter

import httpx
import numpy as np
import pytest
from api_support import ROOT
from browser_support import offline_page, web_server
from numpy.testing import assert_allclose

pytestmark = pytest.mark.slow

IWER = ROOT / "web" / "node_modules" / "iwer" / "build" / "iwer.module.js"
_KEY = "k-xr"

_MODULE = """
import { XRDevice, metaQuest3 } from "/__test__/iwer.module.js";
import { CgahandClient, readHand } from "/static/cgahand-client.js";
const device = new XRDevice(metaQuest3);
device.installRuntime({ forceInstall: true });  // over Chromium's own navigator.xr
device.primaryInputMode = "hand";
const hand = device.hands.right;
const start = hand.position.clone();

function apply(step) {
  if (step.pose !== undefined) hand.poseId = step.pose;
  if (step.pinch !== undefined) hand.updatePinchValue(step.pinch);
  const [dx, dy, dz] = step.offset ?? [0, 0, 0];
  hand.position.set(start.x + dx, start.y + dy, start.z + dz);
}

// Enter an immersive session and call read(frame, space, xrHand, time) for the right
// hand on one animation frame per step, frame i rendered as steps[i] says.
async function play(steps, read) {
  const gl = document.createElement("canvas").getContext("webgl2", { xrCompatible: true });
  const session = await navigator.xr.requestSession("immersive-vr", {
    requiredFeatures: ["hand-tracking"],
  });
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
  const space = await session.requestReferenceSpace("local");
  apply(steps[0]);
  let n = 0;
  await new Promise((resolve) => {
    session.requestAnimationFrame(function onFrame(time, frame) {
      for (const source of session.inputSources) {
        if (source.hand && source.handedness === "right") read(frame, space, source.hand, time);
      }
      n += 1;
      if (n >= steps.length) return resolve();
      apply(steps[n]);
      session.requestAnimationFrame(onFrame);
    });
  });
  await session.end();
}

// The frame bodies cgahand-client reads, one per step.
window.readXR = async ({ steps }) => {
  const bodies = [];
  await play(steps, (frame, space, xrHand) => bodies.push(readHand(frame, space, xrHand, "right")));
  return bodies;
};

// Stream the steps to a new session and return what the page received.
window.streamXR = async ({ apiKey, session, steps }) => {
  const results = [], errors = [];
  const client = await CgahandClient.connect(location.origin, {
    session, apiKey, onResult: (r) => results.push(r), onError: (e) => errors.push(e),
  });
  const times = [];  // each step's frame time, the timestamp of its frame
  await play(steps, (frame, space, xrHand, time) => {
    if (client.sendHand(frame, space, xrHand, "right", time)) times.push(time);
  });
  const t0 = performance.now();
  while (client.inFlight > 0 && performance.now() - t0 < 20000) {
    await new Promise((r) => setTimeout(r, 20));
  }
  client.close();
  return {
    read: times.length, stats: client.stats, errors,
    results: results.map((r) => ({
      step: times.indexOf(r.timestamp_ms), frame: r.frame,
      state: r.hand_state, gesture: r.gesture.label,
      input: r.tracking && r.tracking.input, layout: r.tracking && r.tracking.layout,
      contacts: r.contacts.map((c) => [c.finger, c.segment]),
      rules: r.rules, valid: r.valid, reasons: r.reasons, objects: r.objects,
    })),
  };
};
window.cgahandReady = true;
"""


def open_page(page, server: str) -> None:
    """Load the test module into the server's ``/healthz`` page, IWER routed in."""
    page.route(
        f"{server}/__test__/iwer.module.js",
        lambda r: r.fulfill(path=str(IWER), content_type="text/javascript"),
    )
    page.goto(f"{server}/healthz")
    page.add_script_tag(type="module", content=_MODULE)
    page.wait_for_function("window.cgahandReady === true", timeout=30_000)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with web_server(tmp_path_factory.mktemp("xr"), _KEY, "cgahand-client.js", extra=IWER) as base:
        yield base


def test_iwer_hands_stream_through_the_client(server):
    frames = 60
    steps = [{"pose": "default"}] * 30 + [{"pose": "pinch"}] * 30
    with offline_page() as (page, seen):
        open_page(page, server)
        out = page.evaluate(
            "streamXR",
            {"apiKey": _KEY, "session": {"handedness": "right", "objects": []}, "steps": steps},
        )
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


# IWER's pinch pose closes the fingertips to 2 mm: the pads overlap, nothing fits between
# them. At 0.9 of the way from its open pose to the pinch the tips are 10 mm apart and
# the posture is still a pinch (at 0.8 the thumb is no longer opposed): a bead of about
# 3 mm radius between the pads is what a user would pinch there.
_PINCH = 0.9
_PRESS = 0.0004  # metres: how far each pad presses into the bead
# Rubber on skin, a friction cone of 50°. A contact's point lies on the rim of the pad's
# contact patch (service/collision/contacts.py), where the normal of a bead this small
# is tilted by up to ~25°, and the session's refits of the hand to the tracked skeleton
# move the pads by fractions of a millimetre: with μ = 0.5 (26.6°) the thumb–index line
# measured 26–48° off the normals while held and the verdict flipped from frame to frame.
_FRICTION = 1.2
_PROBE = 0.001  # radius of the probe that finds the pads, metres
_MOVE = [0.04, 0.02, -0.03]  # the hand's move while it holds the bead, metres


def _post(server: str, path: str, body: dict) -> dict:
    reply = httpx.post(f"{server}{path}", json=body, headers={"x-api-key": _KEY}, timeout=30)
    assert reply.status_code in (200, 201), reply.text
    return reply.json()


def _tips(body: dict) -> tuple[np.ndarray, np.ndarray]:
    """The thumb and index tip positions of a frame of joint matrices."""
    joints = body["hand"]["joints"]
    return tuple(
        np.array(joints[name]["matrix"]).reshape(4, 4).T[:3, 3]
        for name in ("thumb-tip", "index-finger-tip")
    )


def _bead_between_the_pads(server: str, body: dict) -> tuple[np.ndarray, float]:
    """Centre and radius of a ball that both distal pads of the pinching hand ``body``
    press into by ``_PRESS``: a probe ball between the tips, placed with
    ``POST /v1/validate``, measures how far each pad's skin is from it (``near``)."""
    thumb, index = _tips(body)
    probe = _post(server, "/v1/objects", {"primitive": {"type": "sphere", "radius": _PROBE}})
    centre = (thumb + index) / 2
    frame = {
        **body,
        "objects": [{"object_id": probe["id"], "pose": _placed(centre)}],
        "thresholds": {"contact_margin": 0.01},
    }
    near = _post(server, "/v1/validate", frame)["near"]
    near = {(n["finger"], n["segment"]): n["distance"] for n in near}
    gap_thumb, gap_index = near[("thumb", "DP")], near[("index", "DP")]
    toward_index = (index - thumb) / np.linalg.norm(index - thumb)
    centre = centre + toward_index * (gap_index - gap_thumb) / 2
    return centre, _PROBE + (gap_thumb + gap_index) / 2 + _PRESS


def _placed(position) -> dict:
    return {"position": [float(x) for x in position], "orientation": [0.0, 0.0, 0.0, 1.0]}


def _ramp(a: float, b: float, n: int, **extra) -> list[dict]:
    return [{"pinch": a + (b - a) * (i + 1) / n, **extra} for i in range(n)]


def _phases(*phases: tuple[str, list[dict]]) -> tuple[list[dict], list[str]]:
    """The steps of named phases, and each step's phase."""
    steps = [step for _, part in phases for step in part]
    return steps, [name for name, part in phases for _ in part]


def _runs(values) -> list:
    """``values`` with consecutive repeats collapsed."""
    return [v for i, v in enumerate(values) if i == 0 or v != values[i - 1]]


def test_iwer_hand_pinches_a_bead_moves_it_and_lets_go(server):
    n_move = 20
    moving = [{"pinch": _PINCH, "offset": [(i + 1) / n_move * x for x in _MOVE]}
              for i in range(n_move)]  # fmt: skip
    steps, phase = _phases(
        ("open", [{"pose": "default", "pinch": 0.0}] * 10),
        ("closing", _ramp(0.0, _PINCH, 8)),
        ("still", [{"pinch": _PINCH}] * 25),
        ("moving", moving),
        ("moved", [{"pinch": _PINCH, "offset": _MOVE}] * 40),
        ("opening", _ramp(_PINCH, 0.0, 4, offset=_MOVE)),
        ("opened", [{"pinch": 0.0, "offset": _MOVE}] * 10),
    )
    with offline_page() as (page, seen):
        open_page(page, server)
        (pinched,) = page.evaluate("readXR", {"steps": [{"pose": "default", "pinch": _PINCH}]})
        centre, radius = _bead_between_the_pads(server, pinched)
        bead = _post(
            server,
            "/v1/objects",
            {
                "name": "rubber bead",
                "friction": _FRICTION,
                "primitive": {"type": "sphere", "radius": radius, "subdivisions": 4},
            },
        )
        session = {
            "handedness": "right",
            "objects": [{"object_id": bead["id"], "pose": _placed(centre)}],
            # a pinch touches with two pads: the contact rule's default of 3 is for
            # grasps, and 2 is what a client sends for pinches (service/thresholds.py)
            "thresholds": {"min_contacts": 2},
        }
        out = page.evaluate("streamXR", {"apiKey": _KEY, "session": session, "steps": steps})
    assert seen.external == [] and seen.errors == []
    stats, results = out["stats"], out["results"]
    assert out["read"] == len(steps)
    assert out["errors"] == [] and stats["errors"] == 0
    assert stats["sent"] + stats["dropped"] == len(steps)
    assert stats["results"] == stats["sent"] == len(results)
    assert [r["step"] for r in results] == sorted({r["step"] for r in results})
    assert results[0]["step"] >= 0
    by_phase = {name: [r for r in results if phase[r["step"]] == name] for name in set(phase)}
    assert all(by_phase.values()), {k: len(v) for k, v in by_phase.items()}
    distal = {("thumb", "DP"), ("index", "DP")}

    # free while open; the grasp starts once the closed hand is steady on the bead
    assert {r["state"] for r in by_phase["open"]} == {"free"}
    assert all(r["contacts"] == [] for r in by_phase["open"])
    states = [r["state"] for r in results]
    assert _runs(states) == ["free", "manipulating", "released", "free"], Counter(states)
    start = results[states.index("manipulating")]
    assert phase[start["step"]] in ("closing", "still")
    assert start["valid"] and all(start["rules"].values()) and start["reasons"] == []
    assert distal <= {tuple(c) for c in start["contacts"]} and start["gesture"] == "pinch"
    (held,) = start["objects"]
    assert held["object_id"] == bead["id"] and held["held"]
    assert_allclose(held["pose"]["position"], centre, atol=1e-6)

    # held, still or moving: both distal pads touch the bead on every frame (it is where
    # this frame's hand carries it), a pinch; the friction cone holds at the start, on
    # nearly every frame and once the pose has settled (a frame off is the rim of a
    # contact patch, see _FRICTION; the grip hysteresis holds the bead through it)
    holding = [r for r in by_phase["still"] + by_phase["moving"] + by_phase["moved"]
               if r["step"] >= start["step"]]  # fmt: skip
    for r in holding:
        assert r["state"] == "manipulating" and r["objects"][0]["held"], r
        assert distal <= {tuple(c) for c in r["contacts"]} and r["gesture"] == "pinch", r
        assert r["rules"]["thumb_distal_contact"] and r["rules"]["enough_contacts"], r
        assert r["rules"]["gesture_recognized"], r
    assert sum(r["valid"] for r in holding) >= 0.9 * len(holding), Counter(
        reason for r in holding for reason in r["reasons"]
    )
    last = by_phase["moved"][-10:]
    assert all(r["valid"] for r in last), [r["reasons"] for r in last]

    # moved: the bead went with the hand, and stays where it was let go
    moved = np.array(last[-1]["objects"][0]["pose"]["position"])
    assert_allclose(moved - centre, _MOVE, atol=2e-3)
    released = results[states.index("released")]
    assert phase[released["step"]] in ("opening", "opened") and not released["objects"][0]["held"]
    opened = by_phase["opened"][-1]
    assert opened["state"] == "free" and not opened["objects"][0]["held"]
    assert opened["contacts"] == []
    assert_allclose(opened["objects"][0]["pose"]["position"], moved, atol=2e-3)
