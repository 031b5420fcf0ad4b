"""Walls: planes, rectangles, the inside of a cylinder, triangle meshes and fixed spheres, each on a moving body.

Every wall is a rigid body that can translate at a prescribed velocity and rotate at a prescribed
angular velocity about a pivot (which moves with the translation).  Walls are compiled into
element arrays (one row per plane, rectangle, cylinder, triangle or sphere; see
:mod:`gingercal.dem.kernels.wall_geometry`) that the kernels read in the body's reference frame.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gingercal.dem.kernels.wall_geometry import CYLINDER, PLANE, RECTANGLE, SPHERE, TRIANGLE
from gingercal.errors import FileFormatError, InputError

GEOM_WIDTH = 16


def _vec(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"wall: {name} must be 3 finite numbers, found {v!r}")
    return a


def _unit(v, name: str) -> np.ndarray:
    a = _vec(v, name)
    n = np.linalg.norm(a)
    if n == 0:
        raise InputError(f"wall: {name} must be a non-zero vector")
    return a / n


@dataclass(frozen=True)
class Motion:
    """Prescribed rigid motion of a wall: velocity (m/s), angular velocity (rad/s, world) about ``pivot`` (m)."""

    velocity: tuple = (0.0, 0.0, 0.0)
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    pivot: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("velocity", "angular_velocity", "pivot"):
            object.__setattr__(self, name, tuple(_vec(getattr(self, name), name)))


@dataclass(frozen=True)
class Plane:
    """An infinite plane through ``point`` whose ``normal`` points to the particle side (one-sided)."""

    point: tuple
    normal: tuple
    material: int = 1
    motion: Motion = field(default_factory=Motion)

    def elements(self) -> list[tuple[int, np.ndarray]]:
        g = np.zeros(GEOM_WIDTH)
        g[0:3] = _vec(self.point, "point")
        g[3:6] = _unit(self.normal, "normal")
        return [(PLANE, g)]


@dataclass(frozen=True)
class BoundedPlane:
    """A rectangle: centre, normal (particle side), in-plane direction ``axis1`` and half-extents (m)."""

    centre: tuple
    normal: tuple
    axis1: tuple
    half_extents: tuple
    material: int = 1
    motion: Motion = field(default_factory=Motion)

    def elements(self) -> list[tuple[int, np.ndarray]]:
        n = _unit(self.normal, "normal")
        e1 = _vec(self.axis1, "axis1")
        e1 = e1 - (e1 @ n) * n
        if np.linalg.norm(e1) < 1e-12:
            raise InputError("wall: axis1 of a bounded plane must not be parallel to its normal")
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        a, b = (float(x) for x in self.half_extents)
        if not (a > 0 and b > 0):
            raise InputError(f"wall: half_extents must be > 0 m, found {self.half_extents}")
        g = np.zeros(GEOM_WIDTH)
        g[0:3] = _vec(self.centre, "centre")
        g[3:6] = n
        g[6:9] = e1
        g[9:12] = e2
        g[12] = a
        g[13] = b
        return [(RECTANGLE, g)]


@dataclass(frozen=True)
class Cylinder:
    """The inside of a finite open cylinder: centre of its axis segment, axis, radius, length (m)."""

    centre: tuple
    axis: tuple
    radius: float
    length: float
    material: int = 1
    motion: Motion = field(default_factory=Motion)

    def elements(self) -> list[tuple[int, np.ndarray]]:
        if not (self.radius > 0 and self.length > 0):
            raise InputError(f"wall: cylinder radius and length must be > 0 m, found {self.radius}, {self.length}")
        g = np.zeros(GEOM_WIDTH)
        g[0:3] = _vec(self.centre, "centre")
        g[3:6] = _unit(self.axis, "axis")
        g[6] = self.radius
        g[7] = 0.5 * self.length
        return [(CYLINDER, g)]


@dataclass(frozen=True)
class TriangleMesh:
    """A triangle mesh (two-sided triangles): vertices (k, 3) m and faces (t, 3) int."""

    vertices: np.ndarray
    faces: np.ndarray
    material: int = 1
    motion: Motion = field(default_factory=Motion)

    def elements(self) -> list[tuple[int, np.ndarray]]:
        v = np.asarray(self.vertices, dtype=np.float64)
        f = np.asarray(self.faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise InputError(f"wall: a mesh needs vertices (k, 3) and faces (t, 3), found {v.shape} and {f.shape}")
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise InputError("wall: mesh faces index vertices that do not exist")
        out = []
        for tri in f:
            p = v[tri]
            if np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])) < 1e-300:
                continue  # degenerate triangle: no area, no normal, no contact
            g = np.zeros(GEOM_WIDTH)
            g[0:9] = p.reshape(-1)
            out.append((TRIANGLE, g))
        return out

    @classmethod
    def from_stl(cls, path: str | os.PathLike, scale: float = 1.0, material: int = 1,
                 motion: Motion | None = None) -> "TriangleMesh":
        """Read an STL file (via trimesh); ``scale`` converts its units to m (0.001 for mm)."""
        import trimesh

        path = Path(path)
        try:
            mesh = trimesh.load_mesh(path, file_type="stl", process=False)
        except FileNotFoundError:
            raise FileFormatError(f"{path}: file not found") from None
        except Exception as exc:  # trimesh raises many types for a bad file
            raise FileFormatError(f"{path}: not a readable STL mesh ({exc})") from None
        return cls(np.asarray(mesh.vertices) * scale, np.asarray(mesh.faces), material, motion or Motion())


@dataclass(frozen=True)
class SphereSet:
    """A wall body made of fixed spheres: centres (k, 3) m and radii (k,) m, in the body's reference pose.

    Builds "a bed of fixed ginger pieces": the clump spheres of pieces glued to a plate (place each
    piece's clump spheres in the world and pass them all here). A particle sphere of radius r touches
    a wall sphere of radius R_w as two spheres do: Hertz with R* = r R_w / (r + R_w) (the rolling
    radius likewise) and the particle's own mass (the wall is fixed: infinite mass). The spheres move
    with the wall body (``motion``) like every other wall element.
    """

    centres: np.ndarray
    radii: np.ndarray
    material: int = 1
    motion: Motion = field(default_factory=Motion)

    def elements(self) -> list[tuple[int, np.ndarray]]:
        c = np.asarray(self.centres, dtype=np.float64)
        r = np.asarray(self.radii, dtype=np.float64).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0:
            raise InputError(f"wall: a sphere set needs centres (k, 3) with k >= 1, found {c.shape}")
        if r.shape != (c.shape[0],):
            raise InputError(f"wall: a sphere set needs one radius per centre, found {r.shape[0]} radii for "
                             f"{c.shape[0]} centres")
        if not np.all(np.isfinite(c)):
            raise InputError("wall: sphere-set centres must be finite (m)")
        if not (np.all(np.isfinite(r)) and np.all(r > 0)):
            raise InputError("wall: sphere-set radii must be finite and > 0 (m)")
        out = []
        for k in range(c.shape[0]):
            g = np.zeros(GEOM_WIDTH)
            g[0:3] = c[k]
            g[3] = r[k]
            out.append((SPHERE, g))
        return out


Wall = Plane | BoundedPlane | Cylinder | TriangleMesh | SphereSet


def compile_walls(walls: list) -> dict[str, np.ndarray]:
    """Element and body arrays of the kernels for a list of walls (each wall is one body).

    Returns
    -------
    dict with ``wall_type`` (nw,) int64, ``wall_body`` (nw,) int64, ``wall_mat`` (nw,) int64,
    ``wall_geom`` (nw, 16) float64, ``body_rot`` (nb, 3, 3), ``body_pivot0`` (nb, 3),
    ``body_pivot`` (nb, 3), ``body_vel`` (nb, 3), ``body_omega`` (nb, 3) float64.
    """
    types, bodies, mats, geoms = [], [], [], []
    nb = len(walls)
    body_rot = np.tile(np.eye(3), (nb, 1, 1))
    pivot = np.zeros((nb, 3))
    vel = np.zeros((nb, 3))
    omega = np.zeros((nb, 3))
    for b, w in enumerate(walls):
        if not isinstance(w, (Plane, BoundedPlane, Cylinder, TriangleMesh, SphereSet)):
            raise InputError(f"wall {b}: expected Plane, BoundedPlane, Cylinder, TriangleMesh or SphereSet, found "
                             f"{type(w).__name__}")
        for kind, g in w.elements():
            types.append(kind)
            bodies.append(b)
            mats.append(int(w.material))
            geoms.append(g)
        pivot[b] = w.motion.pivot
        vel[b] = w.motion.velocity
        omega[b] = w.motion.angular_velocity
    return {
        "wall_type": np.array(types, dtype=np.int64),
        "wall_body": np.array(bodies, dtype=np.int64),
        "wall_mat": np.array(mats, dtype=np.int64),
        "wall_geom": np.array(geoms, dtype=np.float64).reshape(-1, GEOM_WIDTH),
        "body_rot": np.ascontiguousarray(body_rot),
        "body_pivot0": pivot.copy(),
        "body_pivot": pivot.copy(),
        "body_vel": vel,
        "body_omega": omega,
    }


def _unit_sphere_triangles(subdivisions: int = 1) -> np.ndarray:
    """(t, 3, 3) triangles of a unit sphere: an icosahedron subdivided ``subdivisions`` times (80 triangles for 1)."""
    p = (1.0 + math.sqrt(5.0)) / 2.0
    v = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
         (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    vv = np.array(v, dtype=np.float64)
    tris = vv[np.array(f)]
    tris /= np.linalg.norm(tris, axis=2, keepdims=True)
    for _ in range(subdivisions):
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        ab, bc, ca = a + b, b + c, c + a
        ab /= np.linalg.norm(ab, axis=1, keepdims=True)
        bc /= np.linalg.norm(bc, axis=1, keepdims=True)
        ca /= np.linalg.norm(ca, axis=1, keepdims=True)
        tris = np.concatenate([np.stack(t, 1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    return tris


_SPHERE_TRIS = _unit_sphere_triangles(1)


def wall_triangles(a: dict[str, np.ndarray], plane_size: float = 1.0, segments: int = 48) -> np.ndarray:
    """Triangles (t, 3, 3) m of every wall element in its current pose, for VTK output.

    Infinite planes are drawn as squares of side ``plane_size`` around their point; cylinders
    with ``segments`` facets; fixed spheres as subdivided icosahedra (80 triangles each).
    """
    tris = []
    body_of_tri = []
    for w in range(a["wall_type"].shape[0]):
        g = a["wall_geom"][w]
        kind = a["wall_type"][w]
        before = len(tris)
        if kind == PLANE or kind == RECTANGLE:
            n = g[3:6]
            if kind == PLANE:
                e1 = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
                e1 /= np.linalg.norm(e1)
                e2 = np.cross(n, e1)
                ha = hb = 0.5 * plane_size
            else:
                e1, e2, ha, hb = g[6:9], g[9:12], g[12], g[13]
            c = g[0:3]
            q = [c - ha * e1 - hb * e2, c + ha * e1 - hb * e2, c + ha * e1 + hb * e2, c - ha * e1 + hb * e2]
            tris += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
        elif kind == CYLINDER:
            c, u, R, h = g[0:3], g[3:6], g[6], g[7]
            e1 = np.cross(u, [1.0, 0, 0] if abs(u[0]) < 0.9 else [0, 1.0, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            ang = np.linspace(0, 2 * math.pi, segments + 1)
            rim = [R * (math.cos(t) * e1 + math.sin(t) * e2) for t in ang]
            for k in range(segments):
                p0, p1 = c - h * u + rim[k], c - h * u + rim[k + 1]
                p2, p3 = c + h * u + rim[k + 1], c + h * u + rim[k]
                tris += [[p0, p1, p2], [p0, p2, p3]]
        elif kind == SPHERE:
            tris += list(g[0:3] + g[3] * _SPHERE_TRIS)
        else:
            tris.append(g[0:9].reshape(3, 3))
        body_of_tri += [a["wall_body"][w]] * (len(tris) - before)
    out = np.array(tris, dtype=np.float64).reshape(-1, 3, 3)
    if out.shape[0] == 0:
        return out
    # pose of each triangle's element body: x = R (x_ref - pivot0) + pivot
    b = np.array(body_of_tri)
    R = a["body_rot"][b]
    return np.einsum("tij,tkj->tki", R, out - a["body_pivot0"][b][:, None, :]) + a["body_pivot"][b][:, None, :]
