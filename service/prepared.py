"""What the engine prepares once per hand model and per object, held explicitly.

A frame needs, besides the joint poses, tables derived from the hand model that cost
far more to build than to use: the skinning tables (:class:`~service.skinning.Skinner`,
with every vertex's centre of rotation for ``cor``), the inverse bind matrices, the
rest skeleton's bone offsets (forward kinematics), the collision tables of the hand's
mesh (:class:`~service.collision.hand.HandTables`) and the ID buffers' face arrays
(:class:`~service.gesture.recognition.GestureArrays`). A :class:`PreparedHand` holds
them; it is built once per model (:func:`prepare_hand`, about 25 ms for the built-in
hand, 15 of them the centres of rotation), owned by whoever owns the model (a catalog,
a caller) and handed to :func:`~service.pipeline.validate_frame` and
:class:`~service.pipeline.Session`, which keep nothing of it anywhere else: when the
model and the prepared hand are dropped, they are freed.

A model fitted to a tracked skeleton (:class:`~service.hand.fit.SkeletonFit`) has its
base model's faces, labels and weights and another rest skin and bind pose:
:meth:`PreparedHand.fitted` shares the base's tables and builds only what differs (the
rest skin in the skinning tables, with the centres of rotation carried along
(:func:`service.centres.carry_centres`), the inverse binds, the bone offsets; about
0.06 ms).

A prepared hand pickles as its model (and its base, for a fitted one) and is prepared
again where it is unpickled, as an object model prepares its collision structures: the
pickle is the model's size, not its tables' (0.37 MB against 3 MB for the built-in
hand), and what arrives in another process is what :func:`prepare_hand` makes there,
each table read-only or writeable as it was made (a table that crossed a pipe out of
band would be read-only, another kernel signature to compile).

The per-frame scratch of the collision queries (refit buffers, the per-object
nearest-triangle memory) is not prepared data: a :class:`~service.collision.HandCollider`
owns it, so every session has its own (:meth:`PreparedHand.collider`) and a stateless
call gets one from its caller or builds one (a few microseconds on shared tables).

Objects need no separate preparation: an :class:`~service.objects.ObjectModel` is built
once and carries its collision structures (``ObjectModel.collision``, prepared when the
model is made and again when it is unpickled), so the object model is the prepared
object (:data:`PreparedObject`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from service.collision.hand import HandCollider, HandTables, hand_tables
from service.gesture.recognition import GestureArrays, gesture_arrays
from service.hand.joints import SEGMENT_LABELS
from service.hand.kinematics import bone_offsets
from service.hand.model import HandModel
from service.objects import ObjectModel
from service.skinning import Skinner, inverse_binds

__all__ = ["PreparedHand", "PreparedObject", "prepare_hand"]

PreparedObject = ObjectModel
"""An object as the engine uses it: an :class:`~service.objects.ObjectModel` (immutable,
its collision structures prepared with it)."""


@dataclass(frozen=True, eq=False)
class PreparedHand:
    """A hand model with everything a frame derives from it (see the module notes).

    Attributes
    ----------
    model : HandModel
    skinner : Skinner
        The skinning tables of ``model``.
    inverse_binds : (25, 4, 4) float64
        ``B_j⁻¹`` of ``model``'s joints (read-only).
    bone_offsets : (25, 4, 4) float64
        ``bind_parent⁻¹ · bind_j`` of ``model`` (read-only): its rest skeleton for
        forward kinematics.
    collision : HandTables
        The collision tables of the mesh (:meth:`collider` builds colliders on them).
    gesture : GestureArrays
        The ID buffers' face arrays.
    base : PreparedHand or None
        For a fitted model, the prepared base model whose tables it shares.
    """

    model: HandModel
    skinner: Skinner
    inverse_binds: np.ndarray
    bone_offsets: np.ndarray
    collision: HandTables
    gesture: GestureArrays
    base: PreparedHand | None = None

    def __reduce__(self):
        # prepared again where it is unpickled (see the module notes)
        if self.base is None:
            return (prepare_hand, (self.model,))
        return (PreparedHand.fitted, (self.base, self.model))

    def collider(self) -> HandCollider:
        """A new collider on this hand's tables, with refit buffers and memory of its own
        (one per session, or per stateless call)."""
        return HandCollider.from_tables(self.collision)

    def fitted(self, model: HandModel) -> PreparedHand:
        """The prepared hand of ``model``, this hand's model fitted to a tracked
        skeleton (same faces, labels and weights; see the module notes): this hand's
        collision tables and gesture arrays, its skinning tables on ``model``'s rest
        skin (:meth:`Skinner.for_rest`), ``model``'s own inverse binds and offsets.

        ``model`` itself gives back this prepared hand.
        """
        base = self.base or self
        if model is base.model:
            return base
        return PreparedHand(
            model=model,
            skinner=base.skinner.for_rest(model),
            inverse_binds=inverse_binds(model),
            bone_offsets=bone_offsets(model),
            collision=base.collision,
            gesture=base.gesture,
            base=base,
        )


def prepare_hand(model: HandModel) -> PreparedHand:
    """Everything a frame derives from ``model``, built once.

    Parameters
    ----------
    model : HandModel

    Returns
    -------
    PreparedHand
    """
    return PreparedHand(
        model=model,
        skinner=Skinner(model),
        inverse_binds=inverse_binds(model),
        bone_offsets=bone_offsets(model),
        collision=hand_tables(model.vertices, model.faces, model.face_labels, SEGMENT_LABELS),
        gesture=gesture_arrays(model),
    )
