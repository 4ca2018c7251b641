"""Frames for the /v1/validate, /v1/sessions and /v1/replay tests (not a test module).

The example grasp (``EXAMPLE_FRAME``) closes around the demo sphere placed at ``SPHERE``: a
sequence from the open hand to the grasp and back starts a grasp and releases it.
"""

from __future__ import annotations

import copy
import json
from typing import Any

from api.schemas.frames import EXAMPLE_FRAME, EXAMPLE_OBJECTS

__all__ = [
    "GRASP_ANGLES",
    "SPHERE",
    "angles_frame",
    "assert_same_results",
    "grasp_release_frames",
    "jsonl",
    "new_session",
    "without_timing",
]

GRASP_ANGLES: dict[str, dict[str, float]] = EXAMPLE_FRAME["hand"]["angles"]
SPHERE: list[dict[str, Any]] = copy.deepcopy(EXAMPLE_OBJECTS)


def angles_frame(t: float, timestamp_ms: float | None = None, side: str = "right") -> dict:
    """The hand a fraction ``t`` of the way from open (0) to the grasp preset (1)."""
    angles = {d: {k: t * v for k, v in dofs.items()} for d, dofs in GRASP_ANGLES.items()}
    frame: dict[str, Any] = {"hand": {"handedness": side, "angles": angles}}
    if timestamp_ms is not None:
        frame["timestamp_ms"] = timestamp_ms
    return frame


def grasp_release_frames(steps: int = 10, hold: int = 6, dt_ms: float = 1000 / 90) -> list[dict]:
    """Open → grasp (``steps``), held ``hold`` frames, grasp → open: one grasp, one release."""
    ts = [i / steps for i in range(steps + 1)] + [1.0] * hold
    ts += [1.0 - i / steps for i in range(1, steps + 1)]
    return [angles_frame(t, round(i * dt_ms, 3)) for i, t in enumerate(ts)]


def jsonl(frames: list[dict], header: dict | None = None) -> bytes:
    lines = ([json.dumps(header)] if header is not None else []) + [json.dumps(f) for f in frames]
    return ("\n".join(lines) + "\n").encode()


def new_session(client, objects: list[dict] | None = None) -> str:
    """A session on ``objects`` (default: the demo sphere in the grasp); its id."""
    r = client.post("/v1/sessions", json={"objects": SPHERE if objects is None else objects})
    assert r.status_code == 201, r.text
    return r.json()["session_id"]


def without_timing(result: dict) -> dict:
    """A frame result without what differs between identical runs (timings) and the
    stream's ``type`` tag."""
    return {k: v for k, v in result.items() if k not in ("timing_ms", "type")}


def assert_same_results(a: dict, b: dict, atol: float = 1e-12) -> None:
    """Same verdict, gesture and contacts (segments and points to ``atol``)."""
    assert a["valid"] == b["valid"]
    assert a["hand_state"] == b["hand_state"]
    assert a["gesture"]["label"] == b["gesture"]["label"]
    assert a["rules"] == b["rules"]
    key = lambda c: (c["object_id"], c["finger"], str(c["segment"]))  # noqa: E731
    ca, cb = sorted(a["contacts"], key=key), sorted(b["contacts"], key=key)
    assert [key(c) for c in ca] == [key(c) for c in cb]
    for x, y in zip(ca, cb, strict=True):
        for u, v in zip(x["point"], y["point"], strict=True):
            assert abs(u - v) <= atol, (x, y)
        for u, v in zip(x["normal"], y["normal"], strict=True):
            assert abs(u - v) <= atol, (x, y)
