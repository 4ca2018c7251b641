"""Schemas of frames: ``/v1/validate``, ``/v1/sessions``, ``/v1/replay``.

Requests check shape, lengths and finiteness at the boundary (``extra="forbid"``, no
NaN or infinity, fixed-length vectors) and a hand's joint names (one layout of
:mod:`service.hand.layouts`, each joint once); what needs the hand model (unit
quaternions, rigid matrices, anatomical angle ranges, a usable partial hand) is checked
by the engine, which answers 422 with a message naming the joint. The engine gets plain dicts
(:meth:`FrameIn.engine_frame`).
The replies' schemas are :mod:`api.schemas.results`.
"""

from __future__ import annotations

import copy
from typing import Annotated, Any, Literal

from pydantic import (
    ConfigDict,
    Field,
    StringConstraints,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from api.schemas.common import Matrix4, Quaternion, StrictModel, Vec3
from service.errors import InvalidInput
from service.hand.kinematics import DEMO_GRASP
from service.hand.layouts import JOINT_LAYOUTS, LAYOUT_NAMES, webxr_joints
from service.skinning import DEFAULT_METHOD

__all__ = [
    "EXAMPLE_FRAME",
    "EXAMPLE_OBJECTS",
    "JOINT_NAME_CHOICES",
    "MAX_FRAME_OBJECTS",
    "SKINNING_METHODS",
    "FrameIn",
    "HandIn",
    "JointPose",
    "ObjectPlacement",
    "Pose",
    "Skinning",
    "ThresholdsIn",
    "ValidateRequest",
    "frames_handedness",
]

#: Most objects one session or frame may carry.
MAX_FRAME_OBJECTS = 64
SKINNING_METHODS = ("cor", "cga", "dqs", "lbs", "rigid")

Skinning = Annotated[
    Literal["cor", "cga", "dqs", "lbs", "rigid"],
    Field(
        description="skinning method: `cor` (default: rotations blended about centres of "
        "rotation, no bulge at bent joints), `cga` (the paper's motor blending), `dqs` "
        "(dual quaternions), `lbs` (linear blend), `rigid` (each vertex follows one joint)"
    ),
]
ItemId = Annotated[str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200)]
DofName = Annotated[str, StringConstraints(min_length=1, max_length=64)]
Digit = Literal["thumb", "index", "middle", "ring", "pinky"]
Degrees = Annotated[float, Field(ge=-360.0, le=360.0, allow_inf_nan=False)]
TimestampMs = Annotated[
    float,
    Field(
        ge=-1e15,
        le=1e15,
        allow_inf_nan=False,
        description="client time of the frame, milliseconds (non-decreasing in a session)",
    ),
]


class Pose(StrictModel):
    """A rigid pose: ``position`` + ``orientation``, or a column-major ``matrix``."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"position": [0.0, 1.2, -0.3], "orientation": [0.0, 0.0, 0.0, 1.0]}]
        }
    )

    position: Vec3 | None = None
    orientation: Quaternion | None = None
    matrix: Matrix4 | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Pose:
        if self.matrix is not None:
            if self.position is not None or self.orientation is not None:
                raise ValueError("expected either `matrix` or `position`/`orientation`, got both")
        elif self.position is None or self.orientation is None:
            missing = "position" if self.position is None else "orientation"
            raise ValueError(
                f"expected `position` and `orientation` (or a `matrix`); `{missing}` is missing"
            )
        return self


class JointPose(StrictModel):
    """One tracked joint (a WebXR ``XRJointPose``, an OpenXR ``XrHandJointLocationEXT``):
    ``position`` + ``orientation``, a column-major ``matrix``, or ``position`` alone (the
    joint's frame is then derived from the positions); optionally its ``radius``."""

    model_config = ConfigDict(
        json_schema_extra={
            "anyOf": [{"required": ["position"]}, {"required": ["matrix"]}],
            "examples": [
                {"position": [0.0, 1.2, -0.3], "orientation": [0.0, 0.0, 0.0, 1.0]},
                {"position": [0.0, 1.2, -0.3], "radius": 0.01},
            ],
        }
    )

    position: Vec3 | None = None
    orientation: Quaternion | None = None
    matrix: Matrix4 | None = None
    radius: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] | None = Field(
        None, description="joint radius, metres (WebXR `radius`)"
    )

    @model_validator(mode="after")
    def _one_form(self) -> JointPose:
        if self.matrix is not None:
            if self.position is not None or self.orientation is not None:
                raise ValueError("expected either `matrix` or `position`/`orientation`, got both")
        elif self.position is None:
            raise ValueError(
                "expected `position` (with or without `orientation`) or a `matrix`; "
                "`position` is missing"
            )
        return self


