"""Round-trip cost of a frame over HTTP and WebSocket, against a real uvicorn process.

The bench starts ``cgahand serve`` on a free loopback port (temporary data directory),
creates sessions and sends frames (joint angles on the built-in right hand, so the
engine part is light), then stops the server. Everything is bounded and loopback only.

1. **Latency, one client.** ``--frames`` frames (default 600, after 50 warm-up) one at
   a time to a session over a keep-alive HTTP connection (``http.client``,
   ``POST /v1/sessions/{id}/frames``) and over a WebSocket (a raw-socket client,
   :class:`RawWebSocket`, ``/v1/sessions/{id}/stream``, the least client-side cost).
   Reported: median and p99 of the round trip, of the engine time the server measured
   for the same frame (``timing_ms.total``), and of their difference, the transport +
   API overhead (targets: HTTP ≤ 1 ms, WebSocket ≤ 0.6 ms, medians).
2. **Load.** ``--clients`` clients (default 10, one process each), each streaming to
   its own session with the ``websockets`` library's client (which answers the
   server's pings: uvicorn closes a connection that does not, after about 40 s) paced
   at ``--rate`` Hz (default 90) for ``--seconds`` s (default 10), one frame in flight
   (a late frame is sent at once, never in a burst): frames/s delivered, the share of
   the demanded rate, latency median / p99 against the 11 ms frame budget at 90 Hz,
   and the **server CPU per frame**: user + system time of the API process and every
   worker over the phase, divided by the frames delivered, with what it makes of one
   core (headsets at 90 Hz). That figure does not depend on where the clients run (on
   a 2-core machine they take a core from the server). Run twice (``--phases``): with
   the clients' clocks in step, so that every 11 ms all of them send at once (the
   worst case), and with each clock at a random offset (independent headsets). The
   load average before and after is printed: figures taken on a busy machine say so.

Scenes (``--scene``): ``small`` (default; a 12-triangle box, 4 cm cube, in the
grasp), ``none`` (no object), ``big`` (an icosphere of 20,480 triangles, r 3 cm, in
the grasp).

Run: ``.venv/bin/python bench/bench_http.py`` (about a minute; ``--quick`` for 200 frames
and a 4 s load phase; ``--engine-workers N`` sets the server's
``CGAHAND_ENGINE_WORKERS``, default one per core). The server needs a WebSocket
implementation for uvicorn (``websockets`` or ``wsproto``); ``httptools`` and
``uvloop``, runtime dependencies of cgahand, are uvicorn's faster HTTP parser and event
loop (without them: h11 and asyncio's loop).
"""

from __future__ import annotations

import argparse
import base64
import http.client
import json
import multiprocessing as mp
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from procstats import cpu_seconds, load_average, tree

ROOT = Path(__file__).resolve().parents[1]

GRASP = {
    "index": {"mcp_flexion": 45, "pip_flexion": 55, "dip_flexion": 30},
    "middle": {"mcp_flexion": 45, "pip_flexion": 55, "dip_flexion": 30},
    "ring": {"mcp_flexion": 45, "pip_flexion": 55, "dip_flexion": 30},
    "pinky": {"mcp_flexion": 45, "pip_flexion": 55, "dip_flexion": 30},
    "thumb": {"cmc_flexion": 25, "cmc_abduction": 35, "mcp_flexion": 15, "ip_flexion": 10},
}
IN_GRASP = {"position": [-0.04, -0.08, -0.08], "orientation": [0.0, 0.0, 0.0, 1.0]}


def frame_bytes(i: int) -> bytes:
    """Frame ``i``: the hand opening and closing over 90 frames (0 … 90 % of the grasp)."""
    phase = (i % 90) / 45.0
    t = 0.9 * (phase if phase <= 1.0 else 2.0 - phase)
    angles = {d: {k: round(t * v, 4) for k, v in dofs.items()} for d, dofs in GRASP.items()}
    frame = {
        "timestamp_ms": round(i * 1000.0 / 90.0, 3),
        "hand": {"handedness": "right", "angles": angles},
    }
    return json.dumps(frame, separators=(",", ":")).encode()


