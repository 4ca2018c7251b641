"""deploy/compose.yaml and its nginx.conf: the promises of the README's "Several
replicas" (the files themselves are run by `docker compose`, not by `make test`)."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from api.settings import Settings

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _compose() -> dict:
    return yaml.safe_load((DEPLOY / "compose.yaml").read_text())


def _defaults(value: str) -> str:
    """``${NAME:-default}`` replaced by its default, as compose does when NAME is unset."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def test_two_replicas_of_one_image_on_redis_and_postgres():
    services = _compose()["services"]
    assert {"api-1", "api-2", "redis", "postgres", "nginx"} <= set(services)
    a, b = services["api-1"], services["api-2"]
    assert a == b and a["image"] == "cgahand:latest" and a["build"]["context"] == ".."
    env = {k: _defaults(str(v)) for k, v in a["environment"].items()}
    assert env["CGAHAND_REDIS_URL"].startswith("redis://redis:6379")
    assert env["CGAHAND_DATABASE_URL"].startswith("postgresql://cgahand:")
    assert "@postgres:5432/cgahand" in env["CGAHAND_DATABASE_URL"]
    settings = Settings(**{k.removeprefix("CGAHAND_").lower(): v for k, v in env.items()})
    assert settings.engine_worker_count == 0  # sessions in Redis run in the API process
    for dep in ("redis", "postgres"):
        assert a["depends_on"][dep]["condition"] == "service_healthy"


def test_redis_keeps_its_append_only_file_and_postgres_its_volume():
    services = _compose()["services"]
    command = services["redis"]["command"]
    assert command[command.index("--appendonly") + 1] == "yes"
    assert any(v.endswith(":/data") for v in services["redis"]["volumes"])
    assert any(v.endswith(":/var/lib/postgresql/data") for v in services["postgres"]["volumes"])
    for name in ("redis", "postgres"):
        assert services[name]["healthcheck"]["test"]


def test_nginx_routes_a_session_by_its_id_to_either_replica():
    nginx = _compose()["services"]["nginx"]
    assert "./nginx.conf:/etc/nginx/nginx.conf:ro" in nginx["volumes"]
    assert nginx["ports"] == ["8000:8000"]
    conf = (DEPLOY / "nginx.conf").read_text()
    assert re.search(r"~\^/v1/sessions/\(\?<sid>\[\^/\]\+\) \$sid;", conf)
    assert "hash $cgahand_route consistent;" in conf
    assert "server api-1:8000" in conf and "server api-2:8000" in conf
    assert "proxy_set_header Upgrade $http_upgrade;" in conf  # the WebSocket stream
    assert conf.count("{") == conf.count("}")
