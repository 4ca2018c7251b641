"""Service settings from ``CGAHAND_*`` environment variables, validated at start."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CGAHAND_", extra="forbid")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=1, le=65535)
    data_dir: Path = Path("data")
    max_body_bytes: int = Field(16 * 1024 * 1024, ge=1024)
    max_triangles: int = Field(500_000, ge=1)
    max_replay_frames: int = Field(100_000, ge=1)
    session_ttl_s: float = Field(600.0, gt=0)
    max_sessions: int = Field(1000, ge=1)
    api_key: str | None = None
