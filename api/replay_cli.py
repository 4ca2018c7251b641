"""``cgahand replay FILE.jsonl``: run a recording locally or against a running server.

The file is JSON Lines, as ``POST /v1/replay`` takes it: an optional header line
(``model``, ``handedness``, ``skinning``, ``thresholds``, ``objects``; and, for this
command only, ``scene: {objects: [...]}`` with objects defined inline as the scenario
files define them, created for the run and deleted after it, and ``recording``, notes
that are ignored), then one frame
a line. Command-line options override the header: ``--model``, ``--skinning``,
``--threshold NAME=VALUE`` and ``--object ID[@x,y,z[,qx,qy,qz,qw]]`` (repeatable;
replaces the header's objects).

Locally the engine runs in this process (hands and objects from the built-ins and,
if it exists, the store of ``CGAHAND_DATA_DIR``). With ``--server URL`` the frames go
one by one to a session on that server over one keep-alive connection (so the
progress is real and no replay limit applies), then the session's summary is read
and the session deleted. Progress goes to stderr, the summary table to stdout.
"""

from __future__ import annotations

import http.client
import json
import os
import sys
import time
import urllib.parse
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO

__all__ = ["Progress", "format_summary", "parse_object_spec", "run_replay"]


class ReplayError(Exception):
    """A failure to report in one line (exit status 1)."""


class Progress:
    """A one-line progress bar, redrawn at most every ``interval`` seconds."""

    def __init__(
        self,
        total: int,
        stream: TextIO | None = None,
        width: int = 30,
        interval: float = 0.1,
        label: str = "replay",
        unit: str = "frames",
    ) -> None:
        self.total, self.width, self.interval = max(total, 1), width, interval
        self.label, self.unit = label, unit
        self.stream = sys.stderr if stream is None else stream
        self.started = time.perf_counter()
        self._drawn = 0.0
        self.done = 0

    def __call__(self, done: int) -> None:
        self.done = done
        now = time.perf_counter()
        if now - self._drawn >= self.interval or done >= self.total:
            self._drawn = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        filled = int(self.width * min(self.done, self.total) / self.total)
        rate = self.done / max(now - self.started, 1e-9)
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(
            f"\r{self.label} [{bar}] {self.done}/{self.total} {self.unit} {rate:6.1f}/s"
        )
        self.stream.flush()

    def close(self) -> None:
        self._draw(time.perf_counter())
        self.stream.write("\n")
        self.stream.flush()


def parse_object_spec(spec: str) -> dict[str, Any]:
    """``ID``, ``ID@x,y,z`` or ``ID@x,y,z,qx,qy,qz,qw`` as ``{object_id, pose}``."""
    object_id, _, where = spec.partition("@")
    if not object_id:
        raise ValueError(f"expected ID[@x,y,z[,qx,qy,qz,qw]], got {spec!r}")
    if not where:
        return {"object_id": object_id}
    try:
        numbers = [float(v) for v in where.split(",")]
    except ValueError:
        raise ValueError(f"expected numbers after '@' in {spec!r}") from None
    if len(numbers) not in (3, 7):
        raise ValueError(f"expected 3 or 7 numbers after '@' in {spec!r}, got {len(numbers)}")
    orientation = numbers[3:] if len(numbers) == 7 else [0.0, 0.0, 0.0, 1.0]
    return {"object_id": object_id, "pose": {"position": numbers[:3], "orientation": orientation}}


def _threshold(spec: str) -> tuple[str, float | int]:
    name, _, value = spec.partition("=")
    if not name or not value:
        raise ValueError(f"expected NAME=VALUE, got {spec!r}")
    number = float(value)
    return name.strip(), int(number) if number.is_integer() and "." not in value else number


def read_recording(path: Path) -> tuple[dict[str, Any], list[str]]:
    """The header (``{}`` if none) and the frame lines (raw JSON text)."""
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8-sig").splitlines() if ln.strip()]
    except OSError as exc:
        raise ReplayError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    header: dict[str, Any] = {}
    if lines:
        try:
            first = json.loads(lines[0])
        except ValueError as exc:
            raise ReplayError(f"{path}: line 1 is not JSON: {exc}") from None
        if isinstance(first, dict) and "hand" not in first:
            header, lines = first, lines[1:]
    if not lines:
        raise ReplayError(f"{path}: no frames")
    return header, lines


def merged_settings(header: dict[str, Any], args: Any) -> dict[str, Any]:
    settings = dict(header)
    if args.model:
        settings["model"] = args.model
    if args.skinning:
        settings["skinning"] = args.skinning
    if args.threshold:
        settings["thresholds"] = {**settings.get("thresholds", {}), **dict(args.threshold)}
    if args.object:
        settings["objects"] = list(args.object)
    return settings


# -- local -----------------------------------------------------------------------------