# -- the server ------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``cgahand serve`` in a child process, stopped on exit (the tree at ``root``, by
    default this one)."""

    def __init__(
        self, engine_workers: int | None = None, root: Path = ROOT, **settings: str
    ) -> None:
        self.port = _free_port()
        self.tmp = tempfile.TemporaryDirectory(prefix="cgahand-bench-")
        env = {k: v for k, v in os.environ.items() if not k.startswith("CGAHAND_")}
        if engine_workers is not None:
            env["CGAHAND_ENGINE_WORKERS"] = str(engine_workers)
        env.update({f"CGAHAND_{k.upper()}": str(v) for k, v in settings.items()})
        env.update(
            PYTHONPATH=str(root) + os.pathsep + env.get("PYTHONPATH", ""),
            CGAHAND_DATA_DIR=self.tmp.name,
            CGAHAND_HOST="127.0.0.1",
            CGAHAND_PORT=str(self.port),
            CGAHAND_LOG_LEVEL="warning",
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "api.cli", "serve"],
            cwd=root,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 60
        while True:
            if self.proc.poll() is not None:
                raise SystemExit(f"the server exited with {self.proc.returncode}")
            try:
                status, _ = request(self.port, "GET", "/readyz")
                if status == 200:
                    return
            except OSError:
                pass
            if time.monotonic() > deadline:
                self.stop()
                raise SystemExit("the server did not become ready in 60 s")
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.tmp.cleanup()

    def __enter__(self) -> Server:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def request(port: int, method: str, path: str, body: object = None) -> tuple[int, object]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        data = None if body is None else json.dumps(body).encode()
        conn.request(method, path, body=data, headers={"Content-Type": "application/json"})
        reply = conn.getresponse()
        raw = reply.read()
        return reply.status, (json.loads(raw) if raw else None)
    finally:
        conn.close()


class JsonConnection:
    """One keep-alive HTTP connection to a loopback server, JSON bodies in and out. A
    connection the server closed while it was idle (past its keep-alive timeout, while
    other cases ran) is opened again, as a client would, and counted."""

    def __init__(self, port: int) -> None:
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        self.reconnects = 0

    def call(self, method: str, path: str, body: bytes | None = None, status: int = 200):
        """The reply's JSON (None for an empty body); exits unless it has ``status``."""
        headers = {"Content-Type": "application/json"} if body is not None else {}
        try:
            self.conn.request(method, path, body=body, headers=headers)
            reply = self.conn.getresponse()
        except (BrokenPipeError, ConnectionResetError, http.client.RemoteDisconnected):
            self.conn.close()
            self.reconnects += 1
            self.conn.request(method, path, body=body, headers=headers)
            reply = self.conn.getresponse()
        data = reply.read()
        if reply.status != status:
            raise SystemExit(f"{method} {path}: {reply.status} {data[:300]!r}")
        return json.loads(data) if data else None


def scene_objects(port: int, scene: str) -> list[dict]:
    if scene == "none":
        return []
    if scene == "small":
        spec = {"name": "bench box", "primitive": {"type": "box", "extents": [0.04, 0.04, 0.04]}}
    else:
        spec = {
            "name": "bench sphere 20k",
            "primitive": {"type": "sphere", "radius": 0.03, "subdivisions": 5},
        }
    status, created = request(port, "POST", "/v1/objects", spec)
    assert status == 201, created
    return [{"object_id": created["id"], "pose": IN_GRASP}]


def new_session(port: int, objects: list[dict]) -> str:
    status, body = request(port, "POST", "/v1/sessions", {"objects": objects})
    assert status == 201, body
    return body["session_id"]


# -- a minimal WebSocket client (RFC 6455, text frames, no extensions) -------------------


