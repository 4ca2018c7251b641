"""cgahand-client (web/src/cgahand-client.js) in headless Chromium against a real
``cgahand serve``: the recorded hold-rod sequence played through stand-ins of WebXR's
``XRFrame`` and ``XRHand`` (what ``fillPoses`` / ``fillJointRadii`` write), streamed
over the session WebSocket; the test reads what the page's callbacks received."""

from __future__ import annotations

import json

import httpx
import numpy as np
import pytest
from api_support import ROOT
from browser_support import offline_page, web_server
from websockets.sync.client import connect

pytestmark = pytest.mark.slow

_KEY = {"X-API-Key": "k-client"}
SEQUENCE = ROOT / "examples" / "sequences" / "hold-rod.jsonl"
#: XRHand's joints in the WebXR order (the client's JOINTS).
JOINTS = [
    "wrist",
    *(f"thumb-{j}" for j in ("metacarpal", "phalanx-proximal", "phalanx-distal", "tip")),
    *(
        f"{f}-finger-{j}"
        for f in ("index", "middle", "ring", "pinky")
        for j in ("metacarpal", "phalanx-proximal", "phalanx-intermediate", "phalanx-distal", "tip")
    ),
]

#: The page's stand-ins: an XRHand is a map of joint name -> XRJointSpace; an XRFrame
#: fills a Float32Array with one column-major 4x4 matrix per space.
_PAGE = """
async ({frames, objects, paced, apiKey}) => {
  const {CgahandClient, JOINTS} = await import('/static/cgahand-client.js');
  const hand = new Map(JOINTS.map((name, i) => [name, {jointName: name, index: i}]));
  const space = {};
  const xrFrame = (f) => ({
    predictedDisplayTime: f.t,
    fillPoses(spaces, base, out) {
      if (base !== space) throw new Error('wrong reference space');
      spaces.forEach((s, i) => out.set(f.m.slice(16 * s.index, 16 * s.index + 16), 16 * i));
      return true;
    },
    fillJointRadii() { return false; },
  });
  const results = [], errors = [];
  let wake = null;
  const client = await CgahandClient.connect(location.origin, {
    session: {objects}, apiKey,
    onResult: (r) => { results.push(r); if (wake) wake(); },
    onError: (e) => { errors.push(e); if (wake) wake(); },
  });
  const answered = (n) => new Promise((resolve) => {
    wake = () => { if (results.length + errors.length >= n) resolve(); };
    wake();
  });
  for (const f of frames) {
    client.sendHand(xrFrame(f), space, hand, 'right');
    if (paced) await answered(client.stats.sent);
  }
  await answered(client.stats.sent);
  await new Promise((r) => setTimeout(r, 200));  // nothing more comes
  client.close();
  return {
    stats: client.stats,
    errors,
    results: results.map((r) => ({t: r.timestamp_ms, state: r.hand_state, valid: r.valid})),
  };
}
"""


def _matrix(position, orientation) -> list[float]:
    x, y, z, w = orientation
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, position
    return m.T.ravel().tolist()  # column-major, as XRRigidTransform.matrix


def _recording() -> tuple[list[dict], list[dict]]:
    lines = [json.loads(line) for line in SEQUENCE.read_text().splitlines()]
    objects = lines[0]["scene"]["objects"]
    frames = []
    for frame in lines[1:]:
        joints = frame["hand"]["joints"]
        matrices = [v for n in JOINTS for v in _matrix(**joints[n])]
        frames.append({"t": frame["timestamp_ms"], "m": matrices})
    return objects, frames


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with web_server(tmp_path_factory.mktemp("client"), "k-client", "cgahand-client.js") as base:
        yield base


def _scene(server: str, objects: list[dict]) -> list[dict]:
    """The recording's inline objects uploaded; their ids and poses for a session."""
    placed = []
    for spec in objects:
        body = {k: spec[k] for k in ("name", "friction", "primitive")}
        reply = httpx.post(f"{server}/v1/objects", json=body, headers=_KEY, timeout=30)
        assert reply.status_code == 201, reply.text
        placed.append({"object_id": reply.json()["id"], "pose": spec["pose"]})
    return placed


def _reference(server: str) -> list[dict]:
    lines = [json.loads(line) for line in SEQUENCE.read_text().splitlines()]
    objects = _scene(server, lines[0]["scene"]["objects"])
    reply = httpx.post(f"{server}/v1/sessions", json={"objects": objects}, headers=_KEY)
    assert reply.status_code == 201, reply.text
    url = server.replace("http", "ws") + f"/v1/sessions/{reply.json()['session_id']}/stream"
    out = []
    with connect(url + "?api_key=" + _KEY["X-API-Key"]) as sock:
        for frame in lines[1:]:
            sock.send(json.dumps(frame))
            out.append(json.loads(sock.recv()))
    return out


def _run(server: str, *, paced: bool) -> dict:
    objects, frames = _recording()
    objects = _scene(server, objects)
    with offline_page() as (page, seen):
        page.goto(f"{server}/healthz")
        out = page.evaluate(
            _PAGE,
            {"frames": frames, "objects": objects, "paced": paced, "apiKey": _KEY["X-API-Key"]},
        )
    assert seen.external == [] and seen.errors == []
    out["frames"] = frames
    return out


def test_client_streams_a_recorded_hand_frame_by_frame(server):
    out = _run(server, paced=True)
    frames, results = out["frames"], out["results"]
    assert out["errors"] == []
    assert out["stats"] == {"sent": len(frames), "dropped": 0, "results": len(frames), "errors": 0}
    assert [r["t"] for r in results] == pytest.approx([f["t"] for f in frames])
    states = [r["state"] for r in results]
    assert states[0] == "free"
    first = states.index("manipulating")
    assert "released" in states[first:]
    # what the server says of the recording's own poses, streamed from here
    expected = _reference(server)
    assert states == [r["hand_state"] for r in expected]
    assert [r["valid"] for r in results] == [r["valid"] for r in expected]


def test_client_drops_stale_frames_instead_of_queueing(server):
    out = _run(server, paced=False)
    frames, stats = out["frames"], out["stats"]
    # one frame in flight; each newer one replaced the one waiting: only the first
    # and the newest were sent
    assert out["errors"] == []
    assert stats == {"sent": 2, "dropped": len(frames) - 2, "results": 2, "errors": 0}
    assert [r["t"] for r in out["results"]] == pytest.approx([frames[0]["t"], frames[-1]["t"]])
