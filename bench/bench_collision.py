"""Per-frame collision cost: ours against python-fcl and coal, side by side.

The hand deforms every frame, so each frame pays for its bounding volumes:

* ``ours``: refit the hand's sphere tree + traversal + CGA narrow phase + contacts
  (points, normals, depths, near segments): :func:`service.collision.collide`;
* ``fcl``: rebuild the hand's ``fcl.BVHModel`` (OBBRSS), then ``fcl.collide`` with all
  contacts (``num_max_contacts=100000``, ``enable_contact=True``);
* ``coal``: refit the hand's ``coal.BVHModelOBBRSS`` (``beginReplaceModel`` /
  ``replaceSubModel`` / ``endReplaceModel(refit=True, bottomup=True)``, the refit path
  of coal 3's bindings), then ``coal.collide`` with ``num_max_contacts=100000``.

Hands: the default hand (4,504 triangles) and a ~10,500-triangle one (the thumb, index,
middle and ring faces subdivided once, labels repeated). Objects: a box (12 triangles),
icospheres of 1,280, 20,480 and 81,920 triangles (radius 4 cm, the box 8 cm). Placements,
moving the object relative to the fixed hand from below the fingertips: ``none``
(3 cm apart), ``near`` (0.5 mm out of touch), ``held`` (fingertips 3 mm in), ``deep``
(2 cm in). Every frame jitters the hand's vertices by a few µm (8 precomputed copies,
cycled), so the refits do real work. The pair sets of ours and fcl are asserted equal
in every case.

Run: ``.venv/bin/python bench/bench_collision.py`` (about 2–4 minutes; ``--quick`` for
fewer rounds).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

import coal
import fcl
import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import compare, print_table

from service.collision import HandCollider, collide, signed_distances
from service.hand.builtin import default_hand
from service.hand.joints import SEGMENT_LABELS
from service.objects import from_primitive

PLACEMENTS = {"none": 0.03, "near": 0.0005, "held": -0.003, "deep": -0.02}


def hands():
    model = default_hand("right")
    v, f = np.array(model.vertices), np.array(model.faces)
    labels = np.array(model.face_labels)
    yield "hand 4.5k", v, f, labels

    fine = [
        i
        for i, name in enumerate(SEGMENT_LABELS)
        if name.split("-")[0] in ("thumb", "index", "middle", "ring")
    ]
    index = np.flatnonzero(np.isin(labels, fine))
    v2, f2, children = trimesh.remesh.subdivide(v, f, face_index=index, return_index=True)
    # the faces left whole come first, in order; ``children`` maps each split face to its 4
    new_labels = np.empty(len(f2), dtype=np.int64)
    whole = np.setdiff1d(np.arange(len(f)), index)
    new_labels[: len(whole)] = labels[whole]
    parents = np.array(list(children.keys()), dtype=np.int64)
    new_labels[np.concatenate(list(children.values()))] = np.repeat(labels[parents], 4)
    yield f"hand {len(f2) / 1000:.1f}k", v2, f2, new_labels


def objects():
    yield "box 12", from_primitive({"type": "box", "extents": [0.08, 0.08, 0.08]})
    for level in (3, 5, 6):
        obj = from_primitive({"type": "sphere", "radius": 0.04, "subdivisions": level})
        yield f"sphere {obj.n_triangles}", obj


def pose_at(anchor, s):
    pose = np.eye(4)
    pose[:3, 3] = anchor - [0.0, 0.0, s]
    return pose


def min_gap(obj, pose, vertices):
    local = vertices - pose[:3, 3]
    near = np.linalg.norm(local - obj.tree.centers[0], axis=1) < obj.tree.radii[0] + 0.03
    return float(signed_distances(obj, local[near]).distance.min()) if near.any() else np.inf


def place(kind, obj, collider, vertices):
    """Object centre on the vertical through the lowest hand vertex (a fingertip)."""
    anchor = vertices[np.argmin(vertices[:, 2])]
    gap = PLACEMENTS[kind]
    if kind == "none":
        extent = obj.tree.radii[0]
        return pose_at(anchor, extent + gap + 0.01)
    lo, hi = -0.05, 0.2
    for _ in range(28):
        mid = 0.5 * (lo + hi)
        if kind == "near":
            inside = collide(collider, vertices, [(obj, pose_at(anchor, mid))]).pairs[0].size
        else:
            inside = min_gap(obj, pose_at(anchor, mid), vertices) < gap
        lo, hi = (mid, hi) if inside else (lo, mid)
    return pose_at(anchor, hi + (gap if kind == "near" else 0.0))


def fcl_model(v, f):
    m = fcl.BVHModel()
    m.beginModel(len(v), len(f))
    m.addSubModel(v, f)
    m.endModel()
    return m


def fcl_pairs(result):
    pairs = np.array(sorted({(c.b1, c.b2) for c in result.contacts}), dtype=np.int64)
    return pairs.reshape(-1, 2)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    args = parser.parse_args(argv)
    rounds = 5 if args.quick else 9
    started = time.perf_counter()
    rng = np.random.default_rng(0)
    summary = []
    object_list = list(objects())
    for hand_name, v, f, labels in hands():
        collider = HandCollider(v, f, labels, SEGMENT_LABELS)
        frames = [v + rng.normal(scale=3e-6, size=v.shape) for _ in range(8)]
        coal_frames = {}
        for x in frames:  # coal wants a std::vector of Vec3s: converted outside the timing
            vec = coal.StdVec_Vec3s()
            vec.extend(list(x))
            coal_frames[id(x)] = vec
        coal_hand = coal.BVHModelOBBRSS()
        coal_hand.beginModel(len(f), len(v))
        coal_hand.addVertices(v)
        coal_hand.addTriangles(f)
        coal_hand.endModel()
        for obj_name, obj in object_list:
            fcl_obj = fcl_model(np.array(obj.vertices), np.array(obj.faces))
            coal_obj = coal.BVHModelOBBRSS()
            coal_obj.beginModel(obj.n_triangles, obj.n_vertices)
            coal_obj.addVertices(np.array(obj.vertices))
            coal_obj.addTriangles(np.array(obj.faces))
            coal_obj.endModel()
            for kind in PLACEMENTS:
                pose = place(kind, obj, collider, v)
                placed = [(obj, pose)]
                fcl_placed = fcl.CollisionObject(fcl_obj, fcl.Transform(pose[:3, :3], pose[:3, 3]))
                coal_pose = coal.Transform3s(pose[:3, :3], pose[:3, 3])
                coal_request = coal.CollisionRequest(coal.CollisionRequestFlag.CONTACT, 100_000)
                cycle = {name: itertools.cycle(frames) for name in ("ours", "fcl", "coal")}

                def ours(cycle=cycle, placed=placed, collider=collider):
                    return collide(collider, next(cycle["ours"]), placed)

                def with_fcl(cycle=cycle, fcl_placed=fcl_placed, f=f):
                    x = next(cycle["fcl"])
                    hand_obj = fcl.CollisionObject(fcl_model(x, f), fcl.Transform())
                    request = fcl.CollisionRequest(num_max_contacts=100_000, enable_contact=True)
                    result = fcl.CollisionResult()
                    fcl.collide(hand_obj, fcl_placed, request, result)
                    return result

                def with_coal(
                    cycle=cycle,
                    coal_pose=coal_pose,
                    coal_obj=coal_obj,
                    request=coal_request,
                    coal_hand=coal_hand,
                    coal_frames=coal_frames,
                ):
                    coal_hand.beginReplaceModel()
                    coal_hand.replaceSubModel(coal_frames[id(next(cycle["coal"]))])
                    coal_hand.endReplaceModel(True, True)
                    result = coal.CollisionResult()
                    coal.collide(
                        coal_hand, coal.Transform3s(), coal_obj, coal_pose, request, result
                    )
                    return result

                frame = frames[0]
                mine = collide(collider, frame, placed)
                theirs = fcl_pairs(with_fcl(cycle={"fcl": iter([frame])}))
                if mine.pairs[0].shape != theirs.shape or not (mine.pairs[0] == theirs).all():
                    raise AssertionError(f"pair sets differ: {hand_name} {obj_name} {kind}")
                coal_count = len(
                    {(c.b1, c.b2) for c in with_coal(cycle={"coal": iter([frame])}).getContacts()}
                )
                results = compare({"ours": ours, "fcl": with_fcl, "coal": with_coal}, rounds=rounds)
                title = (
                    f"{hand_name} vs {obj_name}, {kind}: {theirs.shape[0]} pairs "
                    f"(coal {coal_count}), {len(mine.contacts)} contacts"
                )
                ratios = print_table(title, results, anchor="fcl")
                stages = [collide(collider, x, placed).timings for x in frames * 2]
                print(
                    "  ours by stage (median ms): "
                    + ", ".join(
                        f"{k} {np.median([t[k] for t in stages]):.2f}"
                        for k in ("refit", "broad", "narrow", "depth", "near")
                    )
                )
                medians = {r.name: r.median_s for r in results}
                summary.append((hand_name, obj_name, kind, theirs.shape[0], medians, ratios))
    print("\nSummary (medians, ms; ratio to fcl)")
    print(
        f"  {'hand':<10} {'object':<13} {'place':<5} {'pairs':>6} {'ours':>8} {'fcl':>8} "
        f"{'coal':>8} {'ours/fcl':>9} {'coal/fcl':>9}"
    )
    for hand_name, obj_name, kind, n, med, ratio in summary:
        print(
            f"  {hand_name:<10} {obj_name:<13} {kind:<5} {n:>6} {1e3 * med['ours']:8.2f} "
            f"{1e3 * med['fcl']:8.2f} {1e3 * med['coal']:8.2f} {ratio['ours']:9.2f} "
            f"{ratio['coal']:9.2f}"
        )
    print(f"\nwall time {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
