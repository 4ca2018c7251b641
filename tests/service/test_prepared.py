"""service.prepared: a hand's prepared data, held by its owner and freed with it."""

import gc
import pickle
import weakref

import numpy as np
from numpy.testing import assert_array_equal

from service.collision import HandCollider
from service.gesture.recognition import gesture_arrays
from service.hand.builtin import default_hand
from service.hand.fit import SkeletonFit
from service.hand.joints import JOINT_NAMES
from service.hand.kinematics import DEMO_GRASP, angles_to_poses, bone_offsets
from service.objects import from_primitive
from service.pipeline import PlacedObject, Session, replay, validate_frame
from service.prepared import prepare_hand
from service.results import pose_dict
from service.skinning import inverse_binds
from service.warmup import DEMO_SPHERE, DEMO_SPHERE_POSE, demo_frame

BASE = default_hand("right")


def _sphere() -> PlacedObject:
    m = np.eye(4)
    m[:3, 3] = DEMO_SPHERE_POSE["position"]
    return PlacedObject(from_primitive(DEMO_SPHERE, object_id="ball"), m)


def _tracked(model, scale=1.0):
    """A tracked hand of ``model``'s skeleton scaled by ``scale`` in the demo grasp."""
    poses = angles_to_poses(model.scaled(scale), DEMO_GRASP)
    joints = {n: pose_dict(poses[j]) for j, n in enumerate(JOINT_NAMES)}
    return {"handedness": model.handedness, "joints": joints}


def test_a_prepared_hand_holds_what_a_frame_derives_from_the_model():
    prepared = prepare_hand(BASE)
    assert prepared.model is BASE and prepared.base is None
    assert_array_equal(prepared.inverse_binds, inverse_binds(BASE))
    assert_array_equal(prepared.bone_offsets, bone_offsets(BASE))
    assert not prepared.inverse_binds.flags.writeable
    for a, b in zip(prepared.gesture, gesture_arrays(BASE), strict=True):
        assert_array_equal(a, b)
    assert_array_equal(prepared.collision.label_vertex, HandCollider.from_model(BASE).label_vertex)
    # each collider its own buffers and memory, on the one set of tables
    one, two = prepared.collider(), prepared.collider()
    assert one is not two and one.tables is two.tables is prepared.collision


def test_a_fitted_model_shares_its_bases_tables():
    prepared = prepare_hand(BASE)
    fit = SkeletonFit(BASE)
    fit.update(BASE.scaled(1.06).bind, np.ones(25, dtype=bool))
    fitted = prepared.fitted(fit.model)
    assert fitted.model is fit.model and fitted.base is prepared
    assert fitted.collision is prepared.collision and fitted.gesture is prepared.gesture
    assert fitted.skinner.vertex_pairs is prepared.skinner.vertex_pairs
    assert_array_equal(fitted.inverse_binds, inverse_binds(fit.model))
    assert_array_equal(fitted.bone_offsets, bone_offsets(fit.model))
    assert prepared.fitted(BASE) is prepared and fitted.fitted(BASE) is prepared


def test_prepared_or_bare_the_verdicts_are_the_same():
    prepared = prepare_hand(BASE)
    frame = demo_frame()
    for hand in (frame["hand"], _tracked(BASE, 1.05)):
        a = validate_frame(BASE, hand, [_sphere()]).as_dict()
        b = validate_frame(prepared, hand, [_sphere()], collider=prepared.collider()).as_dict()
        a.pop("timing_ms"), b.pop("timing_ms")
        assert a == b and a["valid"]
    frames = [{"timestamp_ms": 11.0 * i, "hand": _tracked(BASE, 1.05)} for i in range(4)]
    ra, sa = replay(BASE, [_sphere()], frames)
    rb, sb = replay(prepared, [_sphere()], frames)
    for x, y in zip(ra, rb, strict=True):
        dx, dy = x.as_dict(), y.as_dict()
        dx.pop("timing_ms"), dy.pop("timing_ms")
        assert dx == dy
    sa.pop("mean_timing_ms"), sb.pop("mean_timing_ms")
    assert sa == sb


def test_deleting_a_hand_frees_it_once_its_sessions_are_gone():
    """Nothing at module level keeps a model, its prepared data or the models fitted
    to it: once the owner and the sessions let go, all of them are freed."""
    model = BASE.scaled(1.02)  # an uploaded hand, say (the built-in ones are constants)
    prepared = prepare_hand(model)
    session = Session(prepared, [_sphere()])
    for i, scale in enumerate((1.0, 1.08, 1.08)):  # tracked: the fit builds a model
        session.process({"timestamp_ms": 11.0 * i, "hand": _tracked(model, scale)})
    session.process({"timestamp_ms": 40.0, "hand": demo_frame()["hand"]})
    fitted = session.fit.model
    assert fitted is not model
    other = Session(model, [])  # a bare model: prepared for the session
    other.process({"hand": _tracked(model, 0.97)})
    result = validate_frame(model, _tracked(model, 1.1), [_sphere()])
    assert result.fit.refitted
    refs = [weakref.ref(x) for x in (model, prepared, fitted, session, other)]
    del model, prepared, fitted, session, other, result
    gc.collect()
    assert [r() for r in refs] == [None] * len(refs)


def _arrays(value, path="", seen=None):
    """Every numpy array reachable from ``value``'s attributes, by path."""
    seen = set() if seen is None else seen
    if id(value) in seen:
        return {}
    seen.add(id(value))
    if isinstance(value, np.ndarray):
        return {path: value}
    if isinstance(value, (list, tuple)):
        items = enumerate(value)
    elif hasattr(value, "__dict__"):
        items = vars(value).items()
    else:
        return {}
    out = {}
    for key, item in items:
        out.update(_arrays(item, f"{path}.{key}", seen))
    return out


def test_a_prepared_hand_pickles_as_its_model_and_is_prepared_again():
    """Pickled with its arrays out of band (as a worker's pipe sends it), a prepared
    hand, fitted or not, arrives as prepare_hand makes it: equal tables, each read-only
    or writeable as made (other flags are other kernel signatures), a pickle of the
    model's size."""
    prepared = prepare_hand(BASE)
    fitted = prepared.fitted(BASE.scaled(1.1))
    for original in (prepared, fitted):
        buffers = []
        blob = pickle.dumps(original, protocol=5, buffer_callback=buffers.append)
        size = len(blob) + sum(b.raw().nbytes for b in buffers)
        models = (original.model,) + (() if original.base is None else (original.base.model,))
        assert size < 1.1 * len(pickle.dumps(models, protocol=5))  # the models, no table
        copy = pickle.loads(blob, buffers=[bytes(b.raw()) for b in buffers])
        assert copy is not original and copy.model is not original.model
        assert (copy.base is None) == (original.base is None)
        mine, theirs = _arrays(original), _arrays(copy)
        assert mine.keys() == theirs.keys() and len(mine) > 20
        for path, array in mine.items():
            assert_array_equal(theirs[path], array, err_msg=path)
            assert theirs[path].flags.writeable == array.flags.writeable, path
