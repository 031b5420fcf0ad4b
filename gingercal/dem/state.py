"""Typed struct-of-arrays state of rigid multi-sphere clumps (a single sphere is a clump of one).

Conventions
-----------
* Quaternions are ``(w, x, y, z)`` unit quaternions rotating body-frame vectors into the world frame.
* The body frame of a clump is its principal frame with the origin at its centre of mass; the
  inertia tensor there is ``diag(inertia)``.
* Angular velocity is stored in the body frame (``omega_body``), as Euler's equations want it.
* The spheres of clump ``c`` are the contiguous block ``clump_start[c]:clump_start[c+1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gingercal.errors import InputError

F64 = np.float64
I64 = np.int64


@dataclass(frozen=True)
class ClumpTemplate:
    """The rigid shape of one kind of clump, in its principal frame (what gingercal.io.clump gives).

    Attributes
    ----------
    centres : (k, 3) float64, m
        Sphere centres relative to the centre of mass, in the principal frame.
    radii : (k,) float64, m
    mass : float, kg
    inertia : (3,) float64, kg m²
        Principal moments of inertia.
    """

    centres: np.ndarray
    radii: np.ndarray
    mass: float
    inertia: np.ndarray

    def __post_init__(self) -> None:
        c = np.ascontiguousarray(self.centres, dtype=F64)
        r = np.ascontiguousarray(self.radii, dtype=F64)
        inertia = np.ascontiguousarray(self.inertia, dtype=F64).reshape(-1)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 1:
            raise InputError(f"clump template: centres must have shape (k, 3), k >= 1, found {c.shape}")
        if r.shape != (c.shape[0],):
            raise InputError(f"clump template: radii must have shape ({c.shape[0]},), found {r.shape}")
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r)) and np.all(r > 0)):
            raise InputError("clump template: centres must be finite and radii finite and > 0")
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise InputError(f"clump template: mass must be finite and > 0 kg, found {self.mass}")
        if inertia.shape != (3,) or not np.all(np.isfinite(inertia)) or np.any(inertia <= 0):
            raise InputError(f"clump template: inertia must be 3 positive principal moments (kg m^2), found {inertia}")
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "inertia", inertia)

    @classmethod
    def from_clump(cls, clump) -> "ClumpTemplate":
        """From a :class:`gingercal.io.clump.Clump` (body frame = principal frame, origin at the centre of mass)."""
        return cls(clump.centres, clump.radii, float(clump.mass), clump.inertia_principal)

    @classmethod
    def sphere(cls, radius: float, density: float) -> "ClumpTemplate":
        """A solid sphere: mass 4/3 π R³ ρ, inertia 2/5 m R²."""
        m = 4.0 / 3.0 * math.pi * radius ** 3 * density
        return cls(np.zeros((1, 3)), np.array([radius]), m, np.full(3, 0.4 * m * radius ** 2))


@dataclass
class State:
    """The dynamic state of every clump and the static description of every sphere.

    Attributes
    ----------
    pos : (n, 3) float64, m             centre of mass in the world frame
    quat : (n, 4) float64               body -> world rotation, (w, x, y, z)
    vel : (n, 3) float64, m/s
    omega_body : (n, 3) float64, rad/s  angular velocity in the body frame
    mass : (n,) float64, kg
    inertia : (n, 3) float64, kg m²     principal moments
    sphere_clump : (m,) int64           owning clump of each sphere (non-decreasing)
    sphere_offset : (m, 3) float64, m   centre in the body frame
    sphere_radius : (m,) float64, m
    sphere_material : (m,) int64        material id (see MaterialTable)
    clump_start : (n + 1,) int64        spheres of clump c: clump_start[c]:clump_start[c+1]
    """

    pos: np.ndarray
    quat: np.ndarray
    vel: np.ndarray
    omega_body: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    sphere_clump: np.ndarray
    sphere_offset: np.ndarray
    sphere_radius: np.ndarray
    sphere_material: np.ndarray
    clump_start: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.check()

    @property
    def n_clumps(self) -> int:
        return self.pos.shape[0]

    @property
    def n_spheres(self) -> int:
        return self.sphere_radius.shape[0]

    def check(self) -> None:
        """Check shapes, dtypes, finiteness and the clump ordering once; make arrays contiguous."""
        n = np.asarray(self.pos).shape[0] if np.asarray(self.pos).ndim == 2 else -1
        specs = {"pos": (n, 3), "quat": (n, 4), "vel": (n, 3), "omega_body": (n, 3), "mass": (n,), "inertia": (n, 3)}
        for name, shape in specs.items():
            a = np.ascontiguousarray(getattr(self, name), dtype=F64)
            if a.shape != shape:
                raise InputError(f"state: {name} must have shape {shape}, found {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(f"state: {name} has non-finite values")
            setattr(self, name, a)
        if n < 1:
            raise InputError("state: needs at least one clump")
        if np.any(self.mass <= 0) or np.any(self.inertia <= 0):
            raise InputError("state: mass and principal inertia must be > 0")
        qn = np.linalg.norm(self.quat, axis=1)
        if np.any(np.abs(qn - 1.0) > 1e-6):
            raise InputError(f"state: quaternions must be unit length (largest deviation {np.max(np.abs(qn - 1)):.3g})")
        self.quat = np.ascontiguousarray(self.quat / qn[:, None])
        m = np.asarray(self.sphere_radius).shape[0]
        self.sphere_clump = np.ascontiguousarray(self.sphere_clump, dtype=I64)
        self.sphere_material = np.ascontiguousarray(self.sphere_material, dtype=I64)
        self.sphere_offset = np.ascontiguousarray(self.sphere_offset, dtype=F64)
        self.sphere_radius = np.ascontiguousarray(self.sphere_radius, dtype=F64)
        for name, shape in {"sphere_clump": (m,), "sphere_offset": (m, 3), "sphere_radius": (m,),
                            "sphere_material": (m,)}.items():
            if getattr(self, name).shape != shape:
                raise InputError(f"state: {name} must have shape {shape}, found {getattr(self, name).shape}")
        if np.any(self.sphere_radius <= 0) or not np.all(np.isfinite(self.sphere_radius)):
            raise InputError("state: sphere radii must be finite and > 0")
        if np.any(np.diff(self.sphere_clump) < 0) or self.sphere_clump[0] < 0 or self.sphere_clump[-1] >= n:
            raise InputError("state: sphere_clump must be non-decreasing clump indices in [0, n_clumps)")
        counts = np.bincount(self.sphere_clump, minlength=n)
        if np.any(counts == 0):
            raise InputError(f"state: clump {int(np.argmin(counts))} has no sphere")
        self.clump_start = np.concatenate([[0], np.cumsum(counts)]).astype(I64)

    def copy(self) -> "State":
        return State(**{k: np.array(getattr(self, k)) for k in self.__dataclass_fields__ if k != "clump_start"})

    def take(self, clumps) -> "State":
        """The clumps ``clumps`` (indices, in that order) as a new state numbered 0..k-1, each with its spheres in order."""
        keep = np.asarray(clumps, dtype=I64).ravel()
        if keep.size == 0 or keep.min() < 0 or keep.max() >= self.n_clumps:
            raise InputError(f"state: clump indices must be in [0, {self.n_clumps}) and at least one")
        start, sph, sclump = regroup_spheres(self.clump_start, keep)
        return State(pos=self.pos[keep], quat=self.quat[keep], vel=self.vel[keep], omega_body=self.omega_body[keep],
                     mass=self.mass[keep], inertia=self.inertia[keep], sphere_clump=sclump,
                     sphere_offset=self.sphere_offset[sph], sphere_radius=self.sphere_radius[sph],
                     sphere_material=self.sphere_material[sph])

    def spatial_order(self, cell: float) -> np.ndarray:
        """Clump indices sorted by the cell (edge ``cell``, m) of their centre, the box's longest axis slowest.

        Clumps near in space come out near in index (ties keep the input order: deterministic).
        """
        return spatial_order(self.pos, cell)

    def sphere_positions(self) -> np.ndarray:
        """(m, 3) float64 world sphere centres (plain NumPy; for set-up and output)."""
        R = quat_to_matrix_np(self.quat)
        return self.pos[self.sphere_clump] + np.einsum("mij,mj->mi", R[self.sphere_clump], self.sphere_offset)

    def omega_world(self) -> np.ndarray:
        """(n, 3) float64 angular velocity in the world frame, rad/s."""
        return np.einsum("nij,nj->ni", quat_to_matrix_np(self.quat), self.omega_body)


def regroup_spheres(clump_start: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The spheres of the clumps ``keep`` (in that order), each clump's consecutive as before.

    Returns the new ``clump_start`` (k + 1,), the old index of each new sphere and each new sphere's
    new clump index (int64).
    """
    counts = np.diff(clump_start)[keep]
    start = np.concatenate([[0], np.cumsum(counts)])
    sph = np.repeat(clump_start[keep] - start[:-1], counts) + np.arange(start[-1])
    return start, sph, np.repeat(np.arange(keep.size, dtype=I64), counts)


