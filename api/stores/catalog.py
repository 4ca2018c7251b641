"""In-memory catalogs of objects and hands over the store (SQLite or PostgreSQL).

A catalog holds every usable model, prepared, in memory: built-ins (the demo
objects, the built-in hands) made at start, uploads persisted first and cached only
once their transaction committed. :meth:`load` rebuilds the uploads from the store
(objects through :func:`service.objects.from_mesh`, which rebuilds the sphere tree
and the collision structures; hands through the glTF importer). Whether uploaded or
loaded, an object in the catalog is prepared (:attr:`service.objects.ObjectModel.collision`)
and a hand is held as its :class:`service.prepared.PreparedHand` (built once, about
25 ms): no frame, validation or session builds anything for either, and deleting an
upload drops the catalog's only reference to it (it is freed once the sessions using
it are gone). A stored row that no longer loads is skipped and reported in
:attr:`load_errors` rather than keeping the service from starting.

Over a shared store (PostgreSQL, :attr:`store.shared`), other replicas upload and
delete too, so the catalog keeps no list of its own for long: an id it does not hold
is looked up in the store by id and prepared then (once per replica), an upload it
holds is checked to be still stored before it is used (one query by primary key; a
built-in never is), and a listing reconciles with the store's ids. An upload through
one replica is thus usable through every other at once, and a deletion through one
is a 404 through every other at once; a session created before keeps its models.

``app.state.objects`` and ``app.state.hands`` are the two catalogs; engine code asks
them for what it runs with (``objects.model(id)``, ``hands.hand(id)``,
``hands.default(side)``).
"""

from __future__ import annotations

import dataclasses
import logging
import re
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from api.stores.records import StoredHand, StoredObject, StoreError, now_iso
from service.errors import Conflict, InvalidInput, NotFound
from service.hand import HandModel, default_hand, load_gltf
from service.objects import CleaningReport, ObjectModel, from_mesh, from_primitive
from service.prepared import PreparedHand, prepare_hand

__all__ = ["DEMO_OBJECTS", "HandCatalog", "HandEntry", "ObjectCatalog", "ObjectEntry"]

log = logging.getLogger("cgahand.store")

#: The paper's three test objects, μ 0.5, always present and not deletable.
DEMO_OBJECTS: dict[str, tuple[str, dict]] = {
    "demo-cuboid": ("cuboid 60 × 60 × 120 mm", {"type": "box", "extents": [0.06, 0.06, 0.12]}),
    "demo-sphere": ("sphere r 30 mm", {"type": "sphere", "radius": 0.03}),
    "demo-cylinder": (
        "cylinder r 20 mm, h 150 mm",
        {"type": "cylinder", "radius": 0.02, "height": 0.15},
    ),
}
DEMO_FRICTION = 0.5


@dataclass(frozen=True)
class ObjectEntry:
    """An object model with what the API reports beside it."""

    model: ObjectModel
    builtin: bool
    created_at: str


@dataclass(frozen=True)
class HandEntry:
    """A prepared hand with what the API reports beside it."""

    hand: PreparedHand
    builtin: bool
    created_at: str
    source: str  # "builtin" or "upload:glb" / "upload:gltf"

    @property
    def model(self) -> HandModel:
        return self.hand.model


_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f]")


def _cleaning_dict(report: CleaningReport) -> dict[str, int]:
    return {f.name: int(getattr(report, f.name)) for f in dataclasses.fields(report)}


