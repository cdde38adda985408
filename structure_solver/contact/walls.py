"""Contact walls as plain arrays: half-space planes, 2D segments, 3D triangles.

The structure solver never imports the fluid: the coupling adapter turns the fluid's tank box
and polygon walls into a ``ContactWalls``; a structure-only scene gives
``[[structure.contact.planes]]``.  Vectors have 3 components (z = 0 in 2D).  Planes are
one-sided (the free side is along the normal); segments and triangles are two-sided thin walls
(a particle is pushed away from the closest point).  A 3D polygon is split into a fan of
triangles from its first vertex, so it must be convex.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _pad3(points) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, np.shape(points)[-1])
    out = np.zeros((p.shape[0], 3))
    out[:, :p.shape[1]] = p
    return out


@dataclass(frozen=True)
class ContactWalls:
    plane_point: np.ndarray     # (n_planes, 3)
    plane_normal: np.ndarray    # (n_planes, 3) unit, towards the free side
    segments: np.ndarray        # (n_segments, 2, 3) end points (2D walls)
    triangles: np.ndarray       # (n_triangles, 3, 3) vertices (3D walls)

    @classmethod
    def empty(cls) -> "ContactWalls":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2, 3)), np.zeros((0, 3, 3)))

    @classmethod
    def planes(cls, points, normals) -> "ContactWalls":
        """Half-spaces through ``points`` with free-side ``normals`` (rows; 2 or 3 columns)."""
        p, n = _pad3(points), _pad3(normals)
        length = np.linalg.norm(n, axis=1)
        if np.any(length <= 0.0):
            raise ValueError("structure.contact.planes.normal: must not be the zero vector")
        e = cls.empty()
        return cls(p, n / length[:, None], e.segments, e.triangles)

    @classmethod
    def box(cls, lower, upper, open_top: bool) -> "ContactWalls":
        """The inside of an axis-aligned box (the fluid tank): one plane per face, the top
        face (last axis) left out when ``open_top``."""
        lo, hi = np.asarray(lower, float), np.asarray(upper, float)
        dim = lo.size
        pts, nrm = [], []
        for a in range(dim):
            e = np.zeros(dim)
            e[a] = 1.0
            pts.append(lo)
            nrm.append(e)
            if not (open_top and a == dim - 1):
                pts.append(hi)
                nrm.append(-e)
        return cls.planes(np.array(pts), np.array(nrm))

    @classmethod
    def polylines(cls, lines) -> "ContactWalls":
        """2D walls: ``lines`` of (points, closed); each consecutive pair is a segment."""
        segs = []
        for points, closed in lines:
            p = _pad3(points)
            q = np.vstack([p, p[:1]]) if closed else p
            segs.append(np.stack([q[:-1], q[1:]], axis=1))
        e = cls.empty()
        return cls(e.plane_point, e.plane_normal,
                   np.concatenate(segs) if segs else e.segments, e.triangles)

    @classmethod
    def polygons(cls, polygons) -> "ContactWalls":
        """3D walls: each convex planar polygon (points) as a fan of triangles."""
        tris = []
        for points in polygons:
            p = _pad3(points)
            for k in range(1, p.shape[0] - 1):
                tris.append(np.stack([p[0], p[k], p[k + 1]]))
        e = cls.empty()
        return cls(e.plane_point, e.plane_normal, e.segments,
                   np.array(tris).reshape(-1, 3, 3) if tris else e.triangles)

    def __add__(self, other: "ContactWalls") -> "ContactWalls":
        return ContactWalls(*(np.concatenate([a, b]) for a, b in (
            (self.plane_point, other.plane_point), (self.plane_normal, other.plane_normal),
            (self.segments, other.segments), (self.triangles, other.triangles))))

    @property
    def n(self) -> int:
        return self.plane_point.shape[0] + self.segments.shape[0] + self.triangles.shape[0]
