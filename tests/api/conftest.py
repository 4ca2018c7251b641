"""Fixtures for the HTTP API tests: settings on a temporary data directory, clients."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from api_support import HAND_GLB, TestClient, make_settings
from servers_support import PostgresServer, RedisServer, missing_servers

from api.main import create_app
from api.settings import Settings


@pytest.fixture
def settings_factory(tmp_path: Path) -> Callable[..., Settings]:
    def factory(**overrides) -> Settings:
        return make_settings(overrides.pop("data_dir", tmp_path / "data"), **overrides)

    return factory


@pytest.fixture
def client_factory(settings_factory) -> Iterator[Callable[..., TestClient]]:
    """Start apps (lifespan entered) that are shut down at the end of the test."""
    opened: list[TestClient] = []

    def factory(*, raise_server_exceptions: bool = True, **overrides) -> TestClient:
        client = TestClient(
            create_app(settings_factory(**overrides)),
            raise_server_exceptions=raise_server_exceptions,
        )
        client.__enter__()
        opened.append(client)
        return client

    yield factory
    for client in reversed(opened):
        client.__exit__(None, None, None)


@pytest.fixture
def client(client_factory) -> TestClient:
    return client_factory()


@pytest.fixture(scope="session")
def hand_glb() -> bytes:
    return HAND_GLB.read_bytes()


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """One PostgreSQL cluster for the run (:class:`servers_support.PostgresServer`)."""
    server = _started(PostgresServer)
    yield server
    server.close()


@pytest.fixture
def database_url(postgres_server: PostgresServer) -> str:
    """An empty PostgreSQL database of its own for one test."""
    return postgres_server.new_database()


@pytest.fixture
def redis_server() -> Iterator[RedisServer]:
    """A Redis server of one test's own (tests restart it), append-only file on."""
    server = _started(RedisServer)
    yield server
    server.close()


def _started(kind):
    missing = missing_servers()
    if missing:
        pytest.fail(
            f"the tests need {', '.join(missing)}: `make test` installs them "
            "(scripts/test-servers.sh)",
            pytrace=False,
        )
    return kind()