#: Every joint name a hand's ``joints`` may use (the three layouts' 26 names each).
JOINT_NAME_CHOICES: list[str] = [n for la in JOINT_LAYOUTS for n in LAYOUT_NAMES[la]]
# documented as the enum; checked by the validator below, whose message lists the layouts
JointKey = Annotated[
    str,
    StringConstraints(min_length=1, max_length=64),
    WithJsonSchema({"type": "string", "enum": JOINT_NAME_CHOICES}),
]
_ONE_HAND_FORM = [{"required": ["joints"]}, {"required": ["landmarks"]}, {"required": ["angles"]}]


class HandIn(StrictModel):
    """A hand: tracked joints, MediaPipe landmarks, or joint angles plus a wrist pose.

    ``joints``: joint poses by name, under the names of one layout (WebXR
    ``index-finger-tip``, OpenXR ``XR_HAND_JOINT_INDEX_TIP_EXT``, Unity XR Hands
    ``IndexTip``; 25 joints plus the optional palm); a joint may be ``null`` or absent
    (not tracked: inferred, listed in the result's ``tracking.inferred``) while the
    wrist, the thumb tip and the index finger tip are there, and may give its position
    alone. ``landmarks``: MediaPipe's 21 hand landmarks ``[x, y, z]`` in metres, in
    MediaPipe's order (world landmarks, or any metric right-handed frame). ``angles``:
    ``{digit: {dof: degrees}}`` (digits ``thumb``, ``index``, ``middle``, ``ring``,
    ``pinky``; finger dofs ``mcp_flexion``, ``mcp_abduction``, ``pip_flexion``,
    ``dip_flexion``; thumb dofs ``cmc_flexion``, ``cmc_abduction``, ``mcp_flexion``,
    ``ip_flexion``; missing ones are 0), posed on the hand model's own skeleton from
    ``wrist``. ``handedness`` is the chirality of the coordinates sent (MediaPipe labels
    hands as if the image were mirrored: send the other label with its landmarks).
    """

    model_config = ConfigDict(json_schema_extra={"oneOf": _ONE_HAND_FORM})

    handedness: Literal["left", "right"]
    joints: dict[JointKey, JointPose | None] | None = Field(
        None,
        max_length=32,
        description="joint name -> pose (or null: not tracked), the names of one layout",
    )
    landmarks: list[Vec3] | None = Field(
        None,
        min_length=21,
        max_length=21,
        description="MediaPipe's 21 hand landmarks [x, y, z], metres, in MediaPipe's order",
    )
    angles: dict[Digit, dict[DofName, Degrees]] | None = Field(None, max_length=5)
    wrist: Pose | None = Field(None, description="the wrist's pose (angles only); default rest")
    layout: Literal["webxr", "openxr", "unity", "mediapipe"] | None = Field(
        None,
        description="the layout the hand uses, checked when given (joints: the names "
        "tell; landmarks: `mediapipe`)",
    )
    coordinates: Literal["right-handed", "unity"] | None = Field(
        None,
        description="`right-handed` (default: any right-handed frame in metres) or `unity` "
        "(Unity's left-handed world: converted on arrival by negating z)",
    )

    @field_validator("joints")
    @classmethod
    def _one_layout(cls, joints: dict | None) -> dict | None:
        if joints is not None:
            try:
                webxr_joints(joints)
            except InvalidInput as exc:
                raise ValueError(str(exc)) from None
        return joints

    @model_validator(mode="after")
    def _one_input(self) -> HandIn:
        given = [f for f in ("joints", "landmarks", "angles") if getattr(self, f) is not None]
        if len(given) != 1:
            raise ValueError("expected exactly one of `joints`, `landmarks` and `angles`")
        if self.wrist is not None and self.angles is None:
            raise ValueError("`wrist` goes with `angles`; with `joints` the wrist is a joint")
        if self.angles is not None:
            if any(len(d) > 8 for d in self.angles.values()):
                raise ValueError("expected at most 4 angles per digit")
            if self.layout is not None or self.coordinates is not None:
                raise ValueError("`layout` and `coordinates` go with `joints` or `landmarks`")
        if self.landmarks is not None and self.layout not in (None, "mediapipe"):
            raise ValueError(f"expected `layout` 'mediapipe' with `landmarks`, got {self.layout!r}")
        if self.joints is not None and self.layout == "mediapipe":
            raise ValueError("layout 'mediapipe' goes with `landmarks`, not `joints`")
        return self