def spatial_order(x: np.ndarray, cell: float) -> np.ndarray:
    """Indices of the points ``x`` (k, 3) sorted by their cell (edge ``cell``, m), the longest axis slowest.

    Ties keep the given order (a stable sort: the same points give the same order).
    """
    lo = x.min(axis=0)
    c = np.floor((x - lo) / cell).astype(I64)
    axes = np.argsort(-(x.max(axis=0) - lo), kind="stable")  # longest extent first
    return np.lexsort((c[:, axes[2]], c[:, axes[1]], c[:, axes[0]]))


def quat_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """(n, 4) unit quaternions (w, x, y, z) -> (n, 3, 3) rotation matrices (body -> world)."""
    q = np.asarray(q, dtype=F64).reshape(-1, 4)
    if q.shape[0] == 1:  # one pose (the scenes' per-sample call): Python floats, the same operations
        w, x, y, z = q[0].tolist()
        return np.array([[[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                          [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                          [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]])
    w, x, y, z = q.T
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    # filled entry by entry: the scenes call this every sample, and nested np.stack cost ~50 µs a call
    R = np.empty((q.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (yy + zz)
    R[:, 0, 1] = 2 * (xy - wz)
    R[:, 0, 2] = 2 * (xz + wy)
    R[:, 1, 0] = 2 * (xy + wz)
    R[:, 1, 1] = 1 - 2 * (xx + zz)
    R[:, 1, 2] = 2 * (yz - wx)
    R[:, 2, 0] = 2 * (xz - wy)
    R[:, 2, 1] = 2 * (yz + wx)
    R[:, 2, 2] = 1 - 2 * (xx + yy)
    return R


def assemble(
    templates: list[ClumpTemplate],
    kinds: np.ndarray,
    positions: np.ndarray,
    quaternions: np.ndarray | None = None,
    velocities: np.ndarray | None = None,
    omega_body: np.ndarray | None = None,
    material: int = 0,
) -> State:
    """Build a :class:`State` from clump templates.

    Parameters
    ----------
    templates : list of ClumpTemplate
    kinds : (n,) int
        Template index of each clump.
    positions : (n, 3) float64, m
        Centres of mass.
    quaternions : (n, 4) float64 or None
        Orientations (identity when None).
    velocities, omega_body : (n, 3) float64 or None
        m/s and body-frame rad/s (zero when None).
    material : int
        Material id of every sphere.
    """
    kinds = np.asarray(kinds, dtype=I64).reshape(-1)
    n = kinds.shape[0]
    if np.any(kinds < 0) or np.any(kinds >= len(templates)):
        raise InputError(f"assemble: template indices must be in [0, {len(templates)}), found {kinds.min()}..{kinds.max()}")
    positions = np.asarray(positions, dtype=F64)
    if positions.shape != (n, 3):
        raise InputError(f"assemble: positions must have shape ({n}, 3), found {positions.shape}")
    q = np.tile([1.0, 0, 0, 0], (n, 1)) if quaternions is None else np.asarray(quaternions, dtype=F64)
    v = np.zeros((n, 3)) if velocities is None else np.asarray(velocities, dtype=F64)
    w = np.zeros((n, 3)) if omega_body is None else np.asarray(omega_body, dtype=F64)
    counts = np.array([templates[k].radii.shape[0] for k in kinds], dtype=I64)
    sc = np.repeat(np.arange(n, dtype=I64), counts)
    offs = np.concatenate([templates[k].centres for k in kinds]) if n else np.zeros((0, 3))
    rad = np.concatenate([templates[k].radii for k in kinds]) if n else np.zeros(0)
    return State(
        pos=positions, quat=q, vel=v, omega_body=w,
        mass=np.array([templates[k].mass for k in kinds]),
        inertia=np.stack([templates[k].inertia for k in kinds]),
        sphere_clump=sc, sphere_offset=offs, sphere_radius=rad,
        sphere_material=np.full(rad.shape[0], material, dtype=I64),
    )


def spheres(positions: np.ndarray, radii: np.ndarray | float, density: float, velocities: np.ndarray | None = None,
            omega: np.ndarray | None = None, material: int = 0) -> State:
    """A state of single solid spheres (each a clump of one); ``omega`` is world = body for a sphere."""
    positions = np.asarray(positions, dtype=F64).reshape(-1, 3)
    n = positions.shape[0]
    r = np.broadcast_to(np.asarray(radii, dtype=F64), (n,)).copy()
    m = 4.0 / 3.0 * math.pi * r ** 3 * density
    return State(
        pos=positions, quat=np.tile([1.0, 0, 0, 0], (n, 1)),
        vel=np.zeros((n, 3)) if velocities is None else velocities,
        omega_body=np.zeros((n, 3)) if omega is None else omega,
        mass=m, inertia=np.repeat((0.4 * m * r ** 2)[:, None], 3, axis=1),
        sphere_clump=np.arange(n), sphere_offset=np.zeros((n, 3)), sphere_radius=r,
        sphere_material=np.full(n, material),
    )