def _scene_objects(settings: dict[str, Any]) -> list[dict[str, Any]]:
    """Objects defined inline by a recording's header (``scene.objects``): specs with
    ``object_id``, ``primitive`` or ``mesh``, ``friction`` and ``pose``, as the
    scenario files have them. Popped from ``settings``."""
    settings.pop("recording", None)  # a recording's own notes (fps, phases, …)
    scene = settings.pop("scene", None) or {}
    if not isinstance(scene, dict) or not isinstance(scene.get("objects", []), list):
        raise ReplayError("expected the header's `scene` to be {objects: [...]}")
    return list(scene.get("objects", []))


def _run_local(
    settings: dict[str, Any], lines: list[str], progress: Callable[[int], None]
) -> tuple[list[dict], dict]:
    from api.frames import replay_results
    from api.problems import ApiProblem
    from api.replay_input import ReplayInput, parse_jsonl
    from api.scene import resolve_scene
    from api.schemas.frames import frames_handedness
    from api.schemas.sessions import ReplayHeader
    from api.settings import Settings
    from api.stores import HandCatalog, ObjectCatalog, SqliteStore, StoreError, open_store
    from service.errors import EngineError
    from service.pipeline import Session
    from service.scenarios import place_object

    settings = dict(settings)
    inline = _scene_objects(settings)
    try:
        header = ReplayHeader.model_validate(settings)
        body = "\n".join(lines).encode()
        _, frames, line_numbers = parse_jsonl(body, limit=10**9)
    except ApiProblem as exc:
        if not exc.errors:
            raise ReplayError(exc.detail) from None
        items = exc.errors
        shown = "; ".join(f"{'.'.join(map(str, i['loc']))}: {i['msg']}" for i in items[:5])
        raise ReplayError(f"invalid recording: {shown}") from None
    except ValueError as exc:  # pydantic's ValidationError of the header
        raise ReplayError(f"invalid settings: {exc}") from None
    config = Settings()
    path = config.database_path
    if config.database_url is not None:
        try:
            store = open_store(config)
        except StoreError as exc:
            raise ReplayError(str(exc)) from None
    else:
        store = SqliteStore(path if path.is_file() else ":memory:")
    try:
        hands, objects = HandCatalog(store), ObjectCatalog(store, config.max_triangles)
        hands.load()
        objects.load()
        scene = resolve_scene(
            hands,
            objects,
            model=header.model,
            handedness=header.handedness or frames_handedness(frames),
            skinning=header.skinning,
            thresholds=header.thresholds,
            placements=header.objects,
        )
        placed = [*scene.objects, *(place_object(o) for o in inline)]
        session = Session(scene.hand, placed, scene.skinning, scene.thresholds)
        results = []
        for result in replay_results(session, ReplayInput(header, frames, line_numbers)):
            results.append(result.as_dict())
            progress(len(results))
        return results, session.summary()
    except EngineError as exc:
        raise ReplayError(str(exc)) from None
    finally:
        store.close()


# -- remote ----------------------------------------------------------------------------


class _Client:
    """Requests over one keep-alive connection (``http.client``)."""

    def __init__(self, base: str, api_key: str | None, timeout: float = 60.0) -> None:
        url = urllib.parse.urlsplit(base)
        if url.scheme not in ("http", "https") or not url.hostname:
            raise ReplayError(f"expected --server http(s)://host:port, got {base!r}")
        kind = http.client.HTTPSConnection if url.scheme == "https" else http.client.HTTPConnection
        self.conn = kind(url.hostname, url.port, timeout=timeout)
        self.prefix = url.path.rstrip("/")
        self.headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if api_key:
            self.headers["X-API-Key"] = api_key

    def request(self, method: str, path: str, body: bytes | None = None) -> tuple[int, Any]:
        try:
            self.conn.request(method, self.prefix + path, body=body, headers=self.headers)
            reply = self.conn.getresponse()
            data = reply.read()
        except (OSError, http.client.HTTPException) as exc:
            raise ReplayError(f"cannot reach the server: {exc}") from None
        return reply.status, (json.loads(data) if data else None)

    def expect(self, status: int, method: str, path: str, body: bytes | None = None) -> Any:
        got, reply = self.request(method, path, body)
        if got != status:
            detail = reply.get("detail") if isinstance(reply, dict) else reply
            raise ReplayError(f"{method} {path}: {got} {detail}")
        return reply


def _run_remote(
    base: str,
    api_key: str | None,
    settings: dict[str, Any],
    lines: list[str],
    progress: Callable[[int], None],
) -> tuple[list[dict], dict]:
    client = _Client(base, api_key)
    create = dict(settings)
    uploaded = []  # inline scene objects, created on the server for this replay
    for spec in _scene_objects(create):
        body = {k: spec[k] for k in ("primitive", "mesh", "friction") if k in spec}
        body["name"] = spec.get("name", spec.get("object_id", "scene object"))
        made = client.expect(201, "POST", "/v1/objects", json.dumps(body).encode())
        uploaded.append(made["id"])
        create.setdefault("objects", []).append({"object_id": made["id"], "pose": spec.get("pose")})
    if "model" not in create and "handedness" not in create:
        try:
            create["handedness"] = json.loads(lines[0])["hand"]["handedness"]
        except (ValueError, KeyError, TypeError):
            pass
    created = client.expect(201, "POST", "/v1/sessions", json.dumps(create).encode())
    sid = created["session_id"]
    try:
        results = []
        for i, line in enumerate(lines):
            status, reply = client.request("POST", f"/v1/sessions/{sid}/frames", line.encode())
            if status != 200:
                detail = reply.get("detail") if isinstance(reply, dict) else reply
                raise ReplayError(f"frame {i}: {status} {detail}")
            results.append(reply)
            progress(i + 1)
        summary = client.expect(200, "GET", f"/v1/sessions/{sid}")["summary"]
    finally:
        for path in [f"/v1/sessions/{sid}", *(f"/v1/objects/{oid}" for oid in uploaded)]:
            try:
                client.request("DELETE", path)
            except ReplayError:
                pass
        client.conn.close()
    return results, summary