class ObjectPlacement(StrictModel):
    """An object from the object store and its pose (default: identity)."""

    object_id: ItemId = Field(examples=["demo-sphere"])
    pose: Pose | None = None


class ThresholdsIn(StrictModel):
    """Any subset of the thresholds (service.thresholds); the others keep their defaults.

    The temporal ones act in sessions: the One Euro filter of the joint poses
    (``filter_*``), the release hysteresis and the tracking loss.
    """

    min_contacts: int | None = Field(None, ge=1, le=16, description="rule 2 (default 3)")
    mismatch_limit: int | None = Field(
        None, ge=0, le=18,
        description="gesture: most Table 1 cells off the nearest allowed template (default 18, "
        "no limit)",
    )  # fmt: skip
    visibility_threshold: float | None = Field(None, ge=0.0, le=1.0, allow_inf_nan=False)
    delta_var: float | None = Field(None, ge=0.0, le=100.0, allow_inf_nan=False)
    stability_frames: int | None = Field(None, ge=1, le=1000)
    stable_angle_deg: float | None = Field(None, ge=0.0, le=90.0, allow_inf_nan=False)
    quarter_range: float | None = Field(None, ge=0.0, le=1.0, allow_inf_nan=False)
    hysteresis_frames: int | None = Field(None, ge=0, le=10_000)
    hysteresis_ms: float | None = Field(None, ge=0.0, le=600_000.0, allow_inf_nan=False)
    grip_hysteresis_ms: float | None = Field(
        None,
        ge=0.0,
        le=600_000.0,
        allow_inf_nan=False,
        description="a held object whose rules fail while the hand is closed and two digits "
        "touch it survives this long, ms (default 1000)",
    )
    contact_margin: float | None = Field(None, ge=0.0, le=0.1, allow_inf_nan=False)
    grip_curl_min_deg: float | None = Field(
        None, ge=-90.0, le=270.0, allow_inf_nan=False,
        description="posture: least total flexion of a gripping finger, degrees (default 60)",
    )  # fmt: skip
    grip_curl_max_deg: float | None = Field(
        None, ge=-90.0, le=270.0, allow_inf_nan=False,
        description="posture: most total flexion of a gripping finger (beyond: a fist; 215)",
    )  # fmt: skip
    power_curl_deg: float | None = Field(
        None, ge=-90.0, le=270.0, allow_inf_nan=False,
        description="posture: least mean curl of index, middle, ring of a power grip (95)",
    )  # fmt: skip
    pinch_aperture: float | None = Field(
        None, ge=0.0, le=5.0, allow_inf_nan=False,
        description="posture: most thumb–index tip distance of a pinch, palm lengths (0.40)",
    )  # fmt: skip
    power_aperture: float | None = Field(
        None, ge=0.0, le=5.0, allow_inf_nan=False,
        description="posture: most mean thumb–fingertip distance of a power grip (0.85)",
    )  # fmt: skip
    thumb_opposition: float | None = Field(
        None, ge=-5.0, le=5.0, allow_inf_nan=False,
        description="posture: most radial offset of the thumb tip past the index knuckle, "
        "palm lengths, for an opposed thumb (0.08)",
    )  # fmt: skip
    filter_enabled: bool | None = Field(
        None, description="sessions smooth the joint poses with the One Euro filter (default true)"
    )
    filter_min_cutoff_hz: float | None = Field(
        None, ge=0.01, le=1000.0, allow_inf_nan=False, description="cutoff at rest, Hz (default 1)"
    )
    filter_beta: float | None = Field(
        None,
        ge=0.0,
        le=10_000.0,
        allow_inf_nan=False,
        description="cutoff added per m/s of joint speed, Hz·s/m (default 20)",
    )
    filter_beta_rotation: float | None = Field(
        None,
        ge=0.0,
        le=10_000.0,
        allow_inf_nan=False,
        description="cutoff added per rad/s of joint angular speed, Hz·s/rad (default 5)",
    )
    filter_d_cutoff_hz: float | None = Field(
        None,
        ge=0.01,
        le=1000.0,
        allow_inf_nan=False,
        description="cutoff of the filter's speed estimate, Hz (default 1)",
    )
    tracking_loss_ms: float | None = Field(
        None,
        ge=1.0,
        le=600_000.0,
        allow_inf_nan=False,
        description="a hand unseen for longer is lost: held objects are released with a "
        "`tracking_lost` event, ms (default 400)",
    )

    def overrides(self) -> dict[str, float | int | bool]:
        return self.model_dump(exclude_none=True)


