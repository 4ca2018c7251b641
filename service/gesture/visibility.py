"""Which segments of a hand are visible in an orthographic view: an ID buffer.

The skinned, labelled triangles are projected orthographically onto the view's image
plane and rasterised into a coarse pixel grid (``resolution`` metres per pixel, 2 mm by
default), keeping in every pixel the label of the nearest triangle (a z-buffer of
labels, "ID buffer"). A pixel belongs to a triangle when the pixel's centre lies in
the projected triangle (barycentric test). For every label:

* ``projected`` — the pixels its triangles cover, ignoring every other label;
* ``visible`` — the pixels where it is the nearest label;
* ``visible_fraction = visible / projected`` (0 where nothing projects).

A segment is occluded only by *other* labels (the palm included): a finger's own
curvature never hides it. Back faces are culled (the skin is a closed surface with
outward normals, so the nearest surface along a view ray is always a front face); a
model whose winding is inward overall (negative signed volume) is culled the other way.

The pixel grid is anchored to the hand frame's origin, so a global rigid motion of the
hand gives the same pixels, and the image axes are anatomical
(:mod:`service.gesture.frame`), so a mirrored hand gives them too.

Everything is vectorised numpy: every triangle's pixel-centre candidates in its
bounding box are enumerated in one flat array, tested, and reduced by
``np.minimum.at`` on ``depth_rank * 32 + label``.
"""

from __future__ import annotations

import weakref

import numpy as np

from service.errors import InvalidInput
from service.hand.model import HandModel

__all__ = ["DEFAULT_RESOLUTION", "LabelCoverage", "rasterize_labels", "winding_sign"]

DEFAULT_RESOLUTION = 0.002
"""Pixel size of the ID buffer, metres."""

_DEPTH_STEP = 1e-5  # depth quantum of the z-buffer key, metres
_LABEL_BITS = 32  # labels must be < this
_EPS = 1e-9  # barycentric tolerance (pixel centres on a shared edge belong to both)


class LabelCoverage:
    """Per-label pixel counts of one view.

    Attributes
    ----------
    projected : (L,) int64
        Pixels covered by each label's own triangles.
    visible : (L,) int64
        Pixels where the label is the nearest one.
    ids : (H, W) int64
        The ID buffer: nearest label per pixel, ``-1`` where empty.
    origin : (2,) int64
        Pixel index of ``ids[0, 0]`` on the hand-anchored grid (``u``, ``v``).
    """

    __slots__ = ("ids", "origin", "projected", "visible")

    def __init__(self, projected, visible, ids, origin) -> None:
        self.projected = projected
        self.visible = visible
        self.ids = ids
        self.origin = origin

    @property
    def fraction(self) -> np.ndarray:
        """(L,) float64: ``visible / projected``, 0 where nothing projects."""
        with np.errstate(invalid="ignore", divide="ignore"):
            out = self.visible / self.projected
        return np.where(self.projected > 0, out, 0.0)


_WINDING: weakref.WeakKeyDictionary[HandModel, float] = weakref.WeakKeyDictionary()


def winding_sign(model: HandModel) -> float:
    """+1 if the model's rest skin winds outward (positive signed volume), else -1.

    Cached per model.
    """
    s = _WINDING.get(model)
    if s is None:
        t = model.vertices[model.faces]
        vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()
        s = _WINDING[model] = 1.0 if vol >= 0 else -1.0
    return s


