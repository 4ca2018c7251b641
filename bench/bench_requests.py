"""Round trip of the requests that are not a session's frames, against real uvicorn
processes: ``POST /v1/validate`` (one frame, stateless) and session creation
(``POST /v1/sessions``, then its ``DELETE``, timed apart), and the validation with the
skinned hand in the reply (``?include=mesh``, where the tree has it).

Each server (``cgahand serve`` of this tree and of every ``--root``, started side by
side on free loopback ports, temporary data directories) gets the same 4 cm box in
the grasp and the same requests over one keep-alive connection: per round and per
server ``--requests`` of each kind, one after the other, the servers taken in turn and
in a rotated order each round. The anchor is ``GET /healthz`` on the same connection
in the same round (the transport and the framework, no engine). Printed: per server
and kind, the median over the rounds of each round's median (ms), the range of the
rounds' medians, the ratio to the anchor, and with several servers the ratio to the
first one (this tree).

Run: ``.venv/bin/python bench/bench_requests.py`` (about a minute); compare with
another checkout, e.g. ``git worktree add /tmp/base main`` then ``--root /tmp/base``.
``--engine-workers N`` sets the servers' ``CGAHAND_ENGINE_WORKERS`` (default 0:
sessions in the API process, where creating one costs what its engine builds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from bench_http import GRASP, IN_GRASP, ROOT, JsonConnection, Server
from procstats import load_average

KINDS = ("healthz", "validate", "validate+mesh", "create", "delete")


def _body(objects: list[dict]) -> bytes:
    angles = {d: {k: 0.9 * v for k, v in dofs.items()} for d, dofs in GRASP.items()}
    hand = {"handedness": "right", "angles": angles}
    return json.dumps({"hand": hand, "objects": objects}).encode()


class Client:
    """One keep-alive connection to a server, with its scene."""

    def __init__(self, server: Server) -> None:
        self.conn = JsonConnection(server.port)
        self.call = self.conn.call
        box = {"name": "bench box", "primitive": {"type": "box", "extents": [0.04] * 3}}
        created = self.call("POST", "/v1/objects", json.dumps(box).encode(), 201)
        self.objects = [{"object_id": created["id"], "pose": IN_GRASP}]
        self.validate = _body(self.objects)
        self.session = json.dumps({"objects": self.objects}).encode()
        # a tree older than include=mesh ignores the parameter: that kind is left out
        reply = self.call("POST", "/v1/validate?include=mesh", self.validate)
        self.mesh = "mesh" in reply

    def timed(self, method: str, path: str, body: bytes | None = None, status: int = 200):
        start = time.perf_counter()
        value = self.call(method, path, body, status)
        return (time.perf_counter() - start) * 1e3, value

    def round(self, n: int) -> dict[str, float]:
        """The median round trip (ms) of ``n`` requests of each kind."""
        times: dict[str, list[float]] = {kind: [] for kind in KINDS}
        for _ in range(n):
            times["healthz"].append(self.timed("GET", "/healthz")[0])
            times["validate"].append(self.timed("POST", "/v1/validate", self.validate)[0])
            if self.mesh:
                path = "/v1/validate?include=mesh"
                times["validate+mesh"].append(self.timed("POST", path, self.validate)[0])
            ms, made = self.timed("POST", "/v1/sessions", self.session, 201)
            times["create"].append(ms)
            path = f"/v1/sessions/{made['session_id']}"
            times["delete"].append(self.timed("DELETE", path, None, 204)[0])
        return {kind: statistics.median(values) for kind, values in times.items() if values}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--root",
        action="append",
        default=[],
        type=Path,
        help="another checkout to measure beside this tree (repeatable)",
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--requests", type=int, default=60, help="of each kind per round")
    parser.add_argument("--engine-workers", type=int, default=0)
    args = parser.parse_args(argv)
    roots = [ROOT, *(r.resolve() for r in args.root)]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in load_average())}")
    servers = [Server(args.engine_workers, root=root) for root in roots]
    try:
        clients = [Client(s) for s in servers]
        for c in clients:
            c.round(10)  # warm-up
        rounds: list[list[dict[str, float]]] = [[] for _ in roots]
        for r in range(args.rounds):
            for k in range(len(roots)):
                i = (r + k) % len(roots)
                rounds[i].append(clients[i].round(args.requests))
    finally:
        for s in servers:
            s.stop()
    print(
        f"engine workers {args.engine_workers}; {args.rounds} rounds of {args.requests} "
        "requests of each kind; median of the rounds' medians [range], ms"
    )
    first: dict[str, float] = {}
    for root, per_round in zip(roots, rounds, strict=True):
        print(f"{root}:")
        for kind in KINDS:
            values = [m[kind] for m in per_round if kind in m]
            if not values:
                continue
            anchor = [m[kind] / m["healthz"] for m in per_round if kind in m]
            median = statistics.median(values)
            first.setdefault(kind, median)
            line = (
                f"  {kind:<14}{median:8.3f}  [{min(values):.3f} – {max(values):.3f}]"
                f"  ×{statistics.median(anchor):5.2f} healthz"
            )
            if root != roots[0]:
                line += f"  ×{median / first[kind]:5.2f} of this tree"
            print(line)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in load_average())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