# -- examples (checked by the tests: they are accepted and the first one is valid) -------

#: The documented example frame: the built-in right hand in the package's power grasp
#: (independent of the presets in examples/poses, so that it keeps validating).
EXAMPLE_FRAME: dict[str, Any] = {
    "timestamp_ms": 0.0,
    "hand": {
        "handedness": "right",
        "angles": copy.deepcopy(DEMO_GRASP),
        "wrist": {"position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]},
    },
}
#: The demo sphere (r 30 mm) where the grasp preset closes around it.
EXAMPLE_OBJECTS: list[dict[str, Any]] = [
    {
        "object_id": "demo-sphere",
        "pose": {"position": [-0.04, -0.08, -0.08], "orientation": [0.0, 0.0, 0.0, 1.0]},
    }
]


class FrameIn(StrictModel):
    """One frame: the hand and (optionally) object poses.

    In a session (and a replay) ``hand`` may be null or absent: the hand was not tracked
    this frame. Such a frame advances the session's clock (held objects stay held where
    they are) until the hand has been unseen for ``tracking_loss_ms``, when they are
    released with a ``tracking_lost`` event. ``POST /v1/validate`` needs a hand.
    """

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                EXAMPLE_FRAME,
                {
                    "timestamp_ms": 11.1,
                    "hand": {"handedness": "right", "angles": {"index": {"pip_flexion": 30}}},
                    "objects": [
                        {
                            "object_id": "demo-sphere",
                            "pose": {
                                "position": [-0.04, -0.08, -0.08],
                                "orientation": [0.0, 0.0, 0.0, 1.0],
                            },
                        }
                    ],
                },
            ]
        }
    )

    timestamp_ms: TimestampMs | None = None
    hand: HandIn | None = Field(
        None, description="the tracked hand; null or absent: not tracked this frame (sessions)"
    )
    objects: list[ObjectPlacement] = Field(
        default_factory=list, max_length=MAX_FRAME_OBJECTS, fail_fast=True
    )  # fail_fast: a hostile list stops at its first bad item, not after all of them

    def engine_frame(self) -> dict[str, Any]:
        """The plain dict :meth:`service.pipeline.Session.process` takes."""
        hand = None if self.hand is None else self.hand.model_dump(exclude_none=True)
        frame: dict[str, Any] = {"hand": hand}
        if self.timestamp_ms is not None:
            frame["timestamp_ms"] = self.timestamp_ms
        if self.objects:
            frame["objects"] = [o.model_dump(exclude_none=True) for o in self.objects]
        return frame


class ValidateRequest(FrameIn):
    """``POST /v1/validate``: a frame plus the settings a session would have."""

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {**EXAMPLE_FRAME, "objects": EXAMPLE_OBJECTS},
                {
                    **EXAMPLE_FRAME,
                    "model": "builtin-right",
                    "skinning": "dqs",
                    "thresholds": {"min_contacts": 2},
                    "objects": [
                        {
                            "object_id": "demo-cuboid",
                            "pose": {
                                "position": [0.0, -0.05, -0.07],
                                "orientation": [0.0, 0.0, 0.0, 1.0],
                            },
                        }
                    ],
                },
            ]
        }
    )

    hand: HandIn  # a stateless validation needs a hand
    model: ItemId | None = Field(
        None, description="hand model id (GET /v1/hands); default the built-in of `handedness`"
    )
    skinning: Skinning = DEFAULT_METHOD
    thresholds: ThresholdsIn | None = None


def frames_handedness(frames: list[FrameIn]) -> str | None:
    """The handedness of the first frame that has a hand (None: no frame has one)."""
    return next((f.hand.handedness for f in frames if f.hand is not None), None)
