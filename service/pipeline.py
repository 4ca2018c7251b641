"""Where a frame goes: pose → skinning → collision → gesture → rules → state.

``validate_frame`` evaluates one frame without memory; a :class:`Session` adds the
hand's state over time (:mod:`service.state`), smooths the tracked joint poses
(:mod:`service.filtering`), moves held objects with the hand and takes frames without a
hand as tracking losses; ``replay`` runs a recorded sequence through a fresh session.
This module orchestrates: it reads the hand (:mod:`service.hand.reader`), runs the
stages (:func:`service.stages.evaluate`) and keeps a session's state
(:class:`SessionState`); the result record and its JSON are :mod:`service.results`'.

Prepared data is explicit: the tables derived from the hand model come from a
:class:`~service.prepared.PreparedHand` the caller hands in (given a bare
:class:`~service.hand.model.HandModel`, they are built for the call or the session), and
a session owns its collider (refit buffers, nearest-triangle memory). Nothing is kept
at module level.

A stateless validation has no history, so its ``hand_state`` is the verdict of the
rules alone: ``manipulating`` when the frame is valid, ``free`` otherwise.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from service.collision import HandCollider
from service.errors import InvalidInput, NotFound
from service.filtering import HandFilterState, OneEuro, filter_hand, palm_pose
from service.hand.fit import SkeletonFit
from service.hand.model import HandModel
from service.hand.reader import HandInput, fitted_hand, hand_poses, read_hand
from service.prepared import PreparedHand, prepare_hand
from service.results import NO_HAND_REASON, FrameResult, pose_dict
from service.rules import RulesResult
from service.skinning import DEFAULT_METHOD
from service.stages import PlacedObject, check_method, evaluate, parse_object_pose
from service.state import HandState, StateTracker, StateUpdate, TrackerMemory, holding_on
from service.thresholds import Thresholds

__all__ = [
    "PlacedObject",
    "Session",
    "SessionState",
    "parse_object_pose",
    "replay",
    "validate_frame",
]


def _prepared(model: HandModel | PreparedHand) -> PreparedHand:
    return model if isinstance(model, PreparedHand) else prepare_hand(model)


def validate_frame(
    model: HandModel | PreparedHand,
    hand: Mapping,
    objects: Sequence[PlacedObject],
    method: str = DEFAULT_METHOD,
    thresholds: Thresholds | None = None,
    timestamp_ms: float | None = None,
    frame: int = 0,
    fit: SkeletonFit | None = None,
    collider: HandCollider | None = None,
) -> FrameResult:
    """Evaluate one frame without temporal state.

    Parameters
    ----------
    model : PreparedHand or HandModel
        The hand, prepared (:func:`~service.prepared.prepare_hand`); a bare model is
        prepared for this call (about 25 ms for the built-in hand, counted in the
        result's ``timing_ms.total``).
    hand : mapping
        The frame's ``hand`` (see :func:`service.hand.reader.read_hand`).
    objects : sequence of PlacedObject
    method : {"cor", "cga", "dqs", "lbs", "rigid"}
    thresholds : Thresholds, optional
    fit : SkeletonFit, optional
        A fit of the model to reuse over calls with one tracked hand (it holds one
        fitted model); default a fit of this frame alone.
    collider : HandCollider, optional
        A collider on the prepared hand's tables to reuse over calls of one thread
        (its memory speeds up the next frames); default one for this call.
    """
    t0 = time.perf_counter()
    prepared = _prepared(model)
    thresholds = thresholds or Thresholds()
    method = check_method(method)
    t_pose = time.perf_counter()
    # the bone offsets are those of the fit's model in use (angles pose its skeleton)
    own = fit is None or fit.model is prepared.model
    hp = hand_poses(prepared.model, hand, fit, offsets=prepared.bone_offsets if own else None)
    timing = {"pose": 1e3 * (time.perf_counter() - t_pose)}
    collider = prepared.collider() if collider is None else collider
    ev = evaluate(prepared.fitted(hp.model), hp, collider, objects, method, thresholds, timing)
    placed = [
        {"object_id": o.id, "held": ev.per_object[o.id].valid, "pose": pose_dict(o.pose)}
        for o in objects
    ]
    ev.timing["total"] = 1e3 * (time.perf_counter() - t0)
    state = HandState.MANIPULATING if ev.primary.valid else HandState.FREE
    return ev.result(frame, timestamp_ms, state, placed)


# -- sessions ------------------------------------------------------------------------


@dataclass(frozen=True)
class SessionState:
    """Everything a session remembers between frames; each accepted frame replaces it
    as a whole (:meth:`Session.process`), nothing changes it in place.

    It is small: the models its ``fit`` refers to (the base and the one in use) are
    shared and immutable, and a pickled state leaves them out (a few kB; the fit
    rebuilds the model in use from the base model and ``fit.skeleton``). A session of
    the same model, objects and settings, in another process say, goes on from it
    exactly as this one does (:meth:`Session.resume`).

    Attributes
    ----------
    object_poses : dict of str to (4, 4) float64
        Each object's pose, in the session's order.
    fit : SkeletonFit
        The model fitted to the tracked skeleton (a copy is updated by each frame).
    tracker : TrackerMemory
        The hand's state over time (:class:`service.state.StateTracker`).
    filter : HandFilterState or None
        The One Euro filter's state (None before the first hand, or when filtering
        is off).
    previous_poses : (25, 4, 4) float64 or None
        The last accepted frame's joint poses (missing joints are inferred from them).
    frames, valid_frames, untracked_frames : int
    first_timestamp, last_timestamp : float or None
    events : tuple of dict
        Every event so far, each with its frame.
    segment_frames : dict of str to int
        Frames with a contact, per segment (``"thumb-DP"``, ``"palm"``, ...).
    timing_totals : dict of str to float
        Milliseconds spent per stage over all frames.
    """

    object_poses: dict[str, np.ndarray]
    fit: SkeletonFit
    tracker: TrackerMemory = field(default_factory=TrackerMemory)
    filter: HandFilterState | None = None
    previous_poses: np.ndarray | None = None
    frames: int = 0
    valid_frames: int = 0
    untracked_frames: int = 0
    first_timestamp: float | None = None
    last_timestamp: float | None = None
    events: tuple[dict, ...] = ()
    segment_frames: dict[str, int] = field(default_factory=dict)
    timing_totals: dict[str, float] = field(default_factory=dict)

    def after(self, ts: float, update: StateUpdate, poses: dict, valid: bool) -> SessionState:
        """This state after an accepted frame at ``ts`` (``poses``: the objects' new
        poses; the frame's tracker memory, fit and filter are set by the caller)."""
        index = self.frames
        return replace(
            self,
            object_poses={**self.object_poses, **poses, **update.held},
            frames=index + 1,
            valid_frames=self.valid_frames + int(valid),
            untracked_frames=self.untracked_frames + int(not update.tracked),
            first_timestamp=ts if self.first_timestamp is None else self.first_timestamp,
            last_timestamp=ts,
            events=self.events + tuple({**e, "frame": index} for e in update.events),
        )


class Session:
    """A hand, its settings and its objects, tracked over time.

    Objects belong to the session; a frame's ``objects`` only move them (unknown ids
    are an error). While an object is held its pose is the hand's, whatever the frame
    says.

    Per frame: the hand is read (joints a frame lacks are inferred from the last accepted
    frame's poses), the tracked joint poses are smoothed by the One Euro filter
    (:func:`service.filtering.filter_hand`, unless ``filter_enabled`` is off) and
    everything after (skinning, collision, gesture, rules, state, the held objects'
    poses) sees the smoothed poses; the model is fitted to the smoothed skeleton
    (:class:`service.hand.fit.SkeletonFit`). A frame whose ``hand`` is null or absent is a
    tracking loss for that frame: it advances the clock (and may move objects) and
    nothing else (:meth:`service.state.StateTracker.untracked`).

    A frame that is refused (``InvalidInput``, ``NotFound``) leaves the session as it
    was: it is checked and evaluated first, and the session's :class:`SessionState` is
    replaced only once it is accepted.

    Parameters
    ----------
    model : PreparedHand or HandModel
        The hand, prepared; a bare model is prepared for the session.
    objects : iterable of PlacedObject
    method, thresholds
        As for :func:`validate_frame`.
    frame_interval_ms : float
        The clock's step for frames without a ``timestamp_ms``.
    """

    def __init__(
        self,
        model: HandModel | PreparedHand,
        objects: Iterable[PlacedObject],
        method: str = DEFAULT_METHOD,
        thresholds: Thresholds | None = None,
        frame_interval_ms: float = 1000.0 / 90.0,
    ) -> None:
        self.prepared = _prepared(model)
        self.method = check_method(method)
        self.thresholds = thresholds or Thresholds()
        self.frame_interval_ms = frame_interval_ms
        self.filter_params = OneEuro.from_thresholds(self.thresholds)
        self.collider = self.prepared.collider()  # its own refit buffers and memory
        self.object_models: dict[str, object] = {}
        poses = {}
        for o in objects:
            if o.id in self.object_models:
                raise InvalidInput(f"object '{o.id}' is listed twice in the session")
            self.object_models[o.id] = o.model
            poses[o.id] = np.array(o.pose, dtype=np.float64)
        self.state = SessionState(object_poses=poses, fit=SkeletonFit(self.prepared.model))
        self._fitted = self.prepared  # the prepared hand of the fit's model in use

    # -- what the session holds --------------------------------------------------------
    @property
    def model(self) -> HandModel:
        return self.prepared.model

    @property
    def objects(self) -> dict[str, PlacedObject]:
        """The session's objects and their current poses, by id (a fresh view)."""
        poses = self.state.object_poses
        return {oid: PlacedObject(m, poses[oid]) for oid, m in self.object_models.items()}

    @property
    def frames(self) -> int:
        return self.state.frames

    @property
    def fit(self) -> SkeletonFit:
        return self.state.fit

    @property
    def tracker(self) -> StateTracker:
        """The hand's state over time (a tracker on the session's memory)."""
        return StateTracker(self.thresholds, self.state.tracker)

    @property
    def filter_state(self) -> HandFilterState | None:
        return self.state.filter

    @property
    def previous_poses(self) -> np.ndarray | None:
        return self.state.previous_poses

    def resume(self, state: SessionState) -> None:
        """Go on from ``state``, a state of a session of the same model, objects and
        settings (unpickled in another process, say: its fit is attached to this
        session's model again, :meth:`service.hand.fit.SkeletonFit.attached`)."""
        if set(state.object_poses) != set(self.object_models):
            raise InvalidInput(
                f"expected a state of the objects {sorted(self.object_models)}, got one of "
                f"{sorted(state.object_poses)}"
            )
        self.state = replace(state, fit=state.fit.attached(self.model))
        self._fitted = self.prepared

    # -- one frame ---------------------------------------------------------------------
    def _timestamp(self, frame: Mapping) -> float:
        """The frame's ``timestamp_ms`` (default: the last one + the frame interval)."""
        last = self.state.last_timestamp
        ts = frame.get("timestamp_ms")
        if ts is None:
            ts = (last or 0.0) + (self.frame_interval_ms if self.state.frames else 0.0)
        if isinstance(ts, bool) or not isinstance(ts, int | float):
            raise InvalidInput(f"expected `timestamp_ms` to be a number, got {type(ts).__name__}")
        ts = float(ts)
        if not math.isfinite(ts):
            raise InvalidInput("expected `timestamp_ms` to be finite")
        if last is not None and ts < last:
            raise InvalidInput(f"expected `timestamp_ms` not to go back in time: {ts} after {last}")
        return ts

    def _object_moves(self, moves: object) -> dict[str, np.ndarray]:
        """The frame's new object poses by id, checked; held objects are not moved (they
        follow the hand). Nothing is applied here."""
        if not isinstance(moves, Sequence) or isinstance(moves, str | bytes):
            raise InvalidInput(f"expected `objects` to be a list, got {type(moves).__name__}")
        held = self.state.tracker.held
        out: dict[str, np.ndarray] = {}
        for i, m in enumerate(moves):
            if not isinstance(m, Mapping) or "object_id" not in m:
                raise InvalidInput(f"expected `objects[{i}]` to be {{object_id, pose}}")
            oid = m["object_id"]
            if oid not in self.object_models:
                raise NotFound(f"object '{oid}' is not part of this session")
            if oid not in held:
                out[oid] = parse_object_pose(m.get("pose"), f"object '{oid}'")
        return out

    def _smoothed(self, poses: np.ndarray, ts: float) -> tuple[np.ndarray, HandFilterState | None]:
        """This frame's filtered joint poses and the filter's next state (not stored)."""
        if not self.thresholds.filter_enabled:
            return poses, None
        return filter_hand(
            self.state.filter,
            poses,
            ts,
            self.filter_params,
            self.model.handedness,
            restart_ms=self.thresholds.tracking_loss_ms,
            fallback_dt_ms=self.frame_interval_ms,
        )

    def _prepared_for(self, model: HandModel) -> PreparedHand:
        """The prepared hand of the fit's model ``model`` (built when the fit refits)."""
        fitted = self._fitted
        return fitted if fitted.model is model else self.prepared.fitted(model)

    def _placed(self, poses: Mapping[str, np.ndarray], held: Iterable[str]) -> list[dict]:
        held = set(held)
        return [
            {"object_id": oid, "held": oid in held, "pose": pose_dict(poses[oid])}
            for oid in self.object_models
        ]

    def process(self, frame: Mapping) -> FrameResult:
        """Evaluate one frame ``{"timestamp_ms"?, "hand"?, "objects"?}`` and advance."""
        t0 = time.perf_counter()
        if not isinstance(frame, Mapping):
            raise InvalidInput(f"expected a frame object, got {type(frame).__name__}")
        ts = self._timestamp(frame)
        moves = self._object_moves(frame.get("objects") or [])
        hand = frame.get("hand")
        if hand is None:
            return self._untracked(ts, moves, t0)
        t_pose = time.perf_counter()
        fit = self.state.fit.copy()  # the session's fit changes only with an accepted frame
        offsets = self._prepared_for(fit.model).bone_offsets
        read = read_hand(fit.model, hand, self.state.previous_poses, offsets=offsets)
        return self._tracked(ts, moves, read, fit, t0, t_pose)

    def _tracked(self, ts, moves, read: HandInput, fit: SkeletonFit, t0, t_pose) -> FrameResult:
        """A frame with a hand, read: filter, fit, the stages, the state; then commit."""
        t_filter = time.perf_counter()
        poses, filter_state = self._smoothed(read.poses, ts)
        t_fit = time.perf_counter()
        hp = fitted_hand(self.model, read, fit, poses)
        timing = {
            "pose": 1e3 * (t_filter - t_pose),
            "filter": 1e3 * (t_fit - t_filter),
            "fit": 1e3 * (time.perf_counter() - t_fit),
        }
        fitted = self._prepared_for(hp.model)
        tracker = self.tracker
        hand_frame = palm_pose(poses, self.model.handedness)
        # held objects are where this frame's hand carries them, for the contacts too
        carried = tracker.carried(ts, hand_frame)
        object_poses = {**self.state.object_poses, **moves, **carried}
        ordered = [PlacedObject(m, object_poses[oid]) for oid, m in self.object_models.items()]
        ev = evaluate(fitted, hp, self.collider, ordered, self.method, self.thresholds, timing)
        t_state = time.perf_counter()
        update = tracker.update(
            ts,
            poses,
            {oid: r.valid for oid, r in ev.per_object.items()},
            object_poses,
            hand_frame,
            holding_on(ev.contacts, self.object_models),
        )
        # accepted: from here on the session changes
        state = self.state.after(ts, update, moves, ev.primary.valid)
        segments = Counter(state.segment_frames)
        for c in ev.contacts:
            segments[c.finger if c.segment is None else f"{c.finger}-{c.segment}"] += 1
        ev.timing["state"] = 1e3 * (time.perf_counter() - t_state)
        placed = self._placed(state.object_poses, update.held)
        ev.timing["total"] = 1e3 * (time.perf_counter() - t0)  # the whole call
        self._commit(replace(state, tracker=tracker.memory, fit=fit, filter=filter_state,
                             previous_poses=poses, segment_frames=dict(segments)),
                     ev.timing, fitted)  # fmt: skip
        return ev.result(
            state.frames - 1,
            ts,
            update.state,
            placed,
            events=[{**e, "frame": state.frames - 1} for e in update.events],
            stability={
                "stable": update.stable,
                "pip_deg": update.pip_deg,
                "phi_deg": update.phi_deg,
            },
            tracking={
                "tracked": True,
                "since_tracked_ms": update.since_tracked_ms,
                "filtered": filter_state is not None and filter_state.samples > 1,
            },
        )

    def _commit(self, state: SessionState, timing: Mapping[str, float], fitted=None) -> None:
        """Make ``state`` the session's, with the frame's ``timing`` added up."""
        totals = Counter(state.timing_totals)
        totals.update(timing)
        self.state = replace(state, timing_totals=dict(totals))
        if fitted is not None:
            self._fitted = fitted

    def _untracked(self, ts: float, moves: dict[str, np.ndarray], t0: float) -> FrameResult:
        """A frame without a hand: the clock advances, held objects stay where they are."""
        tracker = self.tracker
        update = tracker.untracked(ts)
        state = self.state.after(ts, update, moves, False)
        rules = RulesResult(None, False, False, False, False, 0, [], [NO_HAND_REASON])
        placed = self._placed(state.object_poses, update.held)
        timing = {"state": 1e3 * (time.perf_counter() - t0)}
        timing["total"] = timing["state"]
        self._commit(replace(state, tracker=tracker.memory), timing)
        index = state.frames - 1
        return FrameResult(
            frame=index,
            timestamp_ms=ts,
            hand_state=update.state,
            gesture=None,
            contacts=[],
            near=[],
            rules=rules,
            per_object={},
            objects=placed,
            timing_ms=timing,
            events=[{**e, "frame": index} for e in update.events],
            tracking={"input": None, "layout": None, "inferred": [], "tracked": False,
                      "since_tracked_ms": update.since_tracked_ms, "filtered": False},
        )  # fmt: skip

    def summary(self) -> dict:
        """Frames, valid frames, events, time to grasp and contacts per segment."""
        s = self.state
        starts = [e for e in s.events if e["event"] == "grasp_start"]
        to_grasp = None
        if starts and s.first_timestamp is not None:
            to_grasp = starts[0]["timestamp_ms"] - s.first_timestamp
        mean = {k: v / s.frames for k, v in s.timing_totals.items()} if s.frames else {}
        return {
            "frames": s.frames,
            "frames_valid": s.valid_frames,
            "frames_untracked": s.untracked_frames,
            "hand_state": s.tracker.state,
            "events": list(s.events),
            "time_to_grasp_ms": to_grasp,
            "contacts_per_segment": dict(sorted(s.segment_frames.items())),
            "held": sorted(s.tracker.held),
            "objects": [
                {"object_id": oid, "pose": pose_dict(s.object_poses[oid])}
                for oid in self.object_models
            ],
            "mean_timing_ms": {k: round(v, 4) for k, v in mean.items()},
        }


def replay(
    model: HandModel | PreparedHand,
    objects: Iterable[PlacedObject],
    frames: Iterable[Mapping],
    method: str = DEFAULT_METHOD,
    thresholds: Thresholds | None = None,
    progress=None,
) -> tuple[list[FrameResult], dict]:
    """Run a recorded sequence through a fresh session: per-frame results and summary.

    ``progress``, if given, is called with the number of frames done after each one.
    """
    session = Session(model, objects, method, thresholds)
    results = []
    for i, frame in enumerate(frames):
        try:
            results.append(session.process(frame))
        except InvalidInput as exc:
            raise InvalidInput(f"frame {i}: {exc}") from exc
        if progress is not None:
            progress(i + 1)
    return results, session.summary()
