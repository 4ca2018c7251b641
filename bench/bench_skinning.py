"""Skinning benchmark: every method on the built-in hand and a ~9,000-vertex hand, the
precompute of the centres of rotation (``cor``), and the artifact table of the two-bone
tube: bulge and collapse (the skin's largest and smallest distance from the moved
bones), the outer side's smallest distance, all over the rest radius, and volume.

Run: ``.venv/bin/python bench/bench_skinning.py``. Anchor: ``lbs`` (two BLAS products
and a multiply-add per vertex, the cheapest blend there is).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import Result, compare, print_table

from service.centres import rotation_centres
from service.hand.builtin import default_hand
from service.hand.kinematics import angles_to_poses, load_preset
from service.hand.synthetic import joint_rotation_motions, tube_artefacts, tube_model
from service.skinning import Skinner, joint_motions

METHODS = ("lbs", "dqs", "cga", "cor", "rigid")


def timings() -> dict[str, dict[str, float]]:
    base = default_hand("right")
    ratios = {}
    for hand in (base, base.subdivided(1)):
        motions = joint_motions(hand, angles_to_poses(hand, load_preset("grasp")["angles"]))
        skinner = Skinner(hand)
        cases = {m: (lambda m=m, s=skinner, x=motions: s.skin(x, m)) for m in METHODS}
        res = compare(cases, rounds=21)
        title = f"skinning {hand.num_vertices:,} vertices / {hand.triangles:,} triangles"
        ratios[f"{hand.num_vertices}"] = print_table(title, res, "lbs")
    return ratios


def precompute() -> float:
    """The centres of rotation of the built-in hand (and the denser hand): median s."""
    base = default_hand("right")
    medians = []
    print("\ncentres of rotation, precompute (median and range of 5 runs, after a warm-up)")
    for hand in (base, base.subdivided(1)):
        args = (hand.vertices, hand.faces, hand.weights, hand.weight_joints)
        rotation_centres(*args)
        samples = []
        for _ in range(5):
            t0 = time.perf_counter()
            rotation_centres(*args)
            samples.append(time.perf_counter() - t0)
        r = Result.of("centres", samples)
        print(f"  {hand.num_vertices:>6,} vertices  {r.median_s * 1e3:8.1f} ms"
              f"  [{r.low_s * 1e3:.1f} … {r.high_s * 1e3:.1f} ms]")  # fmt: skip
        medians.append(r.median_s)
    return medians[0]


def artifacts() -> dict[tuple[str, str], dict[str, float]]:
    tube = tube_model()
    print("\nartifacts on the two-bone tube (r = 1 cm, joint at 3 cm, blend ±1 cm); distances")
    print("from the moved bones over the radius: bulge (largest), collapse (smallest), outer")
    print("(smallest on the side away from the bend's crease); volume over the rest volume")
    print("  motion      method    bulge  collapse   outer  volume")
    cases = [(f"bend {d}°", Rotation.from_euler("z", d, degrees=True)) for d in (30, 60, 90, 120)]
    cases += [(f"twist {d}°", Rotation.from_euler("x", d, degrees=True)) for d in (90, 180)]
    skinner = Skinner(tube)
    table = {}
    for name, rot in cases:
        motions = joint_rotation_motions(tube, 1, rot.as_matrix())
        for method in ("rigid", "lbs", "dqs", "cga", "cor"):
            a = tube_artefacts(tube, skinner.skin(motions, method), motions)
            table[name, method] = a
            print(f"  {name:<10}  {method:<6}  {a['bulge']:7.3f}  {a['collapse']:8.3f}"
                  f"  {a['outer']:6.3f}  {a['volume']:6.3f}")  # fmt: skip
    return table


def _verdict(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def main() -> None:
    ratios = timings()
    seconds = precompute()
    table = artifacts()
    print("\ntargets:")
    for n, r in ratios.items():
        for method, limit in (("cga", 1.5), ("cor", 1.0)):
            x = r[method]
            ok = _verdict(x <= limit)
            print(f"  {method} ≤ {limit}× lbs at {int(n):,} vertices: {x:.2f}×  {ok}")
    print(f"  cor precompute ≤ 2 s, built-in hand: {seconds:.3f} s  {_verdict(seconds <= 2)}")
    for name, limit in (("bend 90°", 1.03), ("bend 120°", 1.05)):
        b = table[name, "cor"]["bulge"]
        print(f"  cor bulge ≤ {limit} at {name}: {b:.3f}  {_verdict(b <= limit)}")
    cor = [a for (_, m), a in table.items() if m == "cor"]
    outer = min(a["outer"] for a in cor)
    vol = max(abs(a["volume"] - 1) for a in cor)
    print(f"  cor outer side ≥ 0.99: {outer:.3f}  {_verdict(outer >= 0.99)}")
    print(f"  cor volume within 1 %: {vol * 100:.2f} %  {_verdict(vol <= 0.01)}")
    wrap = table["twist 180°", "cor"]["collapse"]
    print(f"  cor no candy-wrapper at 180° twist (collapse ≥ 0.99): {wrap:.3f}  "
          f"{_verdict(wrap >= 0.99)}")


if __name__ == "__main__":
    main()
