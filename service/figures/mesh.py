"""Shaded triangle meshes in matplotlib axes, and a quick PNG of one mesh.

Model Y is drawn up. Needs the ``figures`` extra (matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["SKIN", "draw_mesh", "figure_axes", "render_mesh", "save"]

SKIN = (0.93, 0.75, 0.62)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def figure_axes(rows: int, cols: int, size: float = 4.0):
    """A figure with a ``rows × cols`` grid of 3D axes (axes off)."""
    plt = _pyplot()
    fig = plt.figure(figsize=(size * cols, size * rows))
    axes = [
        [fig.add_subplot(rows, cols, r * cols + c + 1, projection="3d") for c in range(cols)]
        for r in range(rows)
    ]
    for row in axes:
        for ax in row:
            ax.set_axis_off()
    return fig, axes


def draw_mesh(
    ax,
    vertices: np.ndarray,
    faces: np.ndarray,
    colours: np.ndarray | tuple[float, float, float] = SKIN,
    view: tuple[float, float] = (20.0, -60.0),
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Draw a Lambert-shaded mesh into a 3D axis.

    Parameters
    ----------
    ax : matplotlib 3D axis
    vertices : (V, 3) float64
    faces : (F, 3) int64
    colours : (F, 3) float64 or an RGB triple
        Per-face base colour before shading.
    view : (elevation, azimuth), degrees
    bounds : (lo (3,), hi (3,)), optional
        Box to frame (model coordinates); the mesh's own bounds by default.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    swap = np.array([1.0, -1.0, 1.0])
    v = np.asarray(vertices)[:, [0, 2, 1]] * swap
    tri = v[np.asarray(faces)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
    # a head light, a little above the camera, so the visible side is always lit
    elev, azim = np.radians(view[0] + 25.0), np.radians(view[1] + 20.0)
    light = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    shade = 0.3 + 0.7 * np.clip(n @ light, 0, 1)
    base = np.broadcast_to(np.asarray(colours, dtype=np.float64), (len(tri), 3))
    ax.add_collection3d(
        Poly3DCollection(tri, facecolors=np.clip(base * shade[:, None], 0, 1), edgecolors="none")
    )
    if bounds is None:
        lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    else:
        corners = np.array([bounds[0], bounds[1]])[:, [0, 2, 1]] * swap
        lo, hi = corners.min(0), corners.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=view[0], azim=view[1])


def save(fig, path: str | Path, dpi: int = 90) -> Path:
    """Write a figure to PNG and close it."""
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    return path


def render_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    path: str | Path,
    views: tuple[tuple[float, float], ...] = ((90.0, -90.0), (20.0, -60.0)),
    face_values: np.ndarray | None = None,
    size: float = 5.0,
) -> Path:
    """Render a mesh from several views to a PNG (faces coloured by label if given).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    path : str or Path
    views : tuple of (elevation, azimuth) pairs, degrees
    face_values : (F,) int64, optional
        Colour faces by this label instead of a flat skin tone.
    size : float
        Subplot size in inches.
    """
    colours: np.ndarray | tuple[float, float, float] = SKIN
    if face_values is not None:
        cmap = _pyplot().get_cmap("tab20")
        colours = np.array([cmap(int(x) % 20)[:3] for x in face_values])
    fig, axes = figure_axes(1, len(views), size)
    for ax, view in zip(axes[0], views, strict=True):
        draw_mesh(ax, vertices, faces, colours, view)
    return save(fig, path)
