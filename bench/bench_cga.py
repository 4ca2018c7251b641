"""cga benchmark: motors on points, batched geometric products, up, exp and log.

Run: ``.venv/bin/python bench/bench_cga.py`` (``make bench`` installs kingdon, clifford).
Anchors measured side by side: numpy ``x @ R.T + t`` and ``einsum``, kingdon (a fast
code-generating GA for batches) and clifford (the oracle of the tests; per element).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import Result, compare, print_table

import cga
from cga.layout import GRADES, MASKS, product_tensor

EVEN = np.flatnonzero(GRADES % 2 == 0)  # also kingdon's order of an even multivector


def motor_on_points(rng: np.random.Generator) -> dict[str, dict[str, float]]:
    import kingdon
    from clifford.g3c import layout

    alg = kingdon.Algebra(4, 1)
    M = cga.motor(cga.rotor(rng.normal(size=3), 0.7), rng.normal(size=3))
    m4 = cga.motor_to_matrix4(M)
    R, t = m4[:3, :3].copy(), m4[:3, 3].copy()
    KM = alg.evenmv(M[EVEN])
    CM = layout.MultiVector(value=M.copy())
    CMr = ~CM
    out = {}
    for n in (1_000, 100_000):
        x = rng.normal(size=(n, 3))
        X = cga.up(x)
        KX = alg.vector(np.ascontiguousarray(X[:, 1:6].T))
        cX = [layout.MultiVector(value=v.copy()) for v in X[: min(n, 1_000)]]
        assert np.allclose(cga.transform_points(M, x), x @ R.T + t, atol=1e-12)
        kx = KM >> KX
        kv = np.array(kx.values())
        assert np.allclose(kv[:3] / (kv[4] - kv[3]), (x @ R.T + t).T, atol=1e-9)
        cases = {
            "numpy x @ R.T + t": lambda x=x: x @ R.T + t,
            "cga.transform_points": lambda x=x: cga.transform_points(M, x),
            "kingdon M >> X (conformal points given)": lambda KX=KX: KM >> KX,
        }
        if n <= 1_000:
            cases["clifford M X M~ (loop)"] = lambda cX=cX: [CM * p * CMr for p in cX]
        res = compare(cases, rounds=15 if n <= 1_000 else 9)
        if n > 1_000:  # clifford per element, measured on 1,000 points and scaled
            res_c = compare({"c": lambda cX=cX: [CM * p * CMr for p in cX]}, rounds=3)
            c = res_c[0]
            res.append(
                Result("clifford (loop, 1,000 scaled ×100)", c.median_s * 100, c.p90_s * 100, 3)
            )
        out[f"motor on {n:,} points"] = print_table(
            f"one motor applied to {n:,} points", res, "numpy x @ R.T + t"
        )
    return out


def batched_products(rng: np.random.Generator) -> dict[str, float]:
    import kingdon

    alg = kingdon.Algebra(4, 1)
    n = 100_000
    a = rng.normal(size=(n, 32))
    b = rng.normal(size=(n, 32))
    Ka = alg.multivector(np.ascontiguousarray(a.T))  # kingdon wants coefficients first
    Kb = alg.multivector(np.ascontiguousarray(b.T))
    table = product_tensor("geometric")
    ref = cga.geometric_product(a, b)
    assert np.allclose(_from_kingdon(Ka * Kb), ref, atol=1e-9)
    chunk = 4096

    def einsum_table():
        return [
            np.einsum("ni,nj,ijk->nk", a[s : s + chunk], b[s : s + chunk], table, optimize=True)
            for s in range(0, n, chunk)
        ]

    res = compare(
        {
            "kingdon a * b": lambda: Ka * Kb,
            "cga.geometric_product": lambda: cga.geometric_product(a, b),
            "cga.product_table_product (gather + matmul)": lambda: cga.product_table_product(a, b),
            "numpy einsum over the 32³ table": einsum_table,
        },
        rounds=7,
    )
    return print_table("100,000 geometric products of full multivectors", res, "kingdon a * b")


def _from_kingdon(mv) -> np.ndarray:
    """A kingdon multivector of shape (32, n) back to (n, 32) in g3c order.

    kingdon's canonical order of a full multivector (by grade, then lexicographic) is
    the g3c order; the keys are the blades' bitmasks, checked here.
    """
    assert list(mv.keys()) == MASKS.tolist()
    return np.array(mv.values()).T


def elementwise(rng: np.random.Generator) -> dict[str, float]:
    n = 100_000  # kingdon's exp does not take batches; numpy is the anchor here
    x = rng.normal(size=(n, 3))
    M = cga.motor(
        cga.rotor(rng.normal(size=(n, 3)), rng.uniform(0, np.pi, n)), rng.normal(size=(n, 3))
    )
    B = cga.log(M)
    G = rng.normal(size=(n, 32)) * (GRADES == 2)
    res = compare(
        {
            "numpy x @ x.T diag (anchor: one pass over 100,000×3)": lambda: np.einsum(
                "ni,ni->n", x, x
            ),
            "cga.up": lambda: cga.up(x),
            "cga.exp (motor logs: screw closed form)": lambda: cga.exp(B),
            "cga.exp (general bivectors)": lambda: cga.exp(G),
            "cga.log (motor)": lambda: cga.log(M),
        },
        rounds=7,
    )
    return print_table(
        "100,000 points / motors", res, "numpy x @ x.T diag (anchor: one pass over 100,000×3)"
    )


def main() -> None:
    rng = np.random.default_rng(0)
    ratios = motor_on_points(rng)
    ratios["products"] = batched_products(rng)
    ratios["elementwise"] = elementwise(rng)
    r1 = ratios["motor on 1,000 points"]["cga.transform_points"]
    r2 = ratios["motor on 100,000 points"]["cga.transform_points"]
    gp = ratios["products"]["cga.geometric_product"]
    print("\ntargets:")
    print(f"  transform_points ≤ 1.2× numpy at 1,000: {r1:.2f}×  {'ok' if r1 <= 1.2 else 'MISSED'}")
    print(
        f"  transform_points ≤ 1.2× numpy at 100,000: {r2:.2f}×  {'ok' if r2 <= 1.2 else 'MISSED'}"
    )
    print(f"  geometric_product ≤ 1× kingdon: {gp:.2f}×  {'ok' if gp <= 1.0 else 'MISSED'}")


if __name__ == "__main__":
    main()