# -- output ----------------------------------------------------------------------------


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} ms"


def format_summary(summary: dict[str, Any], source: str = "") -> str:
    """The summary as a plain-text table."""
    frames, valid = summary.get("frames", 0), summary.get("frames_valid", 0)
    share = f" ({100.0 * valid / frames:.1f} %)" if frames else ""
    rows = [
        ("recording", source),
        ("frames", str(frames)),
        ("frames valid", f"{valid}{share}"),
        ("time to grasp", _ms(summary.get("time_to_grasp_ms"))),
        ("hand state (last)", str(summary.get("hand_state", "-"))),
        ("held (last)", ", ".join(summary.get("held", [])) or "-"),
    ]
    out = [f"{k:<20}{v}" for k, v in rows if v]
    events = summary.get("events", [])
    out.append(f"{'events':<20}{len(events)}")
    for e in events:
        reason = f"  ({e['reason']})" if e.get("reason") else ""
        out.append(
            f"  frame {e.get('frame', '?'):>6}  {_ms(e.get('timestamp_ms')):>12}  "
            f"{e.get('event', '?'):<12} {e.get('object_id', '')}{reason}"
        )
    segments = summary.get("contacts_per_segment", {})
    out.append(f"{'contacts per segment':<20}(frames with a contact)")
    out += [f"  {name:<18}{count:>6}" for name, count in segments.items()] or ["  -"]
    timing = summary.get("mean_timing_ms", {})
    if timing:
        parts = "  ".join(f"{k} {v:.2f}" for k, v in timing.items())
        out.append(f"{'mean timing (ms)':<20}{parts}")
    return "\n".join(out) + "\n"


def _write_results(path: Path, results: Iterable[dict]) -> None:
    with path.open("w", encoding="utf-8") as fh:
        for r in results:
            fh.write(json.dumps(r, separators=(",", ":")) + "\n")


def run_replay(args: Any) -> int:
    """The ``cgahand replay`` command (see :func:`add_parser`)."""
    try:
        header, lines = read_recording(Path(args.file))
        settings = merged_settings(header, args)
        progress = Progress(len(lines), interval=0.0 if args.no_progress else 0.1)
        report = (lambda done: None) if args.no_progress else progress
        if args.server:
            key = args.api_key or os.environ.get("CGAHAND_API_KEY") or None
            results, summary = _run_remote(args.server, key, settings, lines, report)
        else:
            results, summary = _run_local(settings, lines, report)
        if not args.no_progress:
            progress.close()
    except ReplayError as exc:
        sys.stderr.write(f"\ncgahand replay: {exc}\n")
        return 1
    if args.results:
        _write_results(Path(args.results), results)
    if args.json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
    else:
        sys.stdout.write(format_summary(summary, str(args.file)))
    return 0


def _object_arg(value: str) -> dict[str, Any]:
    import argparse

    try:
        return parse_object_spec(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _threshold_arg(value: str) -> tuple[str, float | int]:
    import argparse

    try:
        return _threshold(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(sub: Any) -> None:
    """Register ``replay`` on the ``cgahand`` sub-command parser."""
    p = sub.add_parser(
        "replay",
        help="run a JSONL recording (locally, or against --server) and print its summary",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("file", help="JSON Lines: optional header line, then one frame a line")
    p.add_argument("--server", help="base URL of a running service, e.g. http://127.0.0.1:8000")
    p.add_argument("--api-key", help="API key for --server (default $CGAHAND_API_KEY)")
    p.add_argument("--model", help="hand model id (default: the header's, else built-in)")
    p.add_argument(
        "--skinning",
        choices=["cor", "cga", "dqs", "lbs", "rigid"],
        help="default: the header's, else cor",
    )
    p.add_argument(
        "--object",
        action="append",
        type=_object_arg,
        metavar="ID[@x,y,z[,qx,qy,qz,qw]]",
        help="an object of the scene (repeatable; replaces the header's objects)",
    )
    p.add_argument(
        "--threshold",
        action="append",
        type=_threshold_arg,
        metavar="NAME=VALUE",
        help="override a threshold (repeatable)",
    )
    p.add_argument("--results", metavar="OUT.jsonl", help="write every frame's result here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run_replay)
