"""Beds of fixed ginger pieces for the particle-particle scenes: half pieces tiled on a plate, placed on any plane.

The lab glues cut ginger onto its plates so that the test piece strikes, slides or rolls on ginger
(method.md, particle-particle tests; "Where the protocol is silent": the halves of one template
piece tiled on the plate).  A bed is built in the *plate frame* (x along the plate, y across it,
z along its normal, z = 0 the plate surface) as fixed spheres, then mapped onto a plane of the
scene and handed to the engine as one :class:`gingercal.dem.walls.SphereSet` of the particle's
own material (:data:`gingercal.scenes.base.PARTICLE`), so a piece touching it uses the
particle-particle pair of the material table (e, μ, μ_r of particle-particle).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from gingercal.dem.contact_params import MaterialTable
from gingercal.dem.state import ClumpTemplate
from gingercal.dem.walls import BoundedPlane, Motion, SphereSet
from gingercal.errors import InputError
from gingercal.scenes.base import PARTICLE, SceneMaterials, check_choice

#: Bed kinds: glued half pieces (the default), a square lattice of equal spheres (a reference
#: surface for tests), or a flat plate of the particle's material (no spheres at all).
BED_KINDS = ("halves", "lattice", "plate")


@dataclass(frozen=True)
class BedOptions:
    """How a bed is built (SI units).

    Attributes
    ----------
    kind : {"halves", "lattice", "plate"}
        ``halves``: the halves of the scene's template piece tiled on the plate (default);
        ``lattice``: a square lattice of spheres of radius ``sphere_radius`` at pitch
        ``lattice_pitch``, centres on the plate surface; ``plate``: no spheres, the plate itself is
        made of the particle's material (a smooth ginger surface).
    halves : {"both", "upper", "lower"}
        Which halves are tiled: both (alternating, like one piece cut in two) or one of them.
    yaw : {"aligned", "random"}
        ``aligned``: every half's long axis along the plate's x (the pp-sliding test's "axes
        parallel"), turned by 0 or 180° at random; ``random``: a uniform yaw about the plate normal.
    spacing : float, m
        Clear gap between the bounding rectangles of neighbouring halves in the aligned layout
        (the tile pitch is the largest half's footprint plus this, along and across); negative
        values overlap neighbouring halves (fills the valleys between their rounded edges), down
        to −50 mm.
    stagger : float
        Shift of every other row along x, as a fraction of the pitch (0.5: a brick bond).
    sphere_radius, lattice_pitch : float, m
        Of the ``lattice`` kind.
    """

    kind: str = "halves"
    halves: str = "both"
    yaw: str = "aligned"
    spacing: float = 0.0
    stagger: float = 0.5
    sphere_radius: float = 0.004
    lattice_pitch: float = 0.008

    def __post_init__(self) -> None:
        check_choice("bed", "kind", self.kind, BED_KINDS)
        check_choice("bed", "halves", self.halves, ("both", "upper", "lower"))
        check_choice("bed", "yaw", self.yaw, ("aligned", "random"))
        if not (math.isfinite(self.spacing) and self.spacing > -0.05):
            raise InputError(f"bed: spacing must be > -0.05 m (negative: neighbouring halves overlap), found "
                             f"{self.spacing!r}")
        if not (math.isfinite(self.stagger) and 0 <= self.stagger < 1):
            raise InputError(f"bed: stagger must be in [0, 1), found {self.stagger!r}")
        if not (self.sphere_radius > 0 and self.lattice_pitch > 0):
            raise InputError("bed: sphere_radius and lattice_pitch must be > 0 m")

    def describe(self) -> str:
        if self.kind == "plate":
            return "a flat plate of the particle's material (no fixed spheres)"
        if self.kind == "lattice":
            return (f"a square lattice of fixed spheres of radius {self.sphere_radius * 1e3:g} mm at pitch "
                    f"{self.lattice_pitch * 1e3:g} mm, centres on the plate surface")
        which = {"both": "both halves, alternating", "upper": "the upper halves", "lower": "the lower halves"}
        return (f"{which[self.halves]} of the template piece (cut through its principal x-y plane, cut face on "
                f"the plate), yaw {self.yaw}, {self.spacing * 1e3:g} mm spacing, rows staggered by "
                f"{self.stagger:g} of the pitch")


def bed_options(scene: Any) -> BedOptions:
    """The :class:`BedOptions` of a scene's options (its fields ``bed``, ``bed_halves``, ``bed_yaw`` ...)."""
    return BedOptions(kind=scene.bed, halves=scene.bed_halves, yaw=scene.bed_yaw, spacing=scene.bed_spacing,
                      stagger=scene.bed_stagger, sphere_radius=scene.bed_sphere_radius,
                      lattice_pitch=scene.bed_lattice_pitch)


@dataclass(frozen=True)
class Bed:
    """Fixed spheres of a bed in the plate frame.

    Attributes
    ----------
    centres : (k, 3) float64, m
        x along the plate, y across, z along its normal (z = 0 the plate surface); k = 0 for the
        ``plate`` kind.
    radii : (k,) float64, m
    thickness : float, m
        Height of the bed's highest point above the plate surface (the bed's reference surface,
        from which the scenes measure heights and on which they place the piece).
    tiles : int
        Number of half pieces (0 unless ``halves``).
    kind : str
    """

    centres: np.ndarray
    radii: np.ndarray
    thickness: float
    tiles: int
    kind: str

    @property
    def n_spheres(self) -> int:
        return int(self.radii.shape[0])


def half_piece(template: ClumpTemplate, side: str = "upper") -> tuple[np.ndarray, np.ndarray]:
    """The half of a clump cut lengthwise through its principal x-y plane, the cut face down.

    Rule: the cut is the plane z = 0 of the body frame (through the centre of mass, normal to the
    shortest principal axis, so it contains the long axis).  The ``upper`` half keeps every sphere
    that reaches above the cut (centre z > −r: the spheres wholly on that side and those crossing
    the cut), the ``lower`` half every sphere that reaches below it (z < r).  The half is laid
    with its cut face on the plate: the upper half as it is, the lower half turned 180° about the
    long axis (y → −y, z → −z).  The caps of crossing spheres that lie below the cut end up below
    the plate surface, inside the plate, where no piece can touch them.

    Parameters
    ----------
    template : ClumpTemplate
        Body frame = principal frame (x the longest, z the shortest extent).
    side : {"upper", "lower"}

    Returns
    -------
    centres : (k, 3) float64, m
        In the plate frame, the cut face at z = 0, the footprint's bounding rectangle centred on x = y = 0.
    radii : (k,) float64, m
    """
    check_choice("half piece", "side", side, ("upper", "lower"))
    c = np.asarray(template.centres, dtype=np.float64)
    r = np.asarray(template.radii, dtype=np.float64)
    if side == "upper":
        keep = c[:, 2] > -r
        out = c[keep].copy()
    else:
        keep = c[:, 2] < r
        out = c[keep] * np.array([1.0, -1.0, -1.0])
    rr = r[keep].copy()
    if rr.size == 0:  # pragma: no cover - a clump always has spheres on both sides of its centre of mass
        raise InputError("half piece: no sphere of the clump reaches across its principal x-y plane")
    lo = (out[:, :2] - rr[:, None]).min(axis=0)
    hi = (out[:, :2] + rr[:, None]).max(axis=0)
    out[:, :2] -= 0.5 * (lo + hi)
    return out, rr


def _footprint(c: np.ndarray, r: np.ndarray) -> np.ndarray:
    return (c[:, :2] + r[:, None]).max(axis=0) - (c[:, :2] - r[:, None]).min(axis=0)


def build_bed(template: ClumpTemplate | None, half_extents: tuple[float, float], options: BedOptions,
              rng: np.random.Generator) -> Bed:
    """A bed covering the plate rectangle [−a, a] × [−b, b] (plate frame, m).

    ``halves``: tiles on a grid of pitch (L + spacing, W + spacing), L × W the largest footprint of
    the two halves, rows along x, every other row shifted by ``stagger`` × the x pitch; the grid is
    centred on the plate and a tile is kept when its footprint overlaps the plate.  Tiles alternate
    upper and lower halves (``both``) in a checkerboard.  Each tile is turned about the plate
    normal (``yaw``) about its footprint's centre: with a random yaw neighbouring tiles may
    overlap, which a rigid bed of fixed spheres allows.  Finally every sphere whose centre lies off
    the plate is dropped: the halves are trimmed at the plate's edges, so the bed ends where the
    plate does.  ``lattice``: nodes at ((i + ½) p, (j + ½) p) within the plate, symmetric about
    its centre.

    Parameters
    ----------
    template : ClumpTemplate or None
        The piece whose halves are tiled (needed for ``halves``).
    half_extents : (a, b), m
    options : BedOptions
    rng : numpy Generator
        Yaws (and the 0/180° turns of the aligned layout).
    """
    a, b = (float(v) for v in half_extents)
    if not (a > 0 and b > 0):
        raise InputError(f"bed: the plate's half extents must be > 0 m, found {half_extents}")
    if options.kind == "plate":
        return Bed(np.zeros((0, 3)), np.zeros(0), 0.0, 0, "plate")
    if options.kind == "lattice":
        p = options.lattice_pitch
        nx, ny = int(math.floor(a / p + 0.5)), int(math.floor(b / p + 0.5))
        xs = (np.arange(-nx, nx) + 0.5) * p
        ys = (np.arange(-ny, ny) + 0.5) * p
        xs, ys = xs[np.abs(xs) <= a], ys[np.abs(ys) <= b]
        if xs.size == 0 or ys.size == 0:
            raise InputError(f"bed: lattice pitch {p * 1e3:g} mm does not fit on the plate")
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        c = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
        return Bed(c, np.full(c.shape[0], options.sphere_radius), options.sphere_radius, 0, "lattice")
    if template is None:
        raise InputError("bed: the halves bed needs the template piece")
    halves = {s: half_piece(template, s) for s in ("upper", "lower")}
    sides = {"both": ("upper", "lower"), "upper": ("upper",), "lower": ("lower",)}[options.halves]
    fp = np.max([_footprint(*halves[s]) for s in sides], axis=0)
    px, py = fp[0] + options.spacing, fp[1] + options.spacing
    ny = int(math.ceil(b / py)) + 1
    nx = int(math.ceil(a / px)) + 2
    cs, rs = [], []
    tiles = 0
    for j in range(-ny, ny + 1):
        y = j * py
        shift = (j % 2) * options.stagger * px
        for i in range(-nx, nx + 1):
            x = i * px + shift
            if abs(x) >= a + 0.5 * px or abs(y) >= b + 0.5 * py:
                continue
            side = sides[(i + j) % len(sides)]
            hc, hr = halves[side]
            if options.yaw == "random":
                psi = rng.uniform(0.0, 2.0 * math.pi)
            else:
                psi = math.pi * float(rng.integers(0, 2))
            cz, sz = math.cos(psi), math.sin(psi)
            rot = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
            cs.append(hc @ rot.T + np.array([x, y, 0.0]))
            rs.append(hr)
            tiles += 1
    if not cs:
        raise InputError(f"bed: no half piece fits on a plate of {2 * a * 1e3:g} x {2 * b * 1e3:g} mm")
    c = np.vstack(cs)
    r = np.concatenate(rs)
    on = (np.abs(c[:, 0]) <= a) & (np.abs(c[:, 1]) <= b)
    c, r = c[on], r[on]
    return Bed(c, r, float(np.max(c[:, 2] + r)), tiles, "halves")


@dataclass(frozen=True)
class PlateFrame:
    """Where a plate lies in the world: ``origin`` (3,) m, unit ``e1`` (plate x), ``e2`` (y), ``normal`` (z)."""

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray

    @classmethod
    def of(cls, origin, e1, normal) -> "PlateFrame":
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        u = np.asarray(e1, dtype=np.float64)
        u = u - (u @ n) * n
        u = u / np.linalg.norm(u)
        return cls(np.asarray(origin, dtype=np.float64), u, np.cross(n, u), n)

    def to_world(self, p: np.ndarray) -> np.ndarray:
        """(k, 3) plate-frame points -> world, m."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        return self.origin + p[:, :1] * self.e1 + p[:, 1:2] * self.e2 + p[:, 2:3] * self.normal


@dataclass(frozen=True)
class Rect:
    """A plate rectangle for contact tests: its ``frame`` (origin at its centre) and half extents (a, b), m."""

    frame: PlateFrame
    half_extents: tuple

    def gaps(self, x: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(m,) distance from each sphere's surface to the nearest point of the rectangle, m (< 0: overlap)."""
        f = self.frame
        d = x - f.origin
        u = np.clip(d @ f.e1, -self.half_extents[0], self.half_extents[0])
        v = np.clip(d @ f.e2, -self.half_extents[1], self.half_extents[1])
        p = f.origin + u[:, None] * f.e1 + v[:, None] * f.e2
        return np.linalg.norm(x - p, axis=1) - r


def place_bed(bed: Bed, frame: PlateFrame) -> tuple[np.ndarray, np.ndarray]:
    """World centres (k, 3) m and radii (k,) m of a bed lying on the plate ``frame``."""
    return frame.to_world(bed.centres), bed.radii.copy()


def bed_walls(bed: Bed, frame: PlateFrame, half_extents: tuple[float, float], plate_material: int,
              motion: Motion | None = None) -> list:
    """The plate (a BoundedPlane) and, unless the bed is a bare ``plate``, its SphereSet: walls 0 and 1.

    The plate under a bed of spheres is of ``plate_material`` (steel: what shows between the
    halves); a ``plate`` bed is the particle's own material.  Both bodies get the same ``motion``
    (a tilting plate turns its bed with it: give both the same angular velocity later).
    """
    m = motion or Motion()
    mat = PARTICLE if bed.kind == "plate" else plate_material
    walls: list = [BoundedPlane(tuple(frame.origin), tuple(frame.normal), tuple(frame.e1),
                                (float(half_extents[0]), float(half_extents[1])), material=mat, motion=m)]
    if bed.n_spheres:
        c, r = place_bed(bed, frame)
        walls.append(SphereSet(c, r, material=PARTICLE, motion=m))
    return walls


# -- contact geometry ------------------------------------------------------------------------


def first_contact(x: np.ndarray, r: np.ndarray, bed_c: np.ndarray, bed_r: np.ndarray, direction: np.ndarray,
                  plate: Rect | None = None) -> tuple[float, np.ndarray]:
    """How far a rigid set of spheres translates along ``direction`` before it first touches the bed.

    Exact for a pure translation (a piece falling from rest does not rotate): for each pair the
    smaller root s of |x_i + s u − c_j| = r_i + R_j, and for the plate (centre p, normal n) the s
    at which (x_i + s u − p)·n = r_i with the touching point inside the rectangle (its edges are
    not tested: a bed covers them).

    Parameters
    ----------
    x : (m, 3) float64, m ; r : (m,) float64, m
        The piece's spheres.
    bed_c : (k, 3) float64, m ; bed_r : (k,) float64, m
        Fixed spheres (k may be 0).
    direction : (3,) float64
        Unit vector of the translation.
    plate : Rect or None
        The plate under the bed (its particle side along its normal).

    Returns
    -------
    s : float, m
        Distance to the first contact (inf if none; negative if already overlapping).
    point : (3,) float64, m
        The contact point at that moment (on the bed's surface).
    """
    u = np.asarray(direction, dtype=np.float64)
    u = u / np.linalg.norm(u)
    best, point = math.inf, np.full(3, np.nan)
    if bed_r.size:
        d = x[:, None, :] - bed_c[None, :, :]
        rho = r[:, None] + bed_r[None, :]
        du = d @ u
        disc = du * du - np.einsum("ijk,ijk->ij", d, d) + rho * rho
        with np.errstate(invalid="ignore"):
            s = np.where(disc >= 0, -du - np.sqrt(np.maximum(disc, 0.0)), np.inf)
        s = np.where((disc >= 0) & (-du + np.sqrt(np.maximum(disc, 0.0)) > 0), s, np.inf)
        k = int(np.argmin(s))
        i, j = np.unravel_index(k, s.shape)
        if s[i, j] < best:
            best = float(s[i, j])
            xi = x[i] + best * u
            point = bed_c[j] + bed_r[j] * (xi - bed_c[j]) / np.linalg.norm(xi - bed_c[j])
    if plate is not None:
        f = plate.frame
        n = f.normal
        un = float(u @ n)
        if un < 0:
            s = (r - (x - f.origin) @ n) / un
            foot = x + s[:, None] * u - r[:, None] * n
            rel = foot - f.origin
            inside = (np.abs(rel @ f.e1) <= plate.half_extents[0]) & (np.abs(rel @ f.e2) <= plate.half_extents[1])
            s = np.where(inside, s, np.inf)
            i = int(np.argmin(s))
            if s[i] < best:
                best = float(s[i])
                point = foot[i]
    return best, point


def touching(x: np.ndarray, r: np.ndarray, bed_c: np.ndarray, bed_r: np.ndarray, plate: Rect | None = None,
             tol: float = 0.0) -> bool:
    """Whether any sphere of the piece overlaps a bed sphere or the plate rectangle (gap < ``tol`` m)."""
    if bed_r.size:
        # only the bed spheres within the piece's bounding sphere can touch it
        centre = x.mean(axis=0)
        reach = float(np.max(np.linalg.norm(x - centre, axis=1) + r)) + tol
        dc = bed_c - centre
        close = np.einsum("ij,ij->i", dc, dc) < (reach + bed_r) ** 2
        bed_c, bed_r = bed_c[close], bed_r[close]
    if bed_r.size:
        d2 = np.sum((x[:, None, :] - bed_c[None, :, :]) ** 2, axis=2)
        rho = r[:, None] + bed_r[None, :] + tol
        if bool(np.any(d2 < rho * rho)):
            return True
    if plate is not None and bool(np.any(plate.gaps(x, r) < tol)):
        return True
    return False


def near(bed_c: np.ndarray, bed_r: np.ndarray, centre: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The bed spheres within ``radius`` m of ``centre`` (a piece's reach), to keep contact tests cheap."""
    if bed_r.size == 0:
        return bed_c, bed_r
    keep = np.linalg.norm(bed_c - centre, axis=1) < radius + bed_r
    return bed_c[keep], bed_r[keep]


# -- materials -------------------------------------------------------------------------------


def particle_particle_materials(mats: SceneMaterials, overrides: Mapping[str, float] | None = None) -> SceneMaterials:
    """The scene's materials with the particle-particle pair's contact properties replaced.

    The bed is the particle's own material, so the pp scenes run on the (0, 0) pair; the new values
    show in ``SceneMaterials.describe()["pairs"]`` (``overrides`` there stays the particle-steel one).

    Parameters
    ----------
    mats : SceneMaterials
    overrides : mapping, optional
        ``restitution`` / ``sliding_friction`` / ``rolling_friction`` of particle-particle.
    """
    key = (PARTICLE, PARTICLE)
    if key not in mats.table.pairs:
        raise InputError("materials: no particle-particle contact parameters; the particle-particle scenes need "
                         "the [contacts.particle-particle] table")
    ov = dict(overrides or {})
    allowed = {"restitution", "sliding_friction", "rolling_friction"}
    bad = set(ov) - allowed
    if bad:
        raise InputError(f"particle-particle overrides: unknown {', '.join(sorted(bad))}; expected "
                         f"{', '.join(sorted(allowed))}")
    if not ov:
        return mats
    pairs = dict(mats.table.pairs)
    pairs[key] = dataclasses.replace(pairs[key], **{k: float(v) for k, v in ov.items()})
    return SceneMaterials(MaterialTable(mats.table.solids, pairs), mats.steel, dict(mats.overrides))


def check_particle_pair(mats: SceneMaterials, where: str) -> None:
    """InputError unless the table has a particle-particle pair (the bed's contact)."""
    if (PARTICLE, PARTICLE) not in mats.table.pairs:
        raise InputError(f"{where}: the materials have no particle-particle contact; the bed of fixed pieces is the "
                         "particle's material and needs [contacts.particle-particle]")


__all__ = ["BED_KINDS", "Bed", "BedOptions", "PlateFrame", "bed_options", "bed_walls", "build_bed",
           "check_particle_pair", "first_contact", "half_piece", "near", "particle_particle_materials",
           "place_bed", "Rect", "touching"]
