"""The toolpath in 3D: every bead a thin box (bead width x layer height), coloured by polarity.

One mesh per realised polarity ("N", "S", "off") in a trimesh Scene, with vertex colours (glTF
COLOR_0 over the default white material, so any glTF viewer shows them; no normals: viewers shade
the boxes flat). Big files are merged and simplified first
(:mod:`gcodemag.preview.polylines`).
"""

from __future__ import annotations

import numpy as np

from ..polemap.model import POLARITIES
from .data import Toolpath
from .polylines import merged_polylines
from .style import hex_to_rgb, palette as get_palette

__all__ = ["toolpath_scene", "bead_boxes", "MAX_GLB_SEGMENTS"]

MAX_GLB_SEGMENTS = 80_000

# Box corners per segment: 0-3 at the start (left top, right top, right bottom, left bottom), 4-7 at
# the end; faces wound outwards.
_FACES = np.array([
    [0, 1, 5], [0, 5, 4],   # top
    [3, 7, 6], [3, 6, 2],   # bottom
    [0, 4, 7], [0, 7, 3],   # left
    [1, 2, 6], [1, 6, 5],   # right
    [0, 3, 2], [0, 2, 1],   # start cap
    [4, 5, 6], [4, 6, 7],   # end cap
])


def bead_boxes(p0: np.ndarray, p1: np.ndarray, width_mm: np.ndarray, height_mm: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Boxes for beads from p0 to p1 ((n, 3) bed mm, Z the bead's top).

    Returns (vertices (8n, 3), faces (12n, 3)).
    """
    n = len(p0)
    d = p1[:, :2] - p0[:, :2]
    length = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(length > 0, length, 1.0)
    nx, ny = -d[:, 1] / safe, d[:, 0] / safe
    nx = np.where(length > 0, nx, 1.0)
    hw = 0.5 * width_mm
    off = np.column_stack([nx * hw, ny * hw, np.zeros(n)])
    down = np.column_stack([np.zeros(n), np.zeros(n), -height_mm])
    corners = []
    for base in (p0, p1):
        corners += [base + off, base - off, base - off + down, base + off + down]
    verts = np.stack(corners, axis=1).reshape(-1, 3)
    faces = (_FACES[None, :, :] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)
    return verts, faces


def toolpath_scene(tp: Toolpath, *, palette: str | None = None, max_segments: int = MAX_GLB_SEGMENTS):
    """A trimesh Scene of the extrusions. Returns (scene, notes)."""
    import trimesh
    pal = get_palette(palette)
    pl, notes = merged_polylines(tp, max_segments)
    scene = trimesh.Scene()
    counts = np.diff(pl.offsets)
    if len(pl):
        owner = np.repeat(np.arange(len(pl)), counts - 1)
        starts = _starts(pl.offsets)
    else:
        owner = starts = np.zeros(0, dtype=np.int64)
    for code, name in enumerate(POLARITIES):
        sel = owner[pl.realised[owner] == code]
        st = starts[pl.realised[owner] == code]
        if not len(sel):
            continue
        z = pl.z_mm[sel]
        p0 = np.column_stack([pl.xy[st], z])
        p1 = np.column_stack([pl.xy[st + 1], z])
        verts, faces = bead_boxes(p0, p1, pl.width_mm[sel], pl.height_mm[sel])
        rgba = np.array([*hex_to_rgb(pal[name]), 255], dtype=np.uint8)
        mesh = trimesh.Trimesh(verts, faces, process=False,
                               vertex_colors=np.tile(rgba, (len(verts), 1)))
        scene.add_geometry(mesh, geom_name=name, node_name=name)
    return scene, notes


def _starts(offsets: np.ndarray) -> np.ndarray:
    """Index of every segment's first point, for polylines given by ``offsets``."""
    counts = np.diff(offsets) - 1
    total = int(counts.sum())
    base = np.repeat(offsets[:-1], counts)
    within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return base + within
