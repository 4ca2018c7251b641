"""Hostile bodies against a real server: does anyone else wait, does the API's memory grow?

Starts ``cgahand serve`` (two engine workers, one bulk worker unless told otherwise)
and sends, one at a time, the bodies that used to stall or bloat the API process:

- ``POST /v1/replay`` with ``{"frames": [5,000,000 ints]}`` (10 MB) and with a bare
  15 MB array of numbers;
- ``POST /v1/objects`` with ``mesh.vertices`` of 1.3 million ints;
- ``POST /v1/sessions/{id}/frames`` with 10 MB of ints as the frame's ``objects``, and
  with 64 KiB of them (validated where it arrives, the largest body that is);
- a WebSocket message of 1 MiB of ints (the message limit);
- tiny GLB files whose accessors declare 2 × 10⁸ elements (an object, a hand), a GLB
  that instances one 1,000-triangle mesh 3,000 times, a hand glTF nested 100,000
  levels deep and one with an absurd count.

While each request runs, a second client polls ``/healthz`` on its own keep-alive
connection every 5 ms. Printed per request: its status and time, the ``/healthz``
round trips during it (median, p99, max; target p99 ≤ 50 ms), and the growth of the
API process's peak RSS over its RSS before the request (``VmHWM`` reset through
``/proc/<pid>/clear_refs``), in MB and as a multiple of the body (target < 3×), and
the same for the bulk worker that parsed it.

Run: ``.venv/bin/python bench/bench_hostile.py`` (about a minute).
"""

from __future__ import annotations

import argparse
import http.client
import json
import socket
import statistics
import sys
import threading
import time

import numpy as np
import websockets.sync.client as ws_client
from bench_http import ROOT, Server, new_session
from procstats import load_average, peak_rss, reset_peak, rss, tree

sys.path.append(str(ROOT / "tests"))  # after the packages: tests/service would shadow them
from gltf_support import glb

MB = 1e6


def _multipart(fields: dict[str, str], filename: str, data: bytes) -> tuple[bytes, str]:
    boundary = "cgahandbenchboundary"
    parts = [
        f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"\r\n\r\n{v}\r\n'.encode()
        for k, v in fields.items()
    ]
    parts.append(
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n".encode()
        + data
        + b"\r\n"
    )
    return b"".join(
        parts
    ) + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def hostile_files() -> dict[str, tuple[str, bytes]]:
    """name -> (kind, file bytes): tiny files that declare huge contents."""
    n = 200_000_000
    empty = [{"buffer": 0, "byteLength": 4}]
    big_object = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}], "buffers": [{"byteLength": 4}], "bufferViews": empty,
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "accessors": [{"componentType": 5126, "type": "VEC3", "count": n}],
    }  # fmt: skip
    big_hand = {
        "asset": {"version": "2.0"}, "nodes": [{"mesh": 0, "skin": 0}], "skins": [{"joints": [0]}],
        "buffers": [{"byteLength": 4}], "bufferViews": empty,
        "meshes": [
            {"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2}}]}
        ],
        "accessors": [
            {"componentType": 5126, "type": "VEC3", "count": n},
            {"componentType": 5123, "type": "VEC4", "count": n},
            {"componentType": 5126, "type": "VEC4", "count": n},
        ],
    }  # fmt: skip
    absurd = json.loads(json.dumps(big_hand))
    for accessor in absurd["accessors"]:
        accessor["count"] = 10**15
    triangles = np.tile(np.eye(3, dtype=np.float32), (1000, 1)).tobytes()
    instanced = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": list(range(3000))}],
        "nodes": [{"mesh": 0} for _ in range(3000)],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "buffers": [{"byteLength": len(triangles)}],
        "bufferViews": [{"buffer": 0, "byteLength": len(triangles)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "type": "VEC3", "count": 3000,
                       "min": [0, 0, 0], "max": [1, 1, 1]}],
    }  # fmt: skip
    deep = b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    return {
        "object GLB, count 2e8": ("object", glb(big_object)),
        "object GLB, 3,000 instances": ("object", glb(instanced, triangles)),
        "hand GLB, count 2e8": ("hand", glb(big_hand)),
        "hand GLB, count 1e15": ("hand", glb(absurd)),
        "hand glTF, depth 100,000": ("hand", deep),
    }


class HealthPoller:
    """``GET /healthz`` every ``interval`` s on one keep-alive connection, in a thread."""

    def __init__(self, port: int, interval: float = 0.005) -> None:
        self.port, self.interval = port, interval
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=120)
        conn.connect()
        conn.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while not self._stop.is_set():
            t0 = time.perf_counter()
            conn.request("GET", "/healthz")
            conn.getresponse().read()
            self.samples.append(1e3 * (time.perf_counter() - t0))
            time.sleep(self.interval)
        conn.close()

    def __enter__(self) -> HealthPoller:
        self._thread.start()
        time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=130)


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100.0 * (len(ordered) - 1)))]


def post(port: int, path: str, body: bytes, content_type: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=300)
    try:
        conn.request("POST", path, body=body, headers={"Content-Type": content_type})
        reply = conn.getresponse()
        return reply.status, reply.read()
    finally:
        conn.close()


