"""A minimal GLB writer for hand-made glTF documents (hostile or truncated files), used
by the tests and by ``bench/bench_hostile.py``."""

from __future__ import annotations

import json
import struct

__all__ = ["glb"]

_JSON, _BIN = 0x4E4F534A, 0x004E4942  # the GLB chunk types


def glb(doc: dict, binary: bytes = b"") -> bytes:
    """A GLB of the JSON document ``doc`` and, when given, one BIN chunk (each chunk
    padded to 4 bytes as the format requires)."""
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    out = struct.pack("<II", len(text), _JSON) + text
    if binary:
        binary += b"\0" * (-len(binary) % 4)
        out += struct.pack("<II", len(binary), _BIN) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(out)) + out
