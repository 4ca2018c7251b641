"""Service settings from ``CGAHAND_*`` environment variables, validated at start.

Every setting has a default, so ``cgahand serve`` runs with none set. A bad value
stops the service before it binds its port, with a message naming the variable
(``cgahand serve`` prints :func:`describe_error` of the validation error).
"""

from __future__ import annotations

import os
from pathlib import Path

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "describe_error"]

MiB = 1024 * 1024


class Settings(BaseSettings):
    """What the service is configured with (environment variable ``CGAHAND_<NAME>``).

    Attributes
    ----------
    host, port : str, int
        Bind address of ``cgahand serve`` (``0.0.0.0`` in the container image).
    data_dir : Path
        Directory of the SQLite store (``cgahand.sqlite3``); created if missing.
    database_url : str or None
        Unset (default): the catalog in SQLite under ``data_dir``. ``postgresql://…``:
        the catalog in that PostgreSQL database (psycopg 3), shared by every replica;
        its schema is created or checked at start.
    redis_url : str or None
        Unset (default): sessions in this process's memory. ``redis://…``: sessions in
        that Redis, shared by every replica (:mod:`api.shared_sessions`); the engines
        then run in the API process (``engine_workers`` must be 0 or unset).
    max_body_bytes : int
        Largest accepted HTTP request body (default 16 MiB); larger ones get a 413
        before they are read.
    max_triangles : int
        Largest accepted object mesh, triangles (default 500,000).
    max_replay_frames : int
        Longest accepted replay sequence, frames.
    session_ttl_s : float
        Idle time after which a session is dropped, seconds.
    max_sessions : int
        Most live sessions at once.
    api_key : SecretStr or None
        Unset (or blank): no authentication. Set: every ``/v1`` request needs it, as
        ``X-API-Key: <key>`` or ``Authorization: Bearer <key>``.
    max_ws_message_bytes : int
        Largest accepted WebSocket message (passed to uvicorn as ``ws_max_size``).
    cors_origins : str
        Comma-separated origins allowed to call the API from a browser (a WebXR page),
        ``*`` for any; empty (default) sends no CORS headers.
    log_level : str
        ``critical``, ``error``, ``warning``, ``info`` or ``debug``.
    engine_workers : int or None
        Processes the sessions' engines run in (:mod:`api.engine`); 0: in the API
        process; unset (default): one per usable core, 0 on a single core.
    engine_timeout_s : float
        A request to an engine worker that answers nothing for this long (stopped,
        looping) is answered 503 and the worker is restarted (default 10 s).
    bulk_workers : int
        Processes that validate large bodies, build uploads and run replays
        (:mod:`api.bulk`, default 1); 0: the API process's thread pool.
    header_timeout_s : float
        Time a connection has to send a request's headers, from its opening or the end
        of its previous response (default 10 s); then it is answered 408 and closed.
    idle_timeout_s : float
        Time a request body may send nothing before the connection is closed (30 s).
    """

    model_config = SettingsConfigDict(
        env_prefix="CGAHAND_", extra="forbid", validate_default=True, hide_input_in_errors=True
    )

    host: str = Field("127.0.0.1", min_length=1)
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Path("data")
    database_url: str | None = None
    redis_url: str | None = None
    max_body_bytes: int = Field(16 * MiB, ge=1024, le=1024 * MiB)
    max_triangles: int = Field(500_000, ge=1, le=50_000_000)
    max_replay_frames: int = Field(100_000, ge=1)
    session_ttl_s: float = Field(600.0, gt=0, allow_inf_nan=False)
    max_sessions: int = Field(1000, ge=1)
    api_key: SecretStr | None = None
    max_ws_message_bytes: int = Field(1 * MiB, ge=1024, le=1024 * MiB)
    cors_origins: str = ""
    log_level: str = "info"
    engine_workers: int | None = Field(None, ge=0, le=64)
    engine_timeout_s: float = Field(10.0, gt=0, le=3600, allow_inf_nan=False)
    bulk_workers: int = Field(1, ge=0, le=16)
    header_timeout_s: float = Field(10.0, gt=0, le=3600, allow_inf_nan=False)
    idle_timeout_s: float = Field(30.0, gt=0, le=3600, allow_inf_nan=False)

    @field_validator("api_key", mode="before")
    @classmethod
    def _blank_key_is_unset(cls, value: object) -> object:
        if isinstance(value, str) and not value.strip():
            return None
        return value

    @field_validator("api_key")
    @classmethod
    def _key_has_no_blanks(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None:
            secret = value.get_secret_value()
            if secret != secret.strip() or any(ch.isspace() for ch in secret):
                raise ValueError("the API key must not contain whitespace")
        return value

    @field_validator("database_url", "redis_url", mode="before")
    @classmethod
    def _blank_url_is_unset(cls, value: object) -> object:
        if isinstance(value, str) and not value.strip():
            return None
        return value

    @field_validator("database_url")
    @classmethod
    def _postgres_url(cls, value: str | None) -> str | None:
        if value is not None:
            scheme = value.split("://", 1)[0].lower() if "://" in value else ""
            if scheme not in ("postgresql", "postgres"):
                raise ValueError(
                    "expected a postgresql://user:password@host:port/database URL, "
                    f"got one with scheme {scheme or 'none'!r}"
                )
        return value

    @field_validator("redis_url")
    @classmethod
    def _redis_url(cls, value: str | None) -> str | None:
        if value is not None:
            scheme = value.split("://", 1)[0].lower() if "://" in value else ""
            if scheme not in ("redis", "rediss", "unix"):
                raise ValueError(
                    "expected a redis://[:password@]host:port/db URL (rediss:// for TLS), "
                    f"got one with scheme {scheme or 'none'!r}"
                )
        return value

    @model_validator(mode="after")
    def _redis_engines_here(self) -> Settings:
        if self.redis_url is not None and self.engine_workers:
            raise ValueError(
                "CGAHAND_ENGINE_WORKERS must be 0 or unset with CGAHAND_REDIS_URL (sessions "
                "in Redis run in the API process: run one replica per core instead)"
            )
        return self

    @field_validator("log_level")
    @classmethod
    def _known_level(cls, value: str) -> str:
        value = value.strip().lower()
        if value not in ("critical", "error", "warning", "info", "debug"):
            raise ValueError(
                f"expected one of critical, error, warning, info, debug, got {value!r}"
            )
        return value

    @property
    def database_path(self) -> Path:
        """The SQLite file, ``data_dir / "cgahand.sqlite3"``."""
        return self.data_dir / "cgahand.sqlite3"

    @property
    def engine_worker_count(self) -> int:
        """``engine_workers``, with unset resolved for this machine."""
        if self.engine_workers is not None:
            return self.engine_workers
        if self.redis_url is not None:
            return 0  # sessions in Redis run in the API process
        try:
            cores = len(os.sched_getaffinity(0))  # the cores this process may use
        except AttributeError:  # not on Linux
            cores = os.cpu_count() or 1
        return cores if cores > 1 else 0

    @property
    def cors_origin_list(self) -> list[str]:
        """``cors_origins`` split at commas, blanks removed."""
        return [o.strip() for o in self.cors_origins.split(",") if o.strip()]


def describe_error(error: ValidationError) -> str:
    """A one-line-per-problem message for a settings validation error."""
    lines = ["invalid cgahand settings:"]
    for item in error.errors(include_url=False, include_input=False):
        field = ".".join(str(part) for part in item["loc"])
        where = f"CGAHAND_{field.upper()}: " if field else ""
        lines.append(f"  {where}{item['msg'].removeprefix('Value error, ')}")
    return "\n".join(lines)
