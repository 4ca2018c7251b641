"""Hypothesis: whatever body POST /v1/objects gets, the answer is never a 5xx.

Bodies are written with Python's ``json`` (``allow_nan=True``), so they carry the
``NaN``/``Infinity`` literals, numbers past float range (``1e400``) and ints of
hundreds of digits, as well as wrong shapes, wrong types and unknown fields.
"""

from __future__ import annotations

import json

from fuzz_support import FUZZ, JSON, anything, check_never_5xx, numbers, scalars
from hypothesis import given
from hypothesis import strategies as st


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


@FUZZ
@given(body=bodies)
def test_json_bodies_never_5xx(client, body):
    raw = json.dumps(body, allow_nan=True)
    check_never_5xx(client.post("/v1/objects", content=raw, headers=JSON))


@FUZZ
@given(
    raw=st.one_of(
        st.binary(max_size=64),
        st.text(max_size=64).map(str.encode),
        bodies.map(lambda b: json.dumps(b)[: len(json.dumps(b)) // 2].encode()),
    )
)
def test_raw_bytes_never_5xx(client, raw):
    check_never_5xx(client.post("/v1/objects", content=raw, headers=JSON))


@FUZZ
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
    check_never_5xx(r)