class _Catalog:
    kind = "item"

    def __init__(self, store) -> None:
        self.store = store
        self._entries: dict = {}
        self._lock = threading.Lock()
        self.load_errors: list[str] = []
        self.loaded = False

    def _put(self, key: str, entry) -> None:
        with self._lock:
            self._entries[key] = entry

    def get(self, item_id: str):
        """The entry for ``item_id``; :class:`NotFound` naming it otherwise."""
        entry = self._entries.get(item_id)
        if self.store.shared and (entry is None or not entry.builtin):
            entry = self._current(item_id, entry)
        if entry is None:
            raise NotFound(f"no {self.kind} with id {item_id!r} (GET /v1/{self.kind}s lists them)")
        return entry

    def _current(self, item_id: str, entry):
        """Over a shared store: ``entry`` if it is still stored, else what the store has
        under ``item_id`` now (prepared and kept), else None."""
        if entry is not None:
            if self.store.exists(self.kind, item_id):
                return entry
            with self._lock:
                self._entries.pop(item_id, None)  # deleted through another replica
            return None
        fetched = self._fetch(item_id)
        if fetched is not None:
            self._put(item_id, fetched)
        return fetched

    def _fetch(self, item_id: str):
        """The entry of the stored row ``item_id``, prepared; None if there is none or
        it no longer loads (logged)."""
        raise NotImplementedError

    def entries(self) -> list:
        """Built-ins first, then uploads, oldest first (over a shared store, what it
        holds now)."""
        if self.store.shared:
            stored = self.store.ids(self.kind)
            with self._lock:
                gone = [k for k, e in self._entries.items() if not e.builtin and k not in stored]
                for key in gone:
                    del self._entries[key]
            for key in stored - set(self._entries):
                fetched = self._fetch(key)
                if fetched is not None:
                    self._put(key, fetched)
        with self._lock:
            values = list(self._entries.values())
        return sorted(values, key=lambda e: (not e.builtin, e.created_at))

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, item_id: object) -> bool:
        return item_id in self._entries

    def _remove(self, item_id: str, delete: Callable[[str], bool]) -> None:
        entry = self.get(item_id)
        if entry.builtin:
            raise Conflict(f"{self.kind} {item_id!r} is built in and cannot be deleted")
        delete(item_id)
        with self._lock:
            self._entries.pop(item_id, None)


class ObjectCatalog(_Catalog):
    """Objects: the demo objects plus uploads (``app.state.objects``)."""

    kind = "object"

    def __init__(self, store, max_triangles: int) -> None:
        super().__init__(store)
        self.max_triangles = max_triangles

    def model(self, object_id: str) -> ObjectModel:
        """The :class:`ObjectModel` with ``object_id`` (NotFound otherwise)."""
        return self.get(object_id).model

    def load(self) -> None:
        """Build the demo objects and rebuild every stored upload."""
        started = now_iso()
        for object_id, (name, spec) in DEMO_OBJECTS.items():
            model = from_primitive(spec, name=name, friction=DEMO_FRICTION, object_id=object_id)
            self._put(object_id, ObjectEntry(model, True, started))
        errors = []
        for stored in self.store.iter_objects():
            try:
                self._put(stored.id, ObjectEntry(self._rebuild(stored), False, stored.created_at))
            except Exception as exc:  # a row that no longer loads must not stop the service
                message = f"stored object {stored.id!r} could not be rebuilt: {exc}"
                log.error(message)
                errors.append(message)
        self.load_errors = errors
        self.loaded = True

    def _fetch(self, item_id: str) -> ObjectEntry | None:
        stored = self.store.get_object(item_id)
        if stored is None:
            return None
        try:
            return ObjectEntry(self._rebuild(stored), False, stored.created_at)
        except Exception as exc:  # a row that no longer loads is not found, and logged
            log.error("stored object %r could not be rebuilt: %s", item_id, exc)
            return None

    def _rebuild(self, stored: StoredObject) -> ObjectModel:
        if not {"vertices", "faces"} <= set(stored.arrays):
            raise StoreError("its mesh arrays are missing or unreadable")
        vertices, faces = stored.arrays["vertices"], stored.arrays["faces"]
        # a name stored before control characters were refused loads without them
        model = from_mesh(
            vertices,
            faces,
            name=_CONTROL.sub("", stored.name).strip() or "object",
            friction=stored.friction,
            max_triangles=max(int(faces.shape[0]), 1),
            object_id=stored.id,
        )
        cleaning = stored.meta.get("cleaning")
        report = CleaningReport(**cleaning) if isinstance(cleaning, dict) else model.cleaning
        expected = stored.meta.get("triangles")
        if expected is not None and expected != model.n_triangles:
            log.warning(
                "object %r: %d triangles stored, %d after rebuilding",
                stored.id,
                expected,
                model.n_triangles,
            )
        return dataclasses.replace(model, source=stored.source, cleaning=report)

    def add(self, model: ObjectModel) -> ObjectEntry:
        """Persist an upload (one transaction) and cache it; the id must be new."""
        if model.id in self:
            raise Conflict(f"an object with id {model.id!r} exists already")
        if model.n_triangles > self.max_triangles:
            raise InvalidInput(
                f"the mesh has {model.n_triangles} triangles, more than the "
                f"limit of {self.max_triangles}"
            )
        entry = ObjectEntry(model, False, now_iso())
        self.store.add_object(
            StoredObject(
                id=model.id,
                name=model.name,
                friction=model.friction,
                source=model.source,
                created_at=entry.created_at,
                meta={
                    "triangles": model.n_triangles,
                    "vertices": model.n_vertices,
                    "cleaning": _cleaning_dict(model.cleaning),
                },
                arrays={
                    "vertices": np.asarray(model.vertices, dtype=np.float64),
                    "faces": np.asarray(model.faces, dtype=np.int64),
                },
            )
        )
        self._put(model.id, entry)
        return entry

    def delete(self, object_id: str) -> None:
        """Delete an upload; :class:`Conflict` for a demo object."""
        self._remove(object_id, self.store.delete_object)

    @staticmethod
    def new_id() -> str:
        return uuid.uuid4().hex


