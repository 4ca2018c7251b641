"""A real ``cgahand serve`` process on a loopback port: uploads survive a restart."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import httpx
import pytest
from api_support import ROOT, free_port, serve, server_env, stop, wait_ready

pytestmark = pytest.mark.slow


def test_object_survives_a_process_restart(tmp_path):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    headers = {"X-API-Key": "k-123"}
    proc = serve(tmp_path, port, CGAHAND_API_KEY="k-123")
    try:
        wait_ready(proc, base)
        assert httpx.get(f"{base}/v1/objects", timeout=5).status_code == 401
        r = httpx.post(
            f"{base}/v1/objects",
            headers=headers,
            timeout=10,
            json={"name": "cup", "primitive": {"type": "cylinder", "radius": 0.04, "height": 0.09}},
        )
        assert r.status_code == 201, r.text
        created = r.json()
    finally:
        stop(proc)
    assert proc.returncode in (0, -15)  # uvicorn re-raises SIGTERM after a clean shutdown

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = serve(tmp_path, port, CGAHAND_API_KEY="k-123")
    try:
        wait_ready(proc, base)
        again = httpx.get(f"{base}/v1/objects/{created['id']}", headers=headers, timeout=5)
        assert again.status_code == 200, again.text
        assert again.json()["triangles"] == created["triangles"]
        assert again.json()["name"] == "cup"
        assert "cgahand_objects 4" in httpx.get(f"{base}/metrics", timeout=5).text
    finally:
        stop(proc)


def _run_cli(tmp_path: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "api.cli", "serve"],
        cwd=ROOT,
        env=server_env(**{"CGAHAND_DATA_DIR": str(tmp_path), **env}),
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_bad_settings_stop_the_service_with_a_clear_message(tmp_path):
    done = _run_cli(tmp_path, CGAHAND_PORT="0", CGAHAND_MAX_BODY_BYTES="lots")
    assert done.returncode == 2
    assert "CGAHAND_PORT" in done.stderr and "CGAHAND_MAX_BODY_BYTES" in done.stderr
    assert "Traceback" not in done.stderr


def test_unusable_data_dir_stops_the_service(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    done = _run_cli(tmp_path, CGAHAND_DATA_DIR=str(blocker / "data"))
    assert done.returncode == 1
    assert "data directory" in done.stderr and "Traceback" not in done.stderr
