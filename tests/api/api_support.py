"""Helpers shared by the API tests (imported as ``api_support``; not a test module)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import uvicorn

from api.settings import Settings

with warnings.catch_warnings():
    # Starlette >= 1.x prefers the httpx2 package for its test client and warns (an
    # error under pytest's filterwarnings=error) when only httpx is installed.
    warnings.filterwarnings("ignore", message=".*httpx2", category=Warning)
    from fastapi.testclient import TestClient

__all__ = [
    "HAND_GLB",
    "TestClient",
    "assert_problem",
    "eventually",
    "make_settings",
    "running",
    "serve_refused",
]

HAND_GLB = Path(__file__).resolve().parents[1] / "data" / "webxr-generic-hand" / "right.glb"

# engines in the test process unless a test asks for workers (api.engine)
_ISOLATED = {
    "api_key": None,
    "cors_origins": "",
    "log_level": "warning",
    "engine_workers": 0,
    "bulk_workers": 0,
}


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


def eventually(predicate, timeout: float = 10.0, interval: float = 0.02) -> bool:
    """Whether ``predicate()`` becomes true within ``timeout`` seconds (what a worker
    or a background thread does, seen from a test)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return predicate()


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


def serve(data_dir: Path, port: int, **extra: str) -> subprocess.Popen:
    """Start ``cgahand serve`` on a loopback port with its store in ``data_dir``
    (``extra``: more ``CGAHAND_*`` variables, overriding these)."""
    defaults = {
        "CGAHAND_DATA_DIR": str(data_dir),
        "CGAHAND_PORT": str(port),
        "CGAHAND_HOST": "127.0.0.1",
        "CGAHAND_LOG_LEVEL": "warning",
    }
    env = server_env(**{**defaults, **extra})
    return subprocess.Popen(
        [sys.executable, "-m", "api.cli", "serve"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def serve_refused(data_dir: Path, **extra: str) -> tuple[int, list[str]]:
    """Start ``cgahand serve`` with settings it must refuse at start (``extra``): its
    exit status and the lines it printed, once it exited."""
    proc = serve(data_dir, free_port(), **extra)
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out.decode().strip().splitlines()


def wait_ready(proc: subprocess.Popen, base: str, timeout: float = 30.0) -> None:
    """Wait for ``/readyz``; fail with the server's output if it exits first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            out = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
            raise AssertionError(f"server exited with {proc.returncode}:\n{out}")
        try:
            if httpx.get(f"{base}/readyz", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"server not ready after {timeout} s")


def stop(proc: subprocess.Popen) -> None:
    """Terminate (then kill) a server started by :func:`serve`."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    if proc.stdout:
        proc.stdout.close()


@contextmanager
def running(app, **config) -> Iterator[str]:
    """``app`` served by a real uvicorn server in a thread on a free loopback port (its
    lifespan run); yields the base URL. ``config``: more ``uvicorn.Config`` options."""
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", **config)
    )
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30.0
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            raise AssertionError("the uvicorn server did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