class HandCatalog(_Catalog):
    """Hand models: the two built-in hands plus uploads (``app.state.hands``)."""

    kind = "hand"

    def __init__(self, store) -> None:
        super().__init__(store)
        self._builtin_ids: dict[str, str] = {}

    def hand(self, hand_id: str) -> PreparedHand:
        """The prepared hand with ``hand_id`` (NotFound otherwise)."""
        return self.get(hand_id).hand

    def default(self, handedness: str) -> PreparedHand:
        """The built-in hand of that handedness, prepared."""
        return self.hand(self._builtin_ids[handedness])

    def load(self) -> None:
        """Build and prepare the built-in hands, re-import and prepare every stored upload."""
        started = now_iso()
        for side in ("left", "right"):
            hand = prepare_hand(default_hand(side))
            self._builtin_ids[side] = hand.model.id
            self._put(hand.model.id, HandEntry(hand, True, started, "builtin"))
        errors = []
        for stored in self.store.iter_hands():
            try:
                self._put(stored.id, self._imported(stored))
            except Exception as exc:  # a row that no longer loads must not stop the service
                message = f"stored hand {stored.id!r} could not be re-imported: {exc}"
                log.error(message)
                errors.append(message)
        self.load_errors = errors
        self.loaded = True

    @staticmethod
    def _imported(stored: StoredHand) -> HandEntry:
        model = load_gltf(stored.data, stored.handedness, name=stored.name, id=stored.id)
        return HandEntry(
            prepare_hand(model), False, stored.created_at, f"upload:{stored.file_type}"
        )

    def _fetch(self, item_id: str) -> HandEntry | None:
        stored = self.store.get_hand(item_id)
        if stored is None:
            return None
        try:
            return self._imported(stored)
        except Exception as exc:  # a row that no longer loads is not found, and logged
            log.error("stored hand %r could not be re-imported: %s", item_id, exc)
            return None

    @staticmethod
    def new_id() -> str:
        return uuid.uuid4().hex

    def add(
        self,
        data: bytes,
        file_type: str,
        handedness: str,
        name: str | None = None,
        model: HandModel | None = None,
    ) -> HandEntry:
        """Import, prepare, persist (one transaction) and cache an uploaded glTF/GLB hand.

        ``model``: the file imported already (by a bulk worker, with an id from
        :meth:`new_id`); otherwise it is imported here. It is prepared here, once.
        """
        if model is None:
            model = load_gltf(data, handedness, name=name, id=self.new_id())
        hand = prepare_hand(model)
        if model.id in self:
            raise Conflict(f"a hand with id {model.id!r} exists already")
        hand_id = model.id
        entry = HandEntry(hand, False, now_iso(), f"upload:{file_type}")
        self.store.add_hand(
            StoredHand(
                id=hand_id,
                name=model.name,
                handedness=handedness,
                file_type=file_type,
                created_at=entry.created_at,
                meta={
                    "triangles": model.triangles,
                    "vertices": model.num_vertices,
                    "bytes": len(data),
                },
                data=bytes(data),
            )
        )
        self._put(hand_id, entry)
        return entry

    def delete(self, hand_id: str) -> None:
        """Delete an upload; :class:`Conflict` for a built-in hand."""
        self._remove(hand_id, self.store.delete_hand)
