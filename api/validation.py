"""JSON validated against a pydantic model, a failure raised as the API's problem.

The one place where a body, a WebSocket message, a recording's line or an upload's
JSON turns into a model: where it arrives (:mod:`api.bodies`) or in a bulk worker
(:mod:`api.bulk.worker`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from api.problems import validation_problem

__all__ = ["validated"]

Model = TypeVar("Model", bound=BaseModel)


def validated(model: type[Model], data: bytes | str, prefix: Sequence[str | int] = ()) -> Model:
    """``model`` validated from JSON ``data``; a failure raises the 400/422 problem
    (``loc`` prefixed with ``prefix``)."""
    try:
        return model.model_validate_json(data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False, include_input=False, include_context=False)
        raise validation_problem(errors, prefix=prefix) from None
