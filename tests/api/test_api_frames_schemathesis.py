"""Schemathesis against the app's own OpenAPI document, in process.

For every operation, bounded examples generated from the document: never a 5xx, and
every reply (status, content type, body, headers) matches what the document says.
Skipped when schemathesis is not installed. (Its pytest plugin does not run under
pytest 9, so each operation's strategy is driven with hypothesis directly.)
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest
from api_support import TestClient, make_settings
from hypothesis import HealthCheck, given, settings

from api.main import create_app

schemathesis = pytest.importorskip("schemathesis")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from schemathesis.checks import not_a_server_error
    from schemathesis.specs.openapi.checks import (
        content_type_conformance,
        response_headers_conformance,
        response_schema_conformance,
        status_code_conformance,
    )

pytestmark = pytest.mark.slow
EXAMPLES = int(os.environ.get("CGAHAND_SCHEMATHESIS_EXAMPLES", "25"))
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
    response_headers_conformance,
]


def _operations() -> list[tuple[str, str]]:
    doc = create_app(make_settings(Path("unused"))).openapi()  # nothing is opened
    return [(m.upper(), p) for p, ops in doc["paths"].items() for m in ops]


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    app = create_app(make_settings(tmp_path_factory.mktemp("schemathesis")))
    with TestClient(app):  # the lifespan fills app.state; schemathesis' calls reuse it
        yield schemathesis.openapi.from_asgi("/openapi.json", app)


@pytest.mark.parametrize("method, path", _operations())
def test_the_api_keeps_its_document(api_schema, method, path):
    operation = api_schema[path][method]

    @given(case=operation.as_strategy())
    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    def run(case):
        case.call_and_validate(checks=CHECKS)

    run()
