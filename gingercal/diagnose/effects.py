"""The effect library: named model extensions that a calibrated DEM model of seed ginger leaves out.

Each effect has one parameter with bounds, a value at which it is off (the baseline model), a
physical story, and an ``apply`` that switches it on in a run's :class:`RunContext` (the pieces, the
material table, the engine settings and the scene options of one simulation).  Effects that need an
engine capability this engine lacks say so (:class:`EffectUnavailable`) instead of running wrong.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from gingercal.dem.contact_params import MaterialTable, PairSpec
from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.errors import InputError
from gingercal.scenes.base import PARTICLE, Piece, SceneMaterials


class EffectUnavailable(InputError):
    """The effect cannot be switched on with these inputs or this engine (the message says why)."""


@dataclass
class RunContext:
    """Everything one simulation of one observation is made of; effects modify it in place.

    Attributes
    ----------
    scene : str
    options : dict
        Scene options.
    pieces : list of Piece
        Repeat i uses piece i mod len(pieces) (all of them at once in a pile scene).
    mats : SceneMaterials
    engine : EngineSettings
    repeats, seed : int
    mesh : Path or None
        The scan of the template piece (resolution effect).
    mesh_units : str
    cache : Path
        Folder for derived inputs (re-filled clumps).
    reference_speed : float, m/s
    """

    scene: str
    options: dict
    pieces: list
    mats: SceneMaterials
    engine: EngineSettings
    repeats: int
    seed: int
    mesh: Path | None
    mesh_units: str
    cache: Path
    reference_speed: float
    particle_density: float


@dataclass(frozen=True)
class Effect:
    """One model extension.

    Attributes
    ----------
    name, title : str
    parameter, unit : str
        Its parameter and the parameter's unit.
    lower, upper : float
        Bounds of the parameter.
    off : float or None
        The value at which the extended model is the baseline (None: the baseline is a different model,
        e.g. another rolling law, and no value of the parameter reproduces it).
    transform : {"linear", "log"}
        The scale on which the response surface in the parameter is fitted.
    integer : bool
        The parameter is a count (rounded before use).
    story : str
        The physics: why this could make simulation and bench disagree, and where it shows.
    apply : callable(RunContext, float)
    scenes : tuple of str or None
        The scenes the effect acts on (None: all).
    """

    name: str
    title: str
    parameter: str
    unit: str
    lower: float
    upper: float
    off: float | None
    transform: str
    integer: bool
    story: str
    apply: Callable[[RunContext, float], None]
    scenes: tuple | None = None

    def levels(self, k: int) -> np.ndarray:
        """``k`` parameter values spread over the bounds on the fitting scale (the off value, if any, among them)."""
        lo, hi = self.to_fit(self.lower), self.to_fit(self.upper)
        u = np.linspace(lo, hi, k)
        if self.off is not None:
            u[int(np.argmin(np.abs(u - self.to_fit(self.off))))] = self.to_fit(self.off)
        v = self.from_fit(u)
        if self.integer:
            v = np.unique(np.round(v))
        return v

    def to_fit(self, v):
        v = np.asarray(v, dtype=np.float64)
        return np.log(v) if self.transform == "log" else v

    def from_fit(self, u):
        u = np.asarray(u, dtype=np.float64)
        return np.exp(u) if self.transform == "log" else u

    def describe(self) -> dict:
        return {"name": self.name, "title": self.title, "parameter": self.parameter, "unit": self.unit,
                "bounds": [self.lower, self.upper], "off": self.off, "fit_scale": self.transform, "story": self.story}


def _engine_field(ctx: RunContext, field: str, value, effect: str) -> None:
    names = {f.name for f in dataclasses.fields(EngineSettings)}
    if field not in names:
        raise EffectUnavailable(f"effect {effect}: this engine has no setting {field!r} (the engine extension is not "
                                "built yet)")
    ctx.engine = dataclasses.replace(ctx.engine, **{field: value})


def stretched_piece(p: Piece, a) -> Piece:
    """``p`` stretched by the factors ``a`` (3,) along its body axes, the same solid density.

    An affine stretch of a solid keeps its principal frame: mass scales by a₀a₁a₂ and each second
    moment S_k = ∫x_k² dm by a_k² a₀a₁a₂ (I_x = S_y + S_z ...).  The sphere centres stretch with the
    body, the radii by the mean factor (a₀a₁a₂)^⅓.  When the stretch reorders the dimensions, the
    axes are permuted back (x longest, z shortest; a proper rotation), as the scenes expect.
    """
    t = p.template
    a = np.asarray(a, dtype=np.float64)
    vol = float(np.prod(a))
    second = 0.5 * float(np.sum(t.inertia)) - t.inertia          # S_k of the template
    second = second * a ** 2 * vol
    inertia = float(np.sum(second)) - second
    dims = p.dimensions * a
    order = np.argsort(-dims, kind="stable")
    sign = np.ones(3)
    if round(np.linalg.det(np.eye(3)[order])) < 0:
        sign[2] = -1.0                                            # keep the frame right-handed
    centres = t.centres * a
    return Piece(ClumpTemplate(centres[:, order] * sign, t.radii * vol ** (1.0 / 3.0), t.mass * vol, inertia[order]),
                 f"{p.name}*[{a[0]:.3f},{a[1]:.3f},{a[2]:.3f}]", dims[order])


def _population(ctx: RunContext, sigma: float) -> None:
    if sigma <= 0:
        return
    if ctx.scene == "repose":
        ctx.options = dict(ctx.options, scale_spread=float(min(sigma, 0.49)))
        return
    # the factors of repeat i are fixed by (seed, i): every model point sees the same pieces (common random numbers)
    z = np.random.default_rng([int(ctx.seed), 7919]).standard_normal((ctx.repeats, 3))
    base = ctx.pieces
    ctx.pieces = [stretched_piece(base[i % len(base)], np.exp(sigma * z[i] - 0.5 * sigma ** 2))
                  for i in range(ctx.repeats)]


def refilled_piece(mesh: Path, units: str, n: int, density: float, cache: Path) -> Piece:
    """The scan re-filled with ``n`` spheres (adaptive fill, seed 0), cached by mesh hash and count."""
    from gingercal.io.clump import read_clump, write_clump
    from gingercal.scenes.base import piece_from_clump

    h = hashlib.sha256(Path(mesh).read_bytes()).hexdigest()[:12]
    path = Path(cache) / "clumps" / f"{h}_{units}_{n}_{density:.6g}.clump.json"
    if path.exists():
        return piece_from_clump(read_clump(path))
    from gingercal.shape.fill import FillOptions, fill_mesh

    clump = fill_mesh(mesh, density, FillOptions(max_spheres=int(n)), units=units).clump
    write_clump(path, clump)
    return piece_from_clump(clump)


def _resolution(ctx: RunContext, n: float) -> None:
    if ctx.mesh is None:
        raise EffectUnavailable("effect resolution: the study names no scan mesh (add mesh = \"piece.stl\") to re-fill")
    ctx.pieces = [refilled_piece(ctx.mesh, ctx.mesh_units, int(round(n)), ctx.particle_density, ctx.cache)]


def _speed_restitution(ctx: RunContext, alpha: float) -> None:
    if alpha == 0:
        return
    _engine_field(ctx, "restitution_speed_exponent", float(alpha), "speed_restitution")
    _engine_field(ctx, "restitution_reference_speed", float(ctx.reference_speed), "speed_restitution")


def _rolling_model(ctx: RunContext, eta: float) -> None:
    ctx.engine = dataclasses.replace(ctx.engine, rolling_model="epsd", epsd_damping=float(eta))


def _anisotropy(ctx: RunContext, kappa: float) -> None:
    if kappa == 1.0:
        return
    _engine_field(ctx, "friction_anisotropy", float(kappa), "anisotropic_friction")


def _cohesion(ctx: RunContext, k: float) -> None:
    if k == 0:
        return
    if "cohesion" not in {f.name for f in dataclasses.fields(PairSpec)}:
        raise EffectUnavailable("effect cohesion: this engine's contact pairs have no cohesion (the engine extension "
                                "is not built yet)")
    t = ctx.mats.table
    pairs = {key: (dataclasses.replace(p, cohesion=float(k)) if PARTICLE in key else p) for key, p in t.pairs.items()}
    ctx.mats = dataclasses.replace(ctx.mats, table=MaterialTable(t.solids, pairs))


def _lift_speed(ctx: RunContext, v: float) -> None:
    if ctx.scene == "repose":
        ctx.options = dict(ctx.options, lift_speed=float(v))


def _wall_friction(ctx: RunContext, f: float) -> None:
    """The repose cylinder's wall as a solid of its own (the plates' steel), its sliding friction with the
    particle ``f`` times the particle-steel one; the floor keeps the calibrated contact."""
    if ctx.scene != "repose" or f == 1.0:
        return
    t, steel = ctx.mats.table, ctx.mats.steel
    wall = dataclasses.replace(t.solids[steel], name=f"{t.solids[steel].name} (cylinder wall)")
    new = len(t.solids)
    base = ctx.mats.pair(PARTICLE, steel)
    pairs = dict(t.pairs)
    pairs[(min(PARTICLE, new), max(PARTICLE, new))] = dataclasses.replace(
        base, sliding_friction=base.sliding_friction * float(f))
    ctx.mats = dataclasses.replace(ctx.mats, table=MaterialTable((*t.solids, wall), pairs), cylinder=new)


LIBRARY: dict[str, Effect] = {e.name: e for e in [
    Effect("population", "Shape and size population instead of one template", "dimension_sd", "1 (log-normal SD "
           "of each principal dimension)", 0.0, 0.30, 0.0, "linear", False,
           "Real pieces differ in length, width and thickness (the lab's 200 pieces: SD 15-18 % of each mean); one "
           "template has neither their spread of sizes nor of aspect ratios, so the simulated spread of every test is "
           "too narrow and the shape-dependent means (how far a piece rolls, where it sticks on a tilt, how it "
           "rebounds) are those of one shape, not of the mix.", _population),
    Effect("resolution", "Clump resolution / surface bumpiness", "spheres", "spheres per clump", 6.0, 80.0, None,
           "log", True,
           "A coarse clump is bumpy: the dimples between spheres act as extra rolling and sliding resistance, so a "
           "coarse model rolls too short and tilts too steep; a finer fill of the scan removes it.", _resolution),
    Effect("speed_restitution", "Impact-speed-dependent restitution", "alpha", "1 (e ~ v^-alpha)", 0.0, 0.35, 0.0,
           "linear", False,
           "Plant tissue dissipates more at harder impacts (viscoplastic damage): e falls with impact speed, while "
           "the constant-e model gives the same e from every height; drops from several heights tell.",
           _speed_restitution),
    Effect("rolling_model", "Rolling resistance: spring-dashpot instead of constant torque", "epsd_damping",
           "fraction of critical", 0.05, 1.0, None, "log", False,
           "The constant-torque model resists rolling at any speed and makes rest piles jitter; the elastic-plastic "
           "spring-dashpot (Ai et al. 2011) lets a piece rock back and damps it, changing roll distances and piles.",
           _rolling_model),
    Effect("anisotropic_friction", "Anisotropic friction along and across the piece", "kappa",
           "mu_across / mu_along", 0.5, 2.0, 1.0, "log", False,
           "The skin of a rhizome has ridges and scale leaves across its long axis: it slides more easily along "
           "than across, so a tilt with the long axis downhill and one across it disagree.", _anisotropy),
    Effect("cohesion", "Moisture adhesion (linear cohesion)", "cohesion", "Pa (cohesion energy density)", 0.0,
           4.0e4, 0.0, "linear", False,
           "Freshly cut, moist ginger sticks a little to steel and to itself: contacts carry an attractive force "
           "proportional to their area, raising sliding angles and piles and killing slow rebounds.", _cohesion),
    Effect("lift_speed", "Cylinder lift speed", "lift_speed", "m/s", 0.05, 1.0, 1.0, "log", False,
           "The model lifts the cylinder at 1 m/s, as the lab simulated it; a slower bench lift lets a tall fill "
           "slump as a heap, a fast one releases the column at once and it spreads dynamically, most in a narrow "
           "cylinder (acts on repose scenes only).", _lift_speed, ("repose",)),
    Effect("wall_friction", "Cylinder wall friction", "wall_friction_factor", "mu_wall / mu_particle-steel", 0.1,
           3.0, 1.0, "log", False,
           "The model's cylinder has the plates' calibrated steel contact; a rough, rusty or sticky wall drags the "
           "fill's rim up during the lift and a polished one lets it slip, shaping the pile's foot and flanks "
           "(acts on repose scenes only).", _wall_friction, ("repose",)),
]}


def get_effect(name: str) -> Effect:
    try:
        return LIBRARY[name]
    except KeyError:
        raise InputError(f"unknown effect {name!r}; the library has {', '.join(LIBRARY)}") from None


__all__ = ["LIBRARY", "Effect", "EffectUnavailable", "RunContext", "get_effect", "refilled_piece",
           "stretched_piece"]