class RawWebSocket:
    """A blocking WebSocket client on a raw socket: the least client-side cost."""

    def __init__(self, port: int, path: str, timeout: float = 30.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed during the handshake")
            data += chunk
        head, _, self.buf = data.partition(b"\r\n\r\n")
        if not head.startswith(b"HTTP/1.1 101"):
            raise ConnectionError(head.split(b"\r\n", 1)[0].decode())

    def send(self, payload: bytes) -> None:
        n = len(payload)
        if n < 126:
            header = bytes((0x81, 0x80 | n))
        elif n < 65536:
            header = bytes((0x81, 0x80 | 126)) + n.to_bytes(2, "big")
        else:
            header = bytes((0x81, 0x80 | 127)) + n.to_bytes(8, "big")
        mask = os.urandom(4)
        stream = (mask * (n // 4 + 1))[:n]
        masked = (int.from_bytes(payload, "big") ^ int.from_bytes(stream, "big")).to_bytes(n, "big")
        self.sock.sendall(header + mask + masked)

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(max(65536, n - len(self.buf)))
            if not chunk:
                raise ConnectionError("connection closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv(self) -> bytes:
        message = b""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = int.from_bytes(self._read(2), "big")
            elif n == 127:
                n = int.from_bytes(self._read(8), "big")
            payload = self._read(n)
            opcode = b0 & 0x0F
            if opcode == 8:
                code = int.from_bytes(payload[:2], "big") if len(payload) >= 2 else 1005
                raise ConnectionError(f"closed by the server ({code})")
            if opcode == 9:  # ping: answered, as a client must
                self._control(0x8A, payload)
                continue
            if opcode == 10:
                continue
            message += payload
            if b0 & 0x80:
                return message

    def _control(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes((opcode, 0x80 | len(payload))) + mask + masked)

    def close(self) -> None:
        try:
            self.sock.sendall(bytes((0x88, 0x82)) + b"\0\0\0\0" + (1000).to_bytes(2, "big"))
        finally:
            self.sock.close()


# -- 1. latency ------------------------------------------------------------------------


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q / 100.0 * (len(ordered) - 1)))]


def http_latency(port: int, sid: str, n: int, warmup: int) -> tuple[list[float], list[float]]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.connect()
    conn.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    headers = {"Content-Type": "application/json"}
    path = f"/v1/sessions/{sid}/frames"
    trips, engine = [], []
    bodies = [frame_bytes(i) for i in range(n + warmup)]
    for i, body in enumerate(bodies):
        t0 = time.perf_counter()
        conn.request("POST", path, body=body, headers=headers)
        reply = conn.getresponse()
        raw = reply.read()
        dt = time.perf_counter() - t0
        assert reply.status == 200, raw[:300]
        if i >= warmup:
            trips.append(1e3 * dt)
            engine.append(json.loads(raw)["timing_ms"]["total"])
    conn.close()
    return trips, engine


def ws_latency(port: int, sid: str, n: int, warmup: int) -> tuple[list[float], list[float]]:
    trips, engine = [], []
    bodies = [frame_bytes(i) for i in range(n + warmup)]
    ws = RawWebSocket(port, f"/v1/sessions/{sid}/stream")
    try:
        for i, body in enumerate(bodies):
            t0 = time.perf_counter()
            ws.send(body)
            raw = ws.recv()
            dt = time.perf_counter() - t0
            if i >= warmup:
                result = json.loads(raw)
                assert result["type"] == "result", raw[:300]
                trips.append(1e3 * dt)
                engine.append(result["timing_ms"]["total"])
    finally:
        ws.close()
    return trips, engine


def report_latency(name: str, trips: list[float], engine: list[float], target: float) -> dict:
    overhead = [t - e for t, e in zip(trips, engine, strict=True)]
    row = {
        "transport": name,
        "frames": len(trips),
        "round_trip_median_ms": statistics.median(trips),
        "round_trip_p99_ms": _pct(trips, 99),
        "engine_median_ms": statistics.median(engine),
        "engine_p99_ms": _pct(engine, 99),
        "overhead_median_ms": statistics.median(overhead),
        "overhead_p99_ms": _pct(overhead, 99),
        "overhead_target_ms": target,
    }
    ok = "ok" if row["overhead_median_ms"] <= target else "OVER"
    print(
        f"{name:<10} {len(trips):>5}  round trip {row['round_trip_median_ms']:6.2f} / "
        f"{row['round_trip_p99_ms']:6.2f}   engine {row['engine_median_ms']:6.2f} / "
        f"{row['engine_p99_ms']:6.2f}   overhead {row['overhead_median_ms']:5.3f} / "
        f"{row['overhead_p99_ms']:5.3f}  (target median ≤ {target} ms: {ok})"
    )
    return row


# -- 2. load ---------------------------------------------------------------------------


def _paced_client(
    port: int, sid: str, rate: float, seconds: float, start_at: float, phase: float, out
) -> None:
    import websockets.sync.client as ws_client

    latencies: list[float] = []
    late = 0
    period = 1.0 / rate
    bodies = [frame_bytes(i).decode() for i in range(int(rate * seconds) + 2)]
    # the library's defaults, as a real client has them (permessage-deflate included)
    url = f"ws://127.0.0.1:{port}/v1/sessions/{sid}/stream"
    with ws_client.connect(url, open_timeout=60) as ws:
        while time.time() < start_at:
            time.sleep(0.001)
        t_start = time.perf_counter() + phase * period  # this client's clock
        i = 0
        while True:
            due = t_start + i * period
            now = time.perf_counter()
            if now - t_start >= seconds or i >= len(bodies):
                break
            if now < due:
                time.sleep(due - now)
            elif now - due > period:
                late += 1
            t0 = time.perf_counter()
            ws.send(bodies[i])
            ws.recv(timeout=60)
            latencies.append(1e3 * (time.perf_counter() - t0))
            i += 1
        elapsed = time.perf_counter() - t_start
    out.put({"latencies": latencies, "elapsed": elapsed, "late": late})


def server_cpu(pid: int) -> float:
    """CPU seconds so far of the server's processes (the API process and its workers)."""
    total = 0.0
    for p in tree(pid):
        try:
            total += cpu_seconds(p)
        except OSError:  # a process that ended meanwhile
            pass
    return total


def load(
    server: Server, objects: list[dict], clients: int, rate: float, seconds: float, phases: str
) -> dict:
    """``phases``: ``aligned`` (every client sends at the same instants: bursts of
    ``clients`` frames, the worst case) or ``random`` (each client's 90 Hz clock starts
    at a random point of the period, seeded: independent headsets)."""
    port = server.port
    sids = [new_session(port, objects) for _ in range(clients)]
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    start_at = time.time() + 2.0 + 0.2 * clients  # every client connected first
    offsets = [0.0] * clients
    if phases == "random":
        offsets = [random.Random(k).random() for k in range(clients)]
    procs = [
        ctx.Process(
            target=_paced_client, args=(port, sid, rate, seconds, start_at, offsets[k], out)
        )
        for k, sid in enumerate(sids)
    ]
    for p in procs:
        p.start()
    while time.time() < start_at:
        time.sleep(0.01)
    cpu0, wall0 = server_cpu(server.proc.pid), time.perf_counter()
    reports = [out.get(timeout=seconds + 120) for _ in procs]
    cpu = server_cpu(server.proc.pid) - cpu0
    wall = time.perf_counter() - wall0
    for p in procs:
        p.join(timeout=30)
    latencies = [x for r in reports for x in r["latencies"]]
    elapsed = max(r["elapsed"] for r in reports)
    fps = len(latencies) / elapsed
    budget = 1000.0 / rate
    row = {
        "phases": phases,
        "clients": clients,
        "rate_hz": rate,
        "seconds": elapsed,
        "frames": len(latencies),
        "frames_per_s": fps,
        "demanded_per_s": clients * rate,
        "latency_median_ms": statistics.median(latencies),
        "latency_p99_ms": _pct(latencies, 99),
        "within_budget": sum(x <= budget for x in latencies) / len(latencies),
        "late_frames": sum(r["late"] for r in reports),
        "server_cpu_s": cpu,
        "server_cores_busy": cpu / wall,
        "server_cpu_ms_per_frame": 1e3 * cpu / len(latencies),
        "headsets_per_core_at_90hz": len(latencies) / cpu / 90.0,
    }
    print(
        f"load ({phases} phases): {clients} clients × {rate:g} Hz for {elapsed:.1f} s: "
        f"{fps:.0f} frames/s "
        f"({100 * fps / (clients * rate):.0f} % of {clients * rate:g}), latency median "
        f"{row['latency_median_ms']:.2f} ms, p99 {row['latency_p99_ms']:.2f} ms, "
        f"{100 * row['within_budget']:.1f} % within {budget:.1f} ms; server CPU "
        f"{row['server_cpu_ms_per_frame']:.2f} ms per frame ({row['server_cores_busy']:.2f} "
        f"cores busy): {row['headsets_per_core_at_90hz']:.1f} headsets per core at 90 Hz"
    )
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--rate", type=float, default=90.0)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--scene", choices=["small", "none", "big"], default="small")
    parser.add_argument("--no-load", action="store_true", help="only the latency part")
    parser.add_argument(
        "--phases",
        nargs="+",
        choices=["aligned", "random"],
        default=["aligned", "random"],
        help="the clients' 90 Hz clocks: in step (bursts) and/or at random offsets",
    )
    parser.add_argument(
        "--engine-workers",
        type=int,
        default=None,
        help="CGAHAND_ENGINE_WORKERS of the server (default: the server's, one per core)",
    )
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    args = parser.parse_args(argv)
    if args.quick:
        args.frames, args.seconds = 200, 4.0
    figures: dict = {"scene": args.scene, "load_average_before": load_average()}
    print(f"load average before: {' '.join(f'{x:.2f}' for x in figures['load_average_before'])}")
    with Server(args.engine_workers) as server:
        objects = scene_objects(server.port, args.scene)
        workers = "default" if args.engine_workers is None else args.engine_workers
        print(
            f"scene {args.scene!r}: {len(objects)} object(s), engine workers {workers}; "
            f"medians / p99 in ms, {args.frames} frames after 50 warm-up"
        )
        sid = new_session(server.port, objects)
        trips, engine = http_latency(server.port, sid, args.frames, 50)
        figures["http"] = report_latency("HTTP", trips, engine, 1.0)
        sid = new_session(server.port, objects)
        trips, engine = ws_latency(server.port, sid, args.frames, 50)
        figures["websocket"] = report_latency("WebSocket", trips, engine, 0.6)
        if not args.no_load:
            figures["load"] = [
                load(server, objects, args.clients, args.rate, args.seconds, phases)
                for phases in args.phases
            ]
    figures["load_average_after"] = load_average()
    print(f"load average after: {' '.join(f'{x:.2f}' for x in figures['load_average_after'])}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
