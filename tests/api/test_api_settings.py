"""Settings: CGAHAND_* variables, defaults and validation at start."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from api.settings import Settings, describe_error


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch):
    import os

    for name in list(os.environ):
        if name.startswith("CGAHAND_"):
            monkeypatch.delenv(name)


def test_defaults():
    s = Settings()
    assert (s.host, s.port, s.max_body_bytes, s.max_triangles) == (
        "127.0.0.1",
        8000,
        16 * 1024 * 1024,
        500_000,
    )
    assert s.api_key is None and s.cors_origin_list == []
    assert s.database_path.name == "cgahand.sqlite3"


def test_from_environment(monkeypatch, tmp_path):
    for name, value in {
        "HOST": "0.0.0.0",
        "PORT": "9001",
        "DATA_DIR": str(tmp_path),
        "MAX_BODY_BYTES": "2048",
        "MAX_TRIANGLES": "1000",
        "MAX_REPLAY_FRAMES": "50",
        "SESSION_TTL_S": "1.5",
        "MAX_SESSIONS": "3",
        "API_KEY": "abc",
        "MAX_WS_MESSAGE_BYTES": "4096",
        "CORS_ORIGINS": "https://a.example, https://b.example",
    }.items():
        monkeypatch.setenv(f"CGAHAND_{name}", value)
    s = Settings()
    assert (s.host, s.port, s.data_dir, s.max_body_bytes, s.max_triangles) == (
        "0.0.0.0",
        9001,
        tmp_path,
        2048,
        1000,
    )
    assert (s.max_replay_frames, s.session_ttl_s, s.max_sessions, s.max_ws_message_bytes) == (
        50,
        1.5,
        3,
        4096,
    )
    assert s.api_key.get_secret_value() == "abc" and "abc" not in repr(s)
    assert s.cors_origin_list == ["https://a.example", "https://b.example"]


def test_blank_api_key_means_no_auth(monkeypatch):
    monkeypatch.setenv("CGAHAND_API_KEY", "  ")
    assert Settings().api_key is None


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("PORT", "0"),
        ("PORT", "http"),
        ("MAX_BODY_BYTES", "10"),
        ("MAX_TRIANGLES", "0"),
        ("SESSION_TTL_S", "nan"),
        ("SESSION_TTL_S", "-1"),
        ("MAX_SESSIONS", "0"),
        ("API_KEY", "with space"),
        ("LOG_LEVEL", "loud"),
        ("MAX_WS_MESSAGE_BYTES", "1"),
    ],
)
def test_bad_values_are_refused_with_the_variable_named(monkeypatch, name, value):
    monkeypatch.setenv(f"CGAHAND_{name}", value)
    with pytest.raises(ValidationError) as info:
        Settings()
    message = describe_error(info.value)
    assert f"CGAHAND_{name}" in message
    if name == "API_KEY":
        assert value not in message
