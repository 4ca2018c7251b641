"""Helpers shared by the API tests (imported as ``api_support``; not a test module)."""

from __future__ import annotations

import os
import socket
import warnings
from pathlib import Path

from api.settings import Settings

with warnings.catch_warnings():
    # Starlette >= 1.x prefers the httpx2 package for its test client and warns (an
    # error under pytest's filterwarnings=error) when only httpx is installed.
    warnings.filterwarnings("ignore", message=".*httpx2", category=Warning)
    from fastapi.testclient import TestClient

__all__ = ["HAND_GLB", "TestClient", "assert_problem", "make_settings"]

HAND_GLB = Path(__file__).resolve().parents[1] / "data" / "webxr-generic-hand" / "right.glb"

_ISOLATED = {"api_key": None, "cors_origins": "", "log_level": "warning"}


def make_settings(data_dir: Path, **overrides) -> Settings:
    """Settings on ``data_dir``, independent of any CGAHAND_* variable set around us."""
    values = {**_ISOLATED, "data_dir": data_dir, **overrides}
    return Settings(**values)


def assert_problem(response, status: int, *, contains: str | None = None) -> dict:
    """Check an RFC 9457 problem reply and return its body."""
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    body = response.json()
    assert body["status"] == status
    assert body["type"].startswith("urn:cgahand:problem:")
    assert isinstance(body["title"], str) and body["title"]
    assert isinstance(body["detail"], str) and body["detail"]
    if contains is not None:
        assert contains in body["detail"], body["detail"]
    return body


ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    """A loopback port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_env(**values: str) -> dict[str, str]:
    """The environment for a ``cgahand serve`` subprocess: no inherited CGAHAND_*
    settings, the checkout importable, then ``values``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("CGAHAND_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(values)
    return env
