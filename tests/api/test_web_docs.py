"""``/docs`` and ``/redoc`` served offline: the service's own Swagger UI and ReDoc
(from npm through web/, see api/webassets.py), in headless Chromium that can reach
nothing but the server; and what the service says when the assets are not built."""

from __future__ import annotations

import httpx
import pytest
from api_support import assert_problem
from browser_support import offline_page, web_server

from api import webassets

pytestmark = pytest.mark.slow

_REDOC_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """A real ``cgahand serve`` with an API key (the docs stay public)."""
    with web_server(tmp_path_factory.mktemp("docs"), "k-docs") as base:
        yield base


def _operations(base: str) -> list[tuple[str, str]]:
    doc = httpx.get(f"{base}/openapi.json", timeout=10).json()
    return [(m.upper(), p) for p, ops in doc["paths"].items() for m in ops]


def test_docs_lists_every_operation_offline(server):
    operations = _operations(server)
    assert len(operations) >= 10
    with offline_page() as (page, seen):
        reply = page.goto(f"{server}/docs")
        assert reply.status == 200
        page.wait_for_selector(".opblock", timeout=30_000)
        shown = page.eval_on_selector_all(
            ".opblock",
            """els => els.map(e => [
                e.querySelector('.opblock-summary-method').innerText.trim(),
                e.querySelector('.opblock-summary-path').getAttribute('data-path')])""",
        )
        assert sorted(map(tuple, shown)) == sorted(operations)
        assert "cgahand" in page.inner_text(".info .title")
    assert seen.external == [], "the page reached for the internet"
    assert seen.errors == []


def test_redoc_renders_offline(server):
    operations = _operations(server)
    with offline_page() as (page, seen):
        reply = page.goto(f"{server}/redoc")
        assert reply.status == 200
        page.wait_for_selector(".api-content h1", timeout=30_000)
        assert "cgahand" in page.inner_text(".api-content h1")
        text = page.inner_text("body")
        for _, path in operations:
            assert path in text, path
    # ReDoc's "API docs by Redocly" attribution shows the vendor's logo from its CDN
    # (no option turns it off); offline the <img> removes itself on error. That logo
    # is all the page asks of the internet.
    assert set(seen.external) <= {_REDOC_LOGO}, seen.external
    assert [e for e in seen.errors if not e.startswith("Failed to load resource")] == []


def test_assets_are_served_and_missing_ones_are_404(server):
    js = httpx.get(f"{server}/static/swagger-ui/swagger-ui-bundle.js", timeout=10)
    assert js.status_code == 200 and "javascript" in js.headers["content-type"]
    assert httpx.head(f"{server}/static/redoc/redoc.standalone.js", timeout=10).status_code == 200
    for path in ("nope.js", "swagger-ui", "../webassets.py", "%2e%2e/main.py", "..%2fmain.py"):
        assert_problem(httpx.get(f"{server}/static/{path}", timeout=10), 404)


def test_without_the_build_the_docs_say_how(client_factory, tmp_path, monkeypatch):
    monkeypatch.setattr(webassets, "WEB_DIR", tmp_path / "not-built")
    client = client_factory()
    for url in ("/docs", "/redoc", "/viewer"):
        reply = client.get(url)
        assert reply.status_code == 503
        assert reply.headers["content-type"].startswith("text/html")
        assert "make web" in reply.text and "npm" in reply.text
    assert_problem(client.get("/static/swagger-ui/swagger-ui-bundle.js"), 404)
    assert_problem(client.get("/static/viewer.js"), 404)
    assert client.get("/openapi.json").status_code == 200  # the API itself works
    assert client.get("/healthz").status_code == 200
