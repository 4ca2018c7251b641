"""The engine's error tree.

A failed manipulation rule is data in a result, never one of these: these are for
input the engine cannot work with and for ids it does not know.
"""

__all__ = ["Conflict", "EngineError", "InvalidInput", "NotFound"]


class EngineError(Exception):
    """Base of every error the engine raises on purpose."""


class InvalidInput(EngineError, ValueError):
    """The input cannot be used; the message says what was expected and what came."""


class NotFound(EngineError, KeyError):
    """An id (hand model, object, session) that is not known."""

    def __str__(self) -> str:  # KeyError quotes its argument; keep the message plain
        return str(self.args[0]) if self.args else ""


class Conflict(EngineError):
    """The request contradicts the current state (an id already taken, say)."""
