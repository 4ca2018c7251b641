"""Sessions in Redis, against real servers: what a frame pays for shared state, and
the frames per second of one replica against two.

The bench starts a ``redis-server`` (append-only file fsynced every second, as in
``deploy/compose.yaml``) and a PostgreSQL cluster on free loopback ports in
temporary directories (:mod:`servers_support` of the tests; ``make test`` installs
both), and ``cgahand serve`` replicas (engines in the API process), then stops them all.

1. **Per-frame cost.** One client, one keep-alive connection, ``--frames`` frames
   (after 50 warm-up) to a session over ``POST /v1/sessions/{id}/frames`` (joint angles
   on the built-in right hand, the 4 cm box in the grasp), on: a replica with sessions
   in memory (the anchor), a replica with sessions in Redis and the catalog in
   PostgreSQL (the same replica serves every frame: it reads the version, runs the
   frame on its cached engine, commits the state), and two such replicas taking turns
   (each frame's replica resumes the session from the state the other committed).
   Rounds (``--rounds``) take the servers in a rotated order; printed: the median over
   rounds of each round's median round trip, and what is added to the anchor: the
   median over rounds of each round's difference (target for the Redis replica:
   ≤ 0.3 ms added).
2. **Throughput.** ``--clients`` client threads (default 4), each streaming to its own
   session as fast as answers come, for ``--seconds`` s: all against one Redis replica,
   then spread over two (half each), the same clients in the same run. Printed: frames
   per second, with the machine's core count and load average (two replicas can only
   beat one where there is a free core for the second).

Run: ``.venv/bin/python bench/bench_scale.py`` (about a minute; ``--quick`` for a
short run).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import threading
import time
from pathlib import Path

from bench_http import IN_GRASP, JsonConnection, Server, frame_bytes
from procstats import load_average

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "api"))
from servers_support import PostgresServer, RedisServer, missing_servers


class Client:
    """One keep-alive connection, and a session on a server (another may serve it)."""

    def __init__(self, port: int) -> None:
        self.conn = JsonConnection(port)
        self.call = self.conn.call
        self.frame = 0

    def session(self) -> str:
        box = {"name": "bench box", "primitive": {"type": "box", "extents": [0.04] * 3}}
        made = self.call("POST", "/v1/objects", json.dumps(box).encode(), 201)
        body = {"objects": [{"object_id": made["id"], "pose": IN_GRASP}]}
        return self.call("POST", "/v1/sessions", json.dumps(body).encode(), 201)["session_id"]

    def send(self, sid: str) -> float:
        """One frame's round trip, ms."""
        start = time.perf_counter()
        self.call("POST", f"/v1/sessions/{sid}/frames", frame_bytes(self.frame))
        self.frame += 1
        return (time.perf_counter() - start) * 1e3


def _latency(clients: list[Client], sid: str, frames: int) -> float:
    """The median round trip of ``frames`` frames, the clients taken in turn."""
    return statistics.median(clients[i % len(clients)].send(sid) for i in range(frames))


def per_frame_cost(memory: Server, shared: list[Server], frames: int, rounds: int) -> None:
    cases = {
        "in memory": [Client(memory.port)],
        "Redis, one replica": [Client(shared[0].port)],
        "Redis, replicas in turn": [Client(s.port) for s in shared],
    }
    sessions = {name: c[0].session() for name, c in cases.items()}
    for name, clients in cases.items():
        _latency(clients, sessions[name], 50)  # warm-up
    medians: dict[str, list[float]] = {name: [] for name in cases}
    names = list(cases)
    for r in range(rounds):
        for name in names[r % len(names):] + names[: r % len(names)]:
            medians[name].append(_latency(cases[name], sessions[name], frames))
    anchor = medians["in memory"]
    reconnects = sum(c.conn.reconnects for clients in cases.values() for c in clients)
    print(f"per-frame round trip, {frames} frames x {rounds} rounds (median of round medians;")
    print("added: the median over rounds of the round's difference to in memory):")
    for name, values in medians.items():
        m = statistics.median(values)
        added = ""
        if name != "in memory":
            diff = statistics.median(v - a for v, a in zip(values, anchor, strict=True))
            added = f"   added {diff:+.3f} ms"
        print(f"  {name:<24} {m:7.3f} ms  (rounds {min(values):.3f}-{max(values):.3f}){added}")
    if reconnects:
        print(f"  ({reconnects} connection(s) closed by a server while idle were opened again)")


def _stream(port: int, seconds: float, counts: list[int], k: int, start: threading.Event):
    client = Client(port)
    sid = client.session()
    start.wait()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        client.send(sid)
        counts[k] += 1


def throughput(ports: list[int], clients: int, seconds: float) -> float:
    counts = [0] * clients
    start = threading.Event()
    threads = [
        threading.Thread(target=_stream, args=(ports[k % len(ports)], seconds, counts, k, start))
        for k in range(clients)
    ]
    for t in threads:
        t.start()
    time.sleep(1.0)  # every session created
    start.set()
    for t in threads:
        t.join()
    return sum(counts) / seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--quick", action="store_true", help="100 frames x 3, 3 s")
    args = parser.parse_args()
    if args.quick:
        args.frames, args.rounds, args.seconds = 100, 3, 3.0
    missing = missing_servers()
    if missing:
        raise SystemExit(f"needs {', '.join(missing)} (make test installs them)")
    print(f"cores {os.cpu_count()}, load average before: {load_average()}")
    redis_server, postgres = RedisServer(appendfsync="everysec"), PostgresServer()
    # the cases' connections wait for each other's rounds: keep them open meanwhile
    quiet = {"bulk_workers": "0", "header_timeout_s": "3600"}
    shared_env = {"redis_url": redis_server.url, "database_url": postgres.new_database(), **quiet}
    servers: list[Server] = []
    try:
        memory = Server(engine_workers=0, **quiet)
        servers.append(memory)
        shared = [Server(engine_workers=0, **shared_env) for _ in range(2)]
        servers.extend(shared)
        per_frame_cost(memory, shared, args.frames, args.rounds)
        one = throughput([shared[0].port], args.clients, args.seconds)
        two = throughput([s.port for s in shared], args.clients, args.seconds)
        print(f"throughput, {args.clients} clients as fast as answers come, {args.seconds:g} s:")
        print(f"  one Redis replica   {one:8.0f} frames/s")
        print(f"  two Redis replicas  {two:8.0f} frames/s   (x{two / one:.2f})")
        print(f"load average after: {load_average()}")
    finally:
        for server in servers:
            server.stop()
        redis_server.close()
        postgres.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
