"""Headless Chromium for the browser tests (imported as ``browser_support``).

Debian's ``/usr/bin/chromium`` (``make test`` installs it: scripts/install-chromium.sh),
driven by playwright's Python API pointed at that executable: no ``playwright
install``, no browser download. A test skips, with the reason, only when the browser
or playwright is truly missing.

The pages are offline: every request to anything but the loopback server is aborted
and recorded in :attr:`Offline.external`, so a page that reaches for a CDN shows up
there (and, the request being refused, renders as it would without internet).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from api_support import free_port, serve, stop, wait_ready

from api import webassets

__all__ = ["CHROMIUM", "Offline", "offline_page", "web_server"]

CHROMIUM = Path(os.environ.get("CGAHAND_CHROMIUM", "/usr/bin/chromium"))
_LOCAL = {"127.0.0.1", "localhost"}


@dataclass
class Offline:
    """What the page did: requests refused (not loopback), console errors."""

    external: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)


def _playwright():
    if not CHROMIUM.exists():
        pytest.skip(
            f"{CHROMIUM} is missing: `make test` installs Debian's chromium "
            "(scripts/install-chromium.sh), or apt-get install -y chromium"
        )
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (the test extra has it)")
    return sync_playwright


@contextmanager
def offline_page(width: int = 1280, height: int = 900) -> Iterator[tuple[object, Offline]]:
    """A fresh page in headless Chromium that can reach the loopback only."""
    sync_playwright = _playwright()
    seen = Offline()

    def route(r) -> None:
        if urlsplit(r.request.url).hostname in _LOCAL:
            r.continue_()
        else:
            seen.external.append(r.request.url)
            r.abort("internetdisconnected")

    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM),
            headless=True,
            args=["--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"],
        )
        try:
            context = browser.new_context(viewport={"width": width, "height": height})
            context.route("**/*", route)
            page = context.new_page()
            page.on("console", lambda m: seen.errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: seen.errors.append(str(e)))
            yield page, seen
        finally:
            browser.close()


@contextmanager
def web_server(data_dir: Path, api_key: str, *assets: str, extra: Path | None = None
               ) -> Iterator[str]:  # fmt: skip
    """A real ``cgahand serve`` (its store in ``data_dir``, ``CGAHAND_API_KEY``
    ``api_key``) serving the built web assets; its base URL. Skips when npm is missing
    (nothing could have built them), fails when they, one of ``assets`` (paths under
    ``/static``) or the file ``extra`` a test needs besides are missing."""
    built = webassets.is_built() and all(webassets.asset(a) for a in assets)
    if not (built and (extra is None or extra.is_file())):
        if shutil.which("npm") is None:
            pytest.skip("npm is not installed, so web/ is not built (make web)")
        pytest.fail(f"web/ is not built (or lacks {[*assets, *([extra] if extra else [])]}): "
                    "run `make web`")  # fmt: skip
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = serve(data_dir, port, CGAHAND_API_KEY=api_key)
    try:
        wait_ready(proc, base)
        yield base
    finally:
        stop(proc)
