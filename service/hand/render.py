"""Quick headless renders of a hand model (matplotlib, for looking at the mesh).

Not used by the service; needs the ``figures`` extra (matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["render_mesh"]


def render_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    path: str | Path,
    views: tuple[tuple[float, float], ...] = ((90.0, -90.0), (20.0, -60.0)),
    face_values: np.ndarray | None = None,
    size: float = 5.0,
) -> Path:
    """Render a triangle mesh with Lambert shading from several views to a PNG.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    path : str or Path
        Output PNG.
    views : tuple of (elevation, azimuth) pairs, degrees
        One subplot each (matplotlib's ``view_init``; the model's Y axis is drawn up).
    face_values : (F,) int64, optional
        Colour faces by this label instead of a flat skin tone.
    size : float
        Subplot size in inches.

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    # draw with model Y up: matplotlib's z axis is "up"
    v = np.asarray(vertices)[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])
    tri = v[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    if face_values is None:
        base = np.tile(np.array([0.93, 0.75, 0.62]), (len(tri), 1))
    else:
        cmap = plt.get_cmap("tab20")
        base = np.array([cmap(int(x) % 20)[:3] for x in face_values])
    colours = np.clip(base * shade[:, None], 0, 1)
    fig = plt.figure(figsize=(size * len(views), size))
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    for i, (elev, azim) in enumerate(views):
        ax = fig.add_subplot(1, len(views), i + 1, projection="3d")
        ax.add_collection3d(Poly3DCollection(tri, facecolors=colours, edgecolors="none"))
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=elev, azim=azim)
        ax.set_axis_off()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
