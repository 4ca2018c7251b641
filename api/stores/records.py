"""What the stores keep: the stored forms of an object and a hand, their errors, and
the encoding of an object's arrays (shared by :mod:`api.stores.sqlite` and
:mod:`api.stores.postgres`, the two implementations of one store interface)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any
from urllib.parse import urlsplit

import numpy as np

__all__ = [
    "StoreError",
    "StoreUnavailable",
    "StoredHand",
    "StoredObject",
    "decode_array",
    "describe_url",
    "encode_array",
    "now_iso",
]

_ALLOWED_DTYPES = {"<f8", "<i8"}


class StoreError(RuntimeError):
    """The store cannot be opened or is not one this version understands."""


class StoreUnavailable(StoreError):
    """The store's server does not answer (down, restarting, unreachable): the request
    that needed it is answered 503, and the next one tries again."""


def now_iso() -> str:
    """The current UTC time, ISO 8601 with a ``Z`` (second precision)."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@dataclass(frozen=True)
class StoredObject:
    """An object row with its arrays (``vertices`` (V, 3) float64, ``faces`` (F, 3) int64)."""

    id: str
    name: str
    friction: float
    source: str
    created_at: str
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class StoredHand:
    """A hand row: the original file bytes and what ``load_gltf`` needs."""

    id: str
    name: str
    handedness: str
    file_type: str
    created_at: str
    meta: dict[str, Any]
    data: bytes


def encode_array(array: np.ndarray) -> tuple[str, str, bytes]:
    """``(dtype, shape JSON, raw little-endian bytes)`` of a float64 or int64 array."""
    array = np.ascontiguousarray(array)
    dtype = array.dtype.newbyteorder("<") if array.dtype.byteorder == ">" else array.dtype
    array = array.astype(dtype, copy=False)
    if array.dtype.str not in _ALLOWED_DTYPES:
        raise ValueError(f"cannot store arrays of dtype {array.dtype.str}")
    return array.dtype.str, json.dumps(list(array.shape)), array.tobytes()


def decode_array(dtype: str, shape: str, data: bytes) -> np.ndarray:
    """The array :func:`encode_array` encoded (a copy, writeable)."""
    if dtype not in _ALLOWED_DTYPES:
        raise StoreError(f"stored array has unexpected dtype {dtype!r}")
    dims = tuple(int(d) for d in json.loads(shape))
    return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(dims).copy()


def describe_url(url: str) -> str:
    """``host:port/database`` of a ``postgresql://`` URL, without its credentials."""
    parts = urlsplit(url)
    host = parts.hostname or "localhost"
    port = f":{parts.port}" if parts.port else ""
    return f"{host}{port}{parts.path or '/'}"
