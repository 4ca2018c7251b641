"""JSON bodies as compact UTF-8 bytes (results, problems, stream messages)."""

from __future__ import annotations

import json
import math
from typing import Any

from starlette.responses import JSONResponse

__all__ = ["JsonBytesResponse", "json_bytes"]


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def json_bytes(content: Any) -> bytes:
    """Compact UTF-8 JSON; a non-finite float (JSON has none) is written as null."""
    try:
        text = json.dumps(content, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    except ValueError:
        text = json.dumps(
            _finite(content), ensure_ascii=False, allow_nan=False, separators=(",", ":")
        )
    return text.encode("utf-8")


class JsonBytesResponse(JSONResponse):
    """A JSON response rendered by :func:`json_bytes` (no validation on the way out)."""

    media_type = "application/json"

    def render(self, content: Any) -> bytes:
        return json_bytes(content)
