"""The pole map as drawable geometry: its domains cut at a height (top view) or along a plane (side)."""

from __future__ import annotations

import numpy as np

from ..polemap.model import PoleMap

__all__ = ["domain_sections", "domain_change_layers", "rings"]

_BIG_MM = 1e4


def _slab(axis: np.ndarray, lo: float, hi: float, z_mm: float):
    """XY polygon of lo <= axis . (x, y, z) <= hi at height z; None when empty, "all" when whole."""
    from shapely.geometry import Polygon
    axy = np.array([axis[0], axis[1]])
    n = float(np.hypot(*axy))
    zpart = float(axis[2]) * z_mm
    if n < 1e-9:
        return "all" if lo <= zpart <= hi else None
    u = axy / n
    t = np.array([-u[1], u[0]])
    a, b = (lo - zpart) / n, (hi - zpart) / n
    return Polygon([u * a - t * _BIG_MM, u * b - t * _BIG_MM, u * b + t * _BIG_MM, u * a + t * _BIG_MM])


def domain_sections(pmap: PoleMap, z_mm: float, view: tuple[float, float, float, float]
                    ) -> list[tuple[object, str, str]]:
    """The map's domains cut at height ``z_mm`` inside ``view`` (xmin, ymin, xmax, ymax).

    Returns a list of (shapely geometry, polarity, label); later regions win where they overlap, as
    in :meth:`PoleMap.domain_ids`. The default domain is left out.
    """
    return [(geom, pol, label) for geom, pol, label, _ in _sections(pmap, z_mm, view)]


def domain_change_layers(pmap: PoleMap, layers_z_mm, view: tuple[float, float, float, float]
                         ) -> list[int]:
    """Layer numbers (1-based) whose target polarity pattern differs from the layer below's.

    A layer's pattern is the set of (region, polarity) its cut at the layer's Z meets inside
    ``view`` (the part's extent): a new region, a region left behind or a stripe of another polarity
    starts a new pattern; stripes of one region with the same polarity (the two S of N-S-S-N) and a
    region whose outline merely grows (a sphere) do not, since the layer map would look the same.
    """
    out: list[int] = []
    below = None
    for k, z in enumerate(np.asarray(layers_z_mm, dtype=float).tolist()):
        pattern = frozenset((region, pol) for _, pol, _, region in _sections(pmap, z, view))
        if below is not None and pattern != below:
            out.append(k + 1)
        below = pattern
    return out


def _sections(pmap: PoleMap, z_mm: float, view) -> list[tuple[object, str, str, str]]:
    """:func:`domain_sections` with each piece's region name as well."""
    from shapely.geometry import box
    view_box = box(*view)
    covered = None
    out: list[tuple[object, str, str, str]] = []
    for region in reversed(pmap.regions):
        sec = region.shape.section(z_mm)
        if sec is None or sec.is_empty:
            continue
        sec = sec.intersection(view_box)
        if covered is not None:
            sec = sec.difference(covered)
        if sec.is_empty:
            continue
        covered = sec if covered is None else covered.union(sec)
        st = region.stripes
        if st is None:
            out.append((sec, region.polarity, region.name, region.name))
            continue
        k = len(st.pattern)
        for i, pol in enumerate(st.pattern):
            hi = st.edges[i + 1] if i + 1 < k else st.edges[-1]
            slab = _slab(st.axis, float(st.edges[i]), float(hi), z_mm)
            if slab is None:
                continue
            if isinstance(slab, str):
                # Horizontal stripes: the whole cut is one stripe (an inner edge takes the upper one).
                if int(st.index(np.array([float(st.axis[2]) * z_mm]))[0]) != i:
                    continue
                piece = sec
            else:
                piece = sec.intersection(slab)
            if not piece.is_empty:
                out.append((piece, pol, f"{region.name} {i + 1}/{k}", region.name))
    return out


def rings(geom) -> list[np.ndarray]:
    """Every boundary ring (and line) of a shapely geometry as (m, 2) arrays."""
    out: list[np.ndarray] = []
    if geom is None or geom.is_empty:
        return out
    gtype = geom.geom_type
    if gtype == "Polygon":
        out.append(np.asarray(geom.exterior.coords))
        out.extend(np.asarray(r.coords) for r in geom.interiors)
    elif gtype in ("MultiPolygon", "GeometryCollection", "MultiLineString"):
        for g in geom.geoms:
            out.extend(rings(g))
    elif gtype in ("LineString", "LinearRing"):
        out.append(np.asarray(geom.coords))
    return out
