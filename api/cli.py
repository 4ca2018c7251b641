"""The ``cgahand`` command line."""

from __future__ import annotations

import argparse
import sys

from api.engine_cli import add_parsers as add_engine_parsers
from api.replay_cli import add_parser as add_replay_parser

__all__ = ["main"]


def _redis_problem(url: str) -> str | None:
    """Why the Redis at ``url`` cannot hold the sessions, or None when it answers."""
    try:
        import redis
    except ImportError:
        return "CGAHAND_REDIS_URL needs redis: pip install 'cgahand[scale]'"
    from api.stores.records import describe_url

    client = redis.Redis.from_url(url, socket_connect_timeout=3, socket_timeout=3)
    try:
        client.ping()
    except redis.RedisError as exc:
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return f"cannot reach Redis at {describe_url(url)}: {reason}"
    finally:
        client.close()
    return None


def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from api.connections import timed_http_protocol
    from api.main import create_app
    from api.settings import Settings, describe_error
    from api.stores import StoreError, open_store

    overrides = {k: v for k, v in (("host", args.host), ("port", args.port)) if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        print(describe_error(exc), file=sys.stderr)
        return 2
    try:  # fail here, with one clear line each, rather than in uvicorn's lifespan
        open_store(settings).close()
    except StoreError as exc:
        print(f"cgahand: {exc}", file=sys.stderr)
        return 1
    if settings.redis_url is not None:
        problem = _redis_problem(settings.redis_url)
        if problem is not None:
            print(f"cgahand: {problem}", file=sys.stderr)
            return 1
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        workers=1,
        http=timed_http_protocol(settings.header_timeout_s, settings.idle_timeout_s),
        log_level=settings.log_level,
        access_log=False,
        proxy_headers=True,
        # above the app's own limit, so that an oversized message gets the app's error
        # message and close code 1009 rather than only uvicorn's close
        ws_max_size=2 * settings.max_ws_message_bytes,
        timeout_graceful_shutdown=10,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cgahand", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="run the HTTP service (settings: CGAHAND_* variables)")
    serve.add_argument("--host", default=None, help="bind address (default CGAHAND_HOST)")
    serve.add_argument("--port", type=int, default=None, help="port (default CGAHAND_PORT)")
    serve.set_defaults(func=_serve)
    add_replay_parser(sub)
    add_engine_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
