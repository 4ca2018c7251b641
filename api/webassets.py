"""Where the service finds its browser assets (built from ``web/`` by ``make web``):
``cgahand-client.js`` (the WebXR client), and the Swagger UI and ReDoc of the docs.

``web/build.mjs`` writes them into ``api/static/`` — inside the package, so a wheel
built after ``make web`` (the Docker image's) carries them as package data — and
writes ``manifest.json`` last: the build is complete when it exists. The folder is
not in git; without it the service still runs, and ``/docs`` says how to build it.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["BUILD_HINT", "STATIC_PREFIX", "asset", "is_built", "web_dir"]

#: Where the assets are served (``GET /static/<file>``; no API key).
STATIC_PREFIX = "/static"
#: The build output; tests point it elsewhere.
WEB_DIR = Path(__file__).resolve().parent / "static"
#: How to build the assets, in the words of the page served when they are missing.
BUILD_HINT = (
    "run `make web` in the checkout (needs node and npm: it runs "
    "`npm ci --ignore-scripts && npm run build` in web/), then restart the service; "
    "the Docker image builds them itself"
)


def web_dir() -> Path:
    """The folder of the built assets (it may not exist)."""
    return WEB_DIR


def is_built() -> bool:
    """Whether the build output is there and complete."""
    return (web_dir() / "manifest.json").is_file()


def asset(path: str) -> Path | None:
    """The built file at ``path`` (relative, ``/``-separated), or None when there is no
    such file inside the folder (missing, a directory, or a path that leaves it)."""
    root = web_dir().resolve()
    if not path or "\\" in path or "\x00" in path:
        return None
    candidate = (root / path).resolve()
    if not candidate.is_relative_to(root) or not candidate.is_file():
        return None
    return candidate