def rasterize_labels(
    uvd: np.ndarray,
    faces: np.ndarray,
    labels: np.ndarray,
    *,
    orientation: int = 0,
    resolution: float = DEFAULT_RESOLUTION,
    num_labels: int = 16,
    keep_ids: bool = True,
) -> LabelCoverage:
    """Rasterise labelled triangles into an ID buffer and count pixels per label.

    Parameters
    ----------
    uvd : (V, 3) or (3, V) float64
        Vertices in view coordinates: image ``u, v`` and depth toward the viewer
        (larger is nearer), metres. ``(3, V)`` (component rows) is the faster layout.
    faces : (F, 3) int64
    labels : (F,) int64
        Label of each triangle, ``0 <= label < num_labels``.
    orientation : {0, 1, -1}
        Back-face culling: ``1`` draws only the triangles counter-clockwise in the
        ``(u, v)`` image, ``-1`` only the clockwise ones, ``0`` all.
    resolution : float
        Pixel size, metres.
    num_labels : int
        Number of labels (at most 32).
    keep_ids : bool
        Build the ``(H, W)`` ID image (for inspection); the counts do not need it.

    Returns
    -------
    LabelCoverage

    Notes
    -----
    Pixel ``(i, j)`` has its centre at ``((i + ½) r, (j + ½) r)`` on the image plane. Every
    triangle is tested against the pixel centres of its bounding box, all triangles in
    one flat array of candidates (barycentric coordinates and depth are affine in the
    offsets from the box corner).
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise InvalidInput(f"expected a positive `resolution` in metres, got {resolution!r}")
    if num_labels > _LABEL_BITS:
        raise InvalidInput(f"expected at most {_LABEL_BITS} labels, got {num_labels}")
    pts = np.asarray(uvd, dtype=np.float64)
    if pts.ndim != 2 or 3 not in pts.shape:
        raise InvalidInput(f"expected `uvd` of shape (V, 3) or (3, V), got {pts.shape}")
    rows = pts if pts.shape[0] == 3 and pts.shape[1] != 3 else pts.T
    f = np.asarray(faces)
    return _rasterize(
        rows, f[:, 0], f[:, 1], f[:, 2], np.asarray(labels), orientation, resolution,
        num_labels, keep_ids,
    )  # fmt: skip


def _rasterize(rows, i0, i1, i2, labels, orientation, resolution, num_labels, keep_ids):
    empty = np.zeros(num_labels, dtype=np.int64)
    none = LabelCoverage(empty, empty.copy(), np.full((0, 0), -1), np.zeros(2, np.int64))
    scale = 1.0 / resolution
    pu_all = rows[0] * scale - 0.5  # pixel centres at integers
    pv_all = rows[1] * scale - 0.5
    d_all = rows[2]
    ua, ub, uc = pu_all[i0], pu_all[i1], pu_all[i2]
    va, vb, vc = pv_all[i0], pv_all[i1], pv_all[i2]
    e1u, e1v, e2u, e2v = ub - ua, vb - va, uc - ua, vc - va
    den = e1u * e2v - e1v * e2u  # twice the signed area, pixels²
    u0 = np.ceil(np.minimum(np.minimum(ua, ub), uc))
    v0 = np.ceil(np.minimum(np.minimum(va, vb), vc))
    nu = np.floor(np.maximum(np.maximum(ua, ub), uc)) - u0 + 1
    nv = np.floor(np.maximum(np.maximum(va, vb), vc)) - v0 + 1
    drawn = (nu > 0) & (nv > 0)
    if orientation > 0:
        drawn &= den > 1e-12
    elif orientation < 0:
        drawn &= den < -1e-12
    else:
        drawn &= np.abs(den) > 1e-12
    keep = np.flatnonzero(drawn)
    if len(keep) == 0:
        return none
    u0, v0, nu, nv = u0[keep], v0[keep], nu[keep], nv[keep]
    inv = 1.0 / den[keep]
    ua, va, lab = ua[keep], va[keep], labels[keep]
    e1u, e1v, e2u, e2v = e1u[keep], e1v[keep], e2u[keep], e2v[keep]
    da = d_all[i0[keep]]
    gb, gc = d_all[i1[keep]] - da, d_all[i2[keep]] - da
    # barycentric weights of vertices b and c (hence the depth) are affine in the pixel
    # offsets (i, j) from the bounding-box corner (u0, v0)
    bu, bv = e2v * inv, -e2u * inv
    cu, cv = -e1v * inv, e1u * inv
    du0, dv0 = u0 - ua, v0 - va
    b0 = du0 * bu + dv0 * bv
    c0 = du0 * cu + dv0 * cv
    ou, ov = u0.min(), v0.min()
    w = int((u0 + nu).max() - ou)
    h = int((v0 + nv).max() - ov)
    npix = w * h
    # one flat array of (triangle, pixel) candidates over every bounding box
    n = (nu * nv).astype(np.int64)
    t = np.repeat(np.arange(len(keep)), n)
    local = np.arange(len(t), dtype=np.float64) - np.repeat(np.cumsum(n) - n, n)
    nut = nu[t]
    oj = np.floor((local + 0.5) / nut)
    oi = local - oj * nut
    lb = b0[t] + bu[t] * oi + bv[t] * oj
    lc = c0[t] + cu[t] * oi + cv[t] * oj
    inside = np.flatnonzero((lb >= -_EPS) & (lc >= -_EPS) & (lb + lc <= 1.0 + _EPS))
    if len(inside) == 0:
        return none
    t, oi, oj, lb, lc = t[inside], oi[inside], oj[inside], lb[inside], lc[inside]
    depth = da[t] + lb * gb[t] + lc * gc[t]
    base = (v0 - ov) * w + (u0 - ou)
    pix = (base[t] + oj * w + oi).astype(np.int64)
    cl = lab[t]
    rank = ((depth.max() - depth) * (1.0 / _DEPTH_STEP)).astype(np.int64)  # 0 = nearest
    key = rank * _LABEL_BITS + cl
    # per-label coverage bitmaps, rows padded to whole 8-byte words so that a popcount
    # of the uint64 view counts the True bytes
    stride = -(-npix // 8) * 8
    cov = np.zeros(num_labels * stride, dtype=bool)
    cov[cl * stride + pix] = True
    projected = np.bitwise_count(cov.view(np.uint64).reshape(num_labels, stride // 8)).sum(
        axis=1, dtype=np.int64
    )
    sentinel = np.iinfo(np.int64).max
    buf = np.full(npix, sentinel, dtype=np.int64)
    np.minimum.at(buf, pix, key)
    hit = buf != sentinel
    top = buf[hit] % _LABEL_BITS
    visible = np.bincount(top, minlength=num_labels)
    if keep_ids:
        ids = np.full(npix, -1, dtype=np.int64)
        ids[hit] = top
        ids = ids.reshape(h, w)
    else:
        ids = np.full((0, 0), -1)
    return LabelCoverage(projected, visible, ids, np.array([ou, ov], dtype=np.int64))