def ws_message(port: int, sid: str, message: bytes) -> tuple[int, bytes]:
    with ws_client.connect(f"ws://127.0.0.1:{port}/v1/sessions/{sid}/stream") as ws:
        ws.send(message.decode())
        answer = ws.recv(timeout=300)
    return json.loads(answer)["status"], answer.encode() if isinstance(answer, str) else answer


def measure(server: Server, label: str, size: int, send) -> dict:
    api = server.proc.pid
    workers = tree(api)[1:]
    before = {p: rss(p) for p in [api, *workers]}
    for p in before:
        reset_peak(p)
    with HealthPoller(server.port) as poller:
        t0 = time.perf_counter()
        status, reply = send()
        seconds = time.perf_counter() - t0
        time.sleep(0.02)
    growth = {p: peak_rss(p) - before[p] for p in before}
    worker_growth = max((growth[p] for p in workers), default=0)
    samples = poller.samples or [float("nan")]
    row = {
        "request": label,
        "body_mb": size / MB,
        "status": status,
        "seconds": seconds,
        "healthz_median_ms": statistics.median(samples),
        "healthz_p99_ms": _pct(samples, 99),
        "healthz_max_ms": max(samples),
        "healthz_samples": len(samples),
        "api_growth_mb": growth[api] / MB,
        "api_growth_x_body": growth[api] / size if size else None,
        "worker_growth_mb": worker_growth / MB,
        "detail": json.loads(reply).get("detail", "")[:90] if reply[:1] == b"{" else "",
    }
    # a multiple of a body of a few hundred bytes means nothing: only for 1 MB or more
    ratio = f"{row['api_growth_x_body']:5.2f}× body" if size >= MB else "          "
    print(
        f"{label:<34} {size / MB:6.2f} MB  {status:3d}  {seconds:6.2f} s  healthz "
        f"{row['healthz_median_ms']:5.1f} / {row['healthz_p99_ms']:6.1f} / "
        f"{row['healthz_max_ms']:6.1f} ms (n {len(samples):4d})  API +{row['api_growth_mb']:6.1f} "
        f"MB ({ratio})  worker +{row['worker_growth_mb']:6.1f} MB"
    )
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--engine-workers", type=int, default=2)
    parser.add_argument("--bulk-workers", type=int, default=1)
    parser.add_argument("--json", metavar="OUT", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    ints = lambda n: b",".join([b"5"] * n)  # noqa: E731
    floats = b",".join([b"1.5e3"] * 2_500_000)
    cases = [
        ("replay {frames: 5M ints}", "/v1/replay", b'{"frames": [' + ints(5_000_000) + b"]}"),
        ("replay [15 MB of numbers]", "/v1/replay", b"[" + floats + b"]"),
        (
            "objects mesh.vertices 1.3M ints",
            "/v1/objects",
            b'{"name": "x", "mesh": {"faces": [[0, 1, 2]], "vertices": ['
            + ints(1_300_000)
            + b"]}}",
        ),
    ]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in load_average())}")
    rows = []
    settings = {"bulk_workers": args.bulk_workers, "max_ws_message_bytes": 2**20}
    with Server(args.engine_workers, **settings) as server:
        port = server.port
        print(f"server pid {server.proc.pid}, processes {tree(server.proc.pid)}")
        print("request, body, status, time, healthz median / p99 / max, peak RSS growth")
        rows.append(measure(server, "idle (no request)", 0, lambda: (time.sleep(1.0), (0, b""))[1]))
        for label, path, body in cases:
            send = lambda p=path, b=body: post(port, p, b, "application/json")  # noqa: E731
            rows.append(measure(server, label, len(body), send))
        sid = new_session(port, [])
        frame = b'{"hand": {"handedness": "right"}, "objects": [' + ints(5_000_000) + b"]}"
        send = lambda: post(port, f"/v1/sessions/{sid}/frames", frame, "application/json")  # noqa: E731
        rows.append(measure(server, "session frame, objects 5M ints", len(frame), send))
        inline = b'{"hand": {"handedness": "right"}, "objects": [' + ints(32_700) + b"]}"
        send = lambda: post(port, f"/v1/sessions/{sid}/frames", inline, "application/json")  # noqa: E731
        rows.append(measure(server, "session frame, 64 KiB (inline)", len(inline), send))
        message = b'{"hand": {"handedness": "right"}, "objects": [' + ints(520_000) + b"]}"
        send = lambda: ws_message(port, sid, message)  # noqa: E731
        rows.append(measure(server, "WebSocket message, 1 MiB of ints", len(message), send))
        for label, (kind, data) in hostile_files().items():
            if kind == "object":
                body, media = _multipart({"name": "x"}, "bomb.glb", data)
                path = "/v1/objects"
            else:
                name = "hand.gltf" if data[:4] != b"glTF" else "hand.glb"
                body, media = _multipart({"handedness": "right"}, name, data)
                path = "/v1/hands"
            send = lambda p=path, b=body, m=media: post(port, p, b, m)  # noqa: E731
            rows.append(measure(server, label, len(body), send))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in load_average())}")
    bad = [r for r in rows[1:] if r["status"] >= 500 or r["status"] < 400]
    if bad:
        print("NOT REFUSED WITH A 4xx:", ", ".join(r["request"] for r in bad))
    if args.json:
        with open(args.json, "w") as out:
            json.dump(rows, out, indent=2)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
