"""Hypothesis: whatever frame ``/v1/validate`` or a session gets, the answer is never a 5xx.

Bodies are written with Python's ``json`` (``allow_nan=True``): ``NaN``/``Infinity``
literals, numbers past float range, huge ints, wrong shapes, wrong types, unknown
fields, next to frames that are nearly right (so that the engine's own checks run).
"""

from __future__ import annotations

import json
import os

from frames_support import SPHERE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from service.hand import JOINT_NAMES

JSON = {"content-type": "application/json"}

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 1e7, 0.5, 1.0, 2**63, 1e400]),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.integers(min_value=-200, max_value=200),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=6))
anything = st.recursive(
    scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=10,
)


def vectors(*sizes: int):
    return st.sampled_from(sizes).flatmap(
        lambda n: st.lists(st.one_of(numbers, numbers, scalars), min_size=n, max_size=n)
    )


pose = st.one_of(
    st.fixed_dictionaries(
        {"position": vectors(3, 3, 2, 4), "orientation": vectors(4, 4, 3)},
        optional={"radius": numbers},
    ),
    st.fixed_dictionaries({"matrix": vectors(16, 16, 15)}),
    st.just({"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}),
    anything,
)
digits = st.sampled_from(["thumb", "index", "middle", "ring", "pinky", "toe"])
dofs = st.sampled_from(
    ["mcp_flexion", "mcp_abduction", "pip_flexion", "dip_flexion", "cmc_flexion", "ip_flexion", "x"]
)
angles = st.dictionaries(digits, st.one_of(st.dictionaries(dofs, numbers, max_size=4), anything))
joint_names = st.sampled_from([*JOINT_NAMES, "palm", "elbow"])
hands = st.one_of(
    st.fixed_dictionaries(
        {"handedness": st.sampled_from(["right", "left", "both"]), "angles": angles},
        optional={"wrist": pose},
    ),
    st.fixed_dictionaries(
        {
            "handedness": st.sampled_from(["right", "left"]),
            "joints": st.one_of(
                st.dictionaries(joint_names, pose, max_size=26),
                st.builds(
                    lambda p: dict.fromkeys(JOINT_NAMES, p),
                    st.just({"position": [0, 0, 0], "orientation": [0, 0, 0, 1]}),
                ),
            ),
        }
    ),
    anything,
)
placements = st.lists(
    st.fixed_dictionaries(
        {
            "object_id": st.one_of(
                st.sampled_from(["demo-sphere", "demo-cuboid", "ghost"]), anything
            )
        },
        optional={"pose": pose},
    ),
    max_size=3,
)
frames = st.fixed_dictionaries(
    {"hand": hands},
    optional={"timestamp_ms": numbers, "objects": placements, "extra": anything},
)
validate_bodies = st.one_of(
    st.builds(
        lambda f, extra: {**f, **extra},
        frames,
        st.fixed_dictionaries(
            {},
            optional={
                "model": st.one_of(
                    st.sampled_from(["builtin-left", "builtin-right", "x"]), anything
                ),
                "skinning": st.one_of(st.sampled_from(["cga", "dqs", "lbs", "slerp"]), anything),
                "thresholds": st.one_of(
                    st.dictionaries(
                        st.sampled_from(["min_contacts", "contact_margin", "delta_var", "nope"]),
                        numbers,
                    ),
                    anything,
                ),
            },
        ),
    ),
    anything,
)

_FUZZ = settings(
    max_examples=int(os.environ.get("CGAHAND_API_FUZZ_EXAMPLES", "80")),
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def _check(response) -> None:
    assert response.status_code < 500, response.text
    if response.status_code >= 400:
        assert response.headers["content-type"].startswith("application/problem+json")
        assert response.json()["status"] == response.status_code


@_FUZZ
@given(body=validate_bodies)
def test_validate_never_5xx(client, body):
    _check(client.post("/v1/validate", content=json.dumps(body, allow_nan=True), headers=JSON))


@_FUZZ
@given(body=st.one_of(frames, anything))
def test_session_frames_never_5xx(client, body):
    sid = getattr(client, "_fuzz_session", None)
    if sid is None or client.get(f"/v1/sessions/{sid}").status_code != 200:
        sid = client.post("/v1/sessions", json={"objects": SPHERE}).json()["session_id"]
        client._fuzz_session = sid
    raw = json.dumps(body, allow_nan=True)
    _check(client.post(f"/v1/sessions/{sid}/frames", content=raw, headers=JSON))


@_FUZZ
@given(body=st.one_of(frames, anything))
def test_stream_messages_never_break_the_socket(client, body):
    sid = client.post("/v1/sessions", json={}).json()["session_id"]
    with client.websocket_connect(f"/v1/sessions/{sid}/stream") as ws:
        ws.send_text(json.dumps(body, allow_nan=True))
        reply = json.loads(ws.receive_text())
        assert reply["type"] in ("result", "error")
        if reply["type"] == "error":
            assert 400 <= reply["status"] < 500, reply
    client.delete(f"/v1/sessions/{sid}")
