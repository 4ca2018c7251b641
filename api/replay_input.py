"""The body of ``POST /v1/replay``, parsed and validated (in a bulk worker, :mod:`api.bulk`).

Three ways to send it (:mod:`api.routers.replay` reads the bytes and the form fields):

``application/json``
    ``{model?, handedness?, skinning?, thresholds?, objects?, frames: [frame, ...]}``
    (:class:`~api.schemas.sessions.ReplayRequest`), or a bare array of frames (default
    settings, no objects).
``application/x-ndjson`` (also ``application/jsonl``, ``application/x-jsonlines``)
    JSON Lines: one frame per line; the first line may be a header object, recognised
    by having no ``hand``, with the settings fields (``model``, ``handedness``,
    ``skinning``, ``thresholds``, ``objects``). Blank lines are skipped.
``multipart/form-data``
    ``file``: such a JSONL file; optional form fields ``model``, ``handedness``,
    ``skinning``, ``thresholds`` (a JSON object) and ``objects`` (a JSON array), each
    overriding the file header's field of the same name.

More than ``CGAHAND_MAX_REPLAY_FRAMES`` frames is a 413 (counted before the frames are
validated). Invalid input is the usual 400/422 problem with at most 20 errors and their
count (a JSON array of frames is validated up to its first invalid frame; JSON Lines
up to the 20th invalid line).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import pydantic_core
from pydantic import Field, TypeAdapter, ValidationError

from api.problems import MAX_REPORTED_ERRORS, ApiProblem, validation_problem
from api.schemas.common import ItemName, StrictModel
from api.schemas.frames import FrameIn
from api.schemas.sessions import ReplayHeader, ReplayRequest, SessionSettings
from api.validation import validated

__all__ = ["JSONL_TYPES", "ReplayForm", "ReplayInput", "parse_jsonl", "parse_replay"]

JSONL_TYPES = ("application/x-ndjson", "application/jsonl", "application/x-jsonlines")
_FRAMES = TypeAdapter(Annotated[list[FrameIn], Field(fail_fast=True)])


class ReplayForm(StrictModel):
    """The text fields of a multipart replay (each overrides the file header)."""

    model: ItemName | None = Field(None, examples=["builtin-right"])
    handedness: str | None = Field(None, max_length=16, examples=["right"])
    skinning: str | None = Field(None, max_length=16, examples=["cor"])
    thresholds: str | None = Field(
        None, max_length=10_000, examples=['{"min_contacts": 2}'], description="a JSON object"
    )
    objects: str | None = Field(
        None,
        max_length=1_000_000,
        examples=['[{"object_id": "demo-sphere"}]'],
        description="a JSON array of {object_id, pose}",
    )


@dataclass
class ReplayInput:
    """A validated recording: its settings and frames (and each frame's JSONL line)."""

    settings: SessionSettings
    frames: list[FrameIn]
    lines: list[int] | None = None  # JSONL line of each frame (1-based)

    def where(self, i: int) -> str:
        """``frame i`` or ``frame i (line n)``, for messages."""
        return f"frame {i}" if self.lines is None else f"frame {i} (line {self.lines[i]})"


def _too_many(count: int, limit: int) -> ApiProblem:
    return ApiProblem(
        413,
        f"the recording has {count} frames, more than the limit of {limit} "
        "(CGAHAND_MAX_REPLAY_FRAMES)",
        slug="too-many-frames",
    )


def _no_frames() -> ApiProblem:
    return validation_problem(
        [{"loc": ("body",), "msg": "the recording has no frames", "type": "too_short"}]
    )


def _errors(exc: ValidationError, *prefix: Any) -> list[dict[str, Any]]:
    items = exc.errors(include_url=False, include_input=False, include_context=False)
    for item in items:
        item["loc"] = (*prefix, *item["loc"])
    return items


def parse_jsonl(
    data: bytes, limit: int, header: SessionSettings | None = None
) -> tuple[SessionSettings | None, list[FrameIn], list[int]]:
    """The header (if the first line is one), the frames and their line numbers.

    Raises a 413 problem past ``limit`` frames and a validation problem (422, ``loc``
    ``["body", "line", n, ...]``) for lines that are not valid frames.
    """
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ApiProblem(400, f"the recording is not UTF-8 text: {exc.reason}") from None
    numbered = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
    errors: list[dict[str, Any]] = []
    if numbered:
        n, first = numbered[0]
        try:
            value = pydantic_core.from_json(first)
        except ValueError as exc:
            item = {"loc": ("body", "line", n), "msg": f"malformed JSON: {exc}"}
            raise validation_problem([{**item, "type": "json_invalid"}]) from None
        if isinstance(value, dict) and "hand" not in value:
            try:
                header = ReplayHeader.model_validate(value)
            except ValidationError as exc:
                errors.extend(_errors(exc, "body", "line", n))
            numbered = numbered[1:]
    if len(numbered) > limit:
        raise _too_many(len(numbered), limit)
    frames: list[FrameIn] = []
    bad_lines = 0
    for n, line in numbered:
        try:
            frames.append(FrameIn.model_validate_json(line))
        except ValidationError as exc:
            errors.extend(_errors(exc, "body", "line", n))
            bad_lines += 1
            if bad_lines >= MAX_REPORTED_ERRORS:
                break
    if errors:
        raise validation_problem(errors)
    if not frames:
        raise _no_frames()
    return header, frames, [n for n, _ in numbered]


def _form_settings(form: ReplayForm, header: SessionSettings | None) -> SessionSettings:
    values: dict[str, Any] = header.model_dump(exclude_unset=True) if header else {}
    errors: list[dict[str, Any]] = []
    for name in ("model", "handedness", "skinning"):
        if getattr(form, name) is not None:
            values[name] = getattr(form, name)
    for name in ("thresholds", "objects"):
        raw = getattr(form, name)
        if raw is not None:
            try:
                values[name] = pydantic_core.from_json(raw)
            except ValueError as exc:
                errors.append(
                    {"loc": ("body", name), "msg": f"malformed JSON: {exc}", "type": "json_invalid"}
                )
    if errors:
        raise validation_problem(errors)
    try:
        return ReplayHeader.model_validate(values)
    except ValidationError as exc:
        raise validation_problem(_errors(exc, "body")) from None


def parse_replay(kind: str, data: bytes, form: ReplayForm | None, limit: int) -> ReplayInput:
    """The recording of a replay request.

    Parameters
    ----------
    kind : str
        ``"json"``, ``"jsonl"`` or ``"multipart"`` (its file is JSON Lines).
    data : bytes
        The body (the file's bytes for ``multipart``).
    form : ReplayForm or None
        The multipart text fields.
    limit : int
        ``CGAHAND_MAX_REPLAY_FRAMES``.
    """
    if kind == "jsonl":
        header, frames, lines = parse_jsonl(data, limit)
        return ReplayInput(header or SessionSettings(), frames, lines)
    if kind == "multipart":
        header, frames, lines = parse_jsonl(data, limit)
        return ReplayInput(_form_settings(form or ReplayForm(), header), frames, lines)
    if not data.strip():
        raise ApiProblem(
            400, "the request body is empty; expected a JSON object", slug="malformed-json"
        )
    if data.lstrip()[:1] == b"[":
        try:
            frames = _FRAMES.validate_json(data)
        except ValidationError as exc:
            raise validation_problem(_errors(exc, "body")) from None
        if not frames:
            raise _no_frames()
        if len(frames) > limit:
            raise _too_many(len(frames), limit)
        return ReplayInput(SessionSettings(), frames)
    replay = validated(ReplayRequest, data, ("body",))
    if len(replay.frames) > limit:
        raise _too_many(len(replay.frames), limit)
    return ReplayInput(replay, replay.frames)
