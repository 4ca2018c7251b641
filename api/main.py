"""The FastAPI application: ``create_app(settings)``."""

from __future__ import annotations

from fastapi import FastAPI

from api.settings import Settings

__all__ = ["create_app"]


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the application for the given settings (read from the environment if None)."""
    settings = settings or Settings()
    app = FastAPI(title="cgahand", version="0.1.0")
    app.state.settings = settings

    @app.get("/healthz")
    def healthz() -> dict[str, str]:
        return {"status": "ok"}

    return app
