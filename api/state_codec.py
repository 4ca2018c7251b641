"""A session's state as bytes, for a store that other processes read (Redis).

``encode_state`` writes a :class:`service.pipeline.SessionState` as one format byte
(:data:`STATE_FORMAT`) and a pickle (protocol 5) of the state: about 10 kB, since the
state leaves the hand models out (its fit keeps only the skeleton it fitted, and
:meth:`service.pipeline.Session.resume` attaches the replica's own models again).
``decode_state`` refuses another format byte (a state written by an incompatible
cgahand) and unpickles with an allow-list: only classes of ``service``, numpy and a few
plain builtins can be named, so bytes planted in the store cannot make a replica call
anything else. The store itself must still be a trusted one (a private network, a
password): whoever can write it can change any session.
"""

from __future__ import annotations

import io
import pickle

from service.pipeline import SessionState

__all__ = ["STATE_FORMAT", "StateFormatError", "decode_state", "encode_state"]

#: Bumped whenever the encoding of a state changes incompatibly.
STATE_FORMAT = 1

_BUILTINS = frozenset(
    {"dict", "list", "tuple", "set", "frozenset", "float", "int", "str", "bytes", "bool",
     "complex", "slice", "bytearray"}
)  # fmt: skip


class StateFormatError(ValueError):
    """Stored bytes that are not a state this version can read."""


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        allowed = (
            module == "service"
            or module.startswith("service.")
            or module == "numpy"
            or module.startswith("numpy.")
            or (module == "builtins" and name in _BUILTINS)
            or (module == "copyreg" and name == "_reconstructor")
            or (module == "collections" and name in ("OrderedDict", "Counter", "defaultdict"))
        )
        if not allowed:
            raise StateFormatError(f"a stored state may not name {module}.{name}")
        return super().find_class(module, name)


def encode_state(state: SessionState) -> bytes:
    """The bytes of ``state``: the format byte, then its pickle."""
    return bytes([STATE_FORMAT]) + pickle.dumps(state, protocol=5)


def decode_state(data: bytes) -> SessionState:
    """The state :func:`encode_state` wrote; :class:`StateFormatError` otherwise."""
    if not data or data[0] != STATE_FORMAT:
        found = data[0] if data else "none"
        raise StateFormatError(f"expected a state of format {STATE_FORMAT}, got format {found}")
    try:
        state = _Unpickler(io.BytesIO(memoryview(data)[1:])).load()
    except StateFormatError:
        raise
    except Exception as exc:  # truncated or corrupt bytes
        raise StateFormatError(f"the stored state cannot be read: {exc}") from None
    if not isinstance(state, SessionState):
        raise StateFormatError(f"expected a SessionState, got {type(state).__name__}")
    return state
