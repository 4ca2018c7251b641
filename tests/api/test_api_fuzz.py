"""Hypothesis: whatever body POST /v1/objects gets, the answer is never a 5xx.

Bodies are written with Python's ``json`` (``allow_nan=True``), so they carry the
``NaN``/``Infinity`` literals, numbers past float range (``1e400``) and ints of
hundreds of digits, as well as wrong shapes, wrong types and unknown fields.
"""

from __future__ import annotations

import json
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

JSON = {"content-type": "application/json"}

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, 1e7, 0.05, 2**63, -(2**63)]),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.integers(min_value=-3, max_value=12),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=8))
anything = st.recursive(
    scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=12,
)


def vectors(size=None):
    size = st.integers(0, 5) if size is None else size
    return size.flatmap(lambda n: st.lists(st.one_of(numbers, scalars), min_size=n, max_size=n))


primitive = st.fixed_dictionaries(
    {"type": st.sampled_from(["box", "sphere", "cylinder", "capsule", "cone", 3, None])},
    optional={
        "extents": st.one_of(vectors(), anything),
        "radius": st.one_of(numbers, anything),
        "height": numbers,
        "sections": numbers,
        "subdivisions": numbers,
        "colour": anything,
    },
)
mesh = st.fixed_dictionaries(
    {
        "vertices": st.one_of(
            st.lists(vectors(st.sampled_from([2, 3, 3, 3, 4])), max_size=8), anything
        ),
        "faces": st.one_of(st.lists(vectors(st.sampled_from([3, 3, 3, 2])), max_size=8), anything),
    },
    optional={"normals": anything},
)
bodies = st.one_of(
    st.fixed_dictionaries(
        {"primitive": primitive},
        optional={"name": st.one_of(st.text(max_size=5), anything), "friction": numbers},
    ),
    st.fixed_dictionaries(
        {"mesh": mesh}, optional={"name": scalars, "friction": numbers, "primitive": primitive}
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
@given(body=bodies)
def test_json_bodies_never_5xx(client, body):
    raw = json.dumps(body, allow_nan=True)
    _check(client.post("/v1/objects", content=raw, headers=JSON))


@_FUZZ
@given(
    raw=st.one_of(
        st.binary(max_size=64),
        st.text(max_size=64).map(str.encode),
        bodies.map(lambda b: json.dumps(b)[: len(json.dumps(b)) // 2].encode()),
    )
)
def test_raw_bytes_never_5xx(client, raw):
    _check(client.post("/v1/objects", content=raw, headers=JSON))


@_FUZZ
@given(
    name=st.text(max_size=10),
    friction=st.one_of(st.text(max_size=6), numbers.map(str)),
    filename=st.sampled_from(
        ["a.stl", "a.obj", "a.ply", "a.off", "a.glb", "a.gltf", "a", "a.exe", ".stl", ""]
    ),
    data=st.binary(max_size=200),
)
def test_multipart_never_5xx(client, name, friction, filename, data):
    r = client.post(
        "/v1/objects", files={"file": (filename, data)}, data={"name": name, "friction": friction}
    )
    _check(r)
