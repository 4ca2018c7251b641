"""Shared pieces of the never-a-5xx fuzz tests: hostile JSON values and the check.

Bodies are written with Python's ``json`` (``allow_nan=True``), so they carry the
``NaN``/``Infinity`` literals, numbers past float range (``1e400``) and ints of
hundreds of digits, as well as wrong shapes, wrong types and unknown fields.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

JSON = {"content-type": "application/json"}

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(
        [0.0, -0.0, 1e-300, 1e300, -1e300, 1e7, 0.05, 0.5, 1.0, 2**63, -(2**63), 1e400]
    ),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.integers(min_value=-200, max_value=200),
)
scalars = st.one_of(numbers, st.booleans(), st.none(), st.text(max_size=8))
anything = st.recursive(
    scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=6), kids, max_size=4)
    ),
    max_leaves=12,
)

FUZZ = settings(
    max_examples=int(os.environ.get("CGAHAND_API_FUZZ_EXAMPLES", "80")),
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


def check_never_5xx(response) -> None:
    """No 5xx, and every error a problem+json whose status is the response's."""
    assert response.status_code < 500, response.text
    if response.status_code >= 400:
        assert response.headers["content-type"].startswith("application/problem+json")
        assert response.json()["status"] == response.status_code
