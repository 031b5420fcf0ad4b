"""What every bench scene shares: pieces, materials, strict options, seeds, orientations, time step, rest, stepping."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gingercal.dem.contact_params import MaterialTable, PairSpec
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation, hertz_contact_time
from gingercal.dem.state import ClumpTemplate, quat_to_matrix_np
from gingercal.errors import FileFormatError, InputError
from gingercal.io.clump import Clump, Population
from gingercal.io.materials import Materials

#: Particle material id in every scene's material table (the engine's convention: the particle first).
PARTICLE = 0

#: The Hertz contact at the scene's largest impact speed spans at least this many steps (the engine's
#: default time step, 20 % of Rayleigh, gives only 7-10 for a soft single sphere of 20 mm; with 50 the
#: drop test's rebound is 0.7 % low, with 100 within 0.2 % of the converged value).
STEPS_PER_CONTACT = 100

#: Rolling-resistance conventions, as the outputs state them (docs/contact-law.md).
ROLLING_CONVENTIONS = {
    "cdt": "commercial constant directional torque: tau_i = -mu_r F_n R_i w_i/|w_i|, each body's own angular "
           "velocity, R_i = contact point to centre of mass",
    "cdt_liggghts": "LIGGGHTS cdt: relative angular velocity, R_r = R_i R_j / (R_i + R_j) (R_i at a wall), no twisting "
                    "torque",
    "epsd": "Ai et al. (2011) elastic-plastic spring-dashpot, torque capped at mu_r R_r F_n",
}

Progress = Callable[[dict], None]


# -- pieces and materials ------------------------------------------------------------------


@dataclass(frozen=True)
class Piece:
    """One clump shape in the engine's form.

    Attributes
    ----------
    template : ClumpTemplate
        Body frame = the clump file's principal frame (x the longest extent, z the shortest).
    name : str
    dimensions : (3,) float64, m
        Length, width, thickness along body x, y, z.
    """

    template: ClumpTemplate
    name: str
    dimensions: np.ndarray

    @property
    def n_spheres(self) -> int:
        return int(self.template.radii.shape[0])


def piece_from_clump(c: Clump) -> Piece:
    """The :class:`Piece` of a clump file (mass and inertia from the mesh, as the file gives them)."""
    return Piece(ClumpTemplate(c.centres, c.radii, float(c.mass), c.inertia_principal), c.name,
                 np.asarray(c.dimensions, dtype=np.float64))


def pieces_from(obj: Any) -> list[Piece]:
    """Pieces from a Clump, a Population, a ClumpTemplate, a Piece or a list of those."""
    if isinstance(obj, Piece):
        return [obj]
    if isinstance(obj, Clump):
        return [piece_from_clump(obj)]
    if isinstance(obj, Population):
        return [piece_from_clump(c) for c in obj.clumps]
    if isinstance(obj, ClumpTemplate):
        ext = (obj.centres[:, :, None] + np.array([-1.0, 1.0])[None, None, :] * obj.radii[:, None, None])
        dims = ext.max(axis=(0, 2)) - ext.min(axis=(0, 2))
        return [Piece(obj, "template", dims)]
    if isinstance(obj, (list, tuple)) and obj:
        out: list[Piece] = []
        for o in obj:
            out += pieces_from(o)
        return out
    raise InputError(f"scene pieces: expected a Clump, Population, ClumpTemplate or Piece, found {type(obj).__name__}")


@dataclass(frozen=True)
class SceneMaterials:
    """The material table of a scene and the ids of its solids.

    Attributes
    ----------
    table : MaterialTable
        Material 0 is the particle.
    steel : int
        Material id of the steel plates.
    overrides : dict
        Contact properties of the particle-steel pair replaced for this run (e.g. the bench value).
    cylinder : int or None
        Material id of the repose cylinder's wall (None: the steel of the plates); the diagnosis's
        ``wall_friction`` effect gives the wall a contact of its own.
    """

    table: MaterialTable
    steel: int
    overrides: dict = field(default_factory=dict)
    cylinder: int | None = None

    def pair(self, a: int, b: int) -> PairSpec:
        return self.table.pairs[(min(a, b), max(a, b))]

    def describe(self) -> dict[str, Any]:
        """JSON-able description: solids and the pairs the scene uses."""
        return {
            "solids": [dataclasses.asdict(s) | {"id": i} for i, s in enumerate(self.table.solids)],
            "pairs": [{"a": self.table.solids[a].name, "b": self.table.solids[b].name, **_pair_dict(p)}
                      for (a, b), p in sorted(self.table.pairs.items())],
            "steel_id": self.steel,
            "overrides_particle_steel": dict(self.overrides),
        }


def _pair_dict(p: PairSpec) -> dict[str, Any]:
    """A pair's properties; ``cohesion`` only when set, so run keys of cohesionless runs stay as they were."""
    d = dataclasses.asdict(p)
    if not d.get("cohesion"):
        d.pop("cohesion", None)
    return d


def scene_materials(materials: Materials | MaterialTable, overrides: Mapping[str, float] | None = None,
                    wall: str = "steel") -> SceneMaterials:
    """The table a scene runs with, the particle-steel contact optionally overridden.

    Parameters
    ----------
    materials : Materials or MaterialTable
        A materials file's content (its particle is material 0, its walls follow in file order) or a
        ready table (material 0 the particle, a solid named ``wall``).
    overrides : mapping, optional
        ``restitution`` / ``sliding_friction`` / ``rolling_friction`` of the particle-``wall`` pair.
    wall : str
        The key (materials file) or name (table) of the plates' material.
    """
    if isinstance(materials, Materials):
        if wall not in materials.walls:
            raise InputError(f"materials: no wall material {wall!r}; the file has {', '.join(materials.walls) or 'none'}")
        table = MaterialTable.from_materials(materials)
        steel = 1 + list(materials.walls).index(wall)
    elif isinstance(materials, MaterialTable):
        table = materials
        steel = table.id_of(wall)
    else:
        raise InputError(f"scene materials: expected Materials or MaterialTable, found {type(materials).__name__}")
    key = (min(PARTICLE, steel), max(PARTICLE, steel))
    if key not in table.pairs:
        raise InputError(f"materials: no contact parameters for the particle and {wall}")
    ov = dict(overrides or {})
    allowed = {"restitution", "sliding_friction", "rolling_friction"}
    bad = set(ov) - allowed
    if bad:
        raise InputError(f"contact overrides: unknown {', '.join(sorted(bad))}; expected {', '.join(sorted(allowed))}")
    if ov:
        pairs = dict(table.pairs)
        pairs[key] = dataclasses.replace(pairs[key], **{k: float(v) for k, v in ov.items()})
        table = MaterialTable(table.solids, pairs)
    return SceneMaterials(table, steel, ov)


# -- strict options ------------------------------------------------------------------------


def options_from_mapping(cls: type, doc: Mapping[str, Any] | None, where: str) -> Any:
    """Build the frozen options dataclass ``cls`` from a mapping; an unknown key is an error naming ``where``."""
    doc = dict(doc or {})
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(doc) - set(fields))
    if unknown:
        raise FileFormatError(f"{where}: unknown option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}")
    for k, v in doc.items():
        default = fields[k].default
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise FileFormatError(f"{where}: {k} must be true or false, found {v!r}")
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FileFormatError(f"{where}: {k} must be a finite number, found {v!r}")
            doc[k] = type(default)(v) if isinstance(default, float) else v
        elif isinstance(default, str) and not isinstance(v, str):
            raise FileFormatError(f"{where}: {k} must be a string, found {v!r}")
    try:
        return cls(**doc)
    except InputError as exc:
        raise FileFormatError(f"{where}: {exc}") from None


def check_positive(where: str, **values: float) -> None:
    """InputError naming the first value that is not finite and > 0."""
    for k, v in values.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{where}: {k} must be a finite number > 0, found {v!r}")


def check_choice(where: str, name: str, value: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise InputError(f"{where}: {name} is {value!r}, expected one of {', '.join(choices)}")


# -- seeds and orientations ----------------------------------------------------------------


def repeat_rng(seed: int, repeat: int) -> np.random.Generator:
    """The generator of one repeat: independent of the other repeats and of how many there are.

    Trial runs with different inputs but the same (seed, repeat) draw the same orientation (common
    random numbers, what the inverse calibration needs).
    """
    return np.random.default_rng([int(seed), int(repeat)])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (4,) unit quaternion (w, x, y, z), w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` rad about unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def random_orientation(rng: np.random.Generator) -> np.ndarray:
    """(4,) quaternion uniform on SO(3) (a normalised 4-D normal vector): the drop's free orientation."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def lying_orientation(rng: np.random.Generator, long_axis: np.ndarray, up: np.ndarray, tilt_sd_deg: float) -> np.ndarray:
    """(4,) quaternion: body x (the long axis) along ``long_axis``, a uniform rotation about it, small tilts.

    The bench prescribes the long axis along the plate and leaves the roll about it free; a person
    placing a piece by hand is a few degrees off, so the long axis is then tilted by a random
    rotation with normal components of SD ``tilt_sd_deg`` about the two axes perpendicular to it.
    """
    d = np.asarray(long_axis, dtype=np.float64)
    u = np.asarray(up, dtype=np.float64)
    d = d - (d @ u) * u
    d /= np.linalg.norm(d)
    u = u / np.linalg.norm(u)
    align = np.column_stack([d, np.cross(u, d), u])          # body x -> d, body z -> up
    roll = axis_angle_matrix(np.array([1.0, 0, 0]), rng.uniform(0.0, 2.0 * math.pi))
    t = np.radians(tilt_sd_deg) * rng.normal(size=2)
    perp = t[0] * np.cross(u, d) + t[1] * u
    ang = float(np.linalg.norm(perp))
    tilt = axis_angle_matrix(perp, ang) if ang > 0 else np.eye(3)
    return matrix_to_quat(tilt @ align @ roll)


def world_offsets(template: ClumpTemplate, quat: np.ndarray) -> np.ndarray:
    """(k, 3) float64 sphere centres relative to the centre of mass in the world, m."""
    return template.centres @ quat_to_matrix_np(quat)[0].T


def place_touching(template: ClumpTemplate, quat: np.ndarray, contact_point: np.ndarray, normal: np.ndarray,
                   gap: float = 0.0) -> np.ndarray:
    """(3,) centre of mass such that the clump's point nearest a plane touches it at ``contact_point``.

    The plane has unit ``normal`` (particle side); the clump is lifted by ``gap`` m along it.
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    off = world_offsets(template, quat)
    low = off @ n - template.radii
    k = int(np.argmin(low))
    foot = off[k] - template.radii[k] * n
    return np.asarray(contact_point, dtype=np.float64) - foot + gap * n


def sphere_world(sim: Simulation) -> tuple[np.ndarray, np.ndarray]:
    """Current sphere centres (m, 3) m and radii (m,) m (the engine places the spheres after every drift)."""
    return sim.sphere_positions(), sim.a["sr"]


# -- time step ------------------------------------------------------------------------------


def scene_engine(engine: EngineSettings, table: MaterialTable, pieces: Sequence[Piece], wall: int,
                 impact_speed: float, steps_per_contact: int = STEPS_PER_CONTACT) -> EngineSettings:
    """Engine settings for a scene: the time step chosen for the scene's impacts unless the user fixed one.

    dt = min(time_step_fraction × Rayleigh step of the smallest sphere, t_c / ``steps_per_contact``),
    t_c the elastic Hertz contact time of the largest sphere carrying the whole clump's mass against
    ``wall`` at ``impact_speed`` (the shortest contact the scene can make).  The engine's own checks
    then run against ``max_impact_speed = impact_speed``.
    """
    check_positive("scene time step", impact_speed=impact_speed)
    speed = max(float(impact_speed), 0.05)
    if engine.time_step is not None:
        return dataclasses.replace(engine, max_impact_speed=speed)
    tab = table.arrays()
    dts = []
    for p in pieces:
        r_min = float(p.template.radii.min())
        r_max = float(p.template.radii.max())
        dtR = table.rayleigh_time_step(PARTICLE, r_min)
        tc = hertz_contact_time(p.template.mass, r_max, float(tab["E_star"][PARTICLE, wall]), speed)
        dts.append(min(engine.time_step_fraction * dtR, tc / steps_per_contact))
    par = engine.parallel if engine.parallel is not None else False  # one clump: the serial kernels are faster
    return dataclasses.replace(engine, time_step=min(dts), max_impact_speed=speed, parallel=par)


# -- rest and stepping ---------------------------------------------------------------------


@dataclass
class RestDetector:
    """At rest when the translational and the rotational kinetic energy of every clump stay below
    ``energy`` J for ``hold`` s of simulated time."""

    energy: float
    hold: float
    since: float | None = None

    def update(self, sim: Simulation) -> bool:
        a = sim.a
        et = 0.5 * a["cmass"] * np.sum(a["cvel"] ** 2, axis=1)
        er = 0.5 * np.sum(a["cL"] ** 2 / a["cinertia"], axis=1)
        quiet = bool(np.all(et < self.energy) and np.all(er < self.energy))
        if not quiet:
            self.since = None
            return False
        if self.since is None:
            self.since = sim.time
        return sim.time - self.since >= self.hold


def kinetic_energy(sim: Simulation) -> float:
    """Total kinetic energy (translational + rotational), J."""
    a = sim.a
    return float(0.5 * np.sum(a["cmass"] * np.sum(a["cvel"] ** 2, axis=1)) + 0.5 * np.sum(a["cL"] ** 2 / a["cinertia"]))


class Driver:
    """Advances a simulation in chunks, reporting progress (rate-limited) and writing snapshots when asked.

    Parameters
    ----------
    sim : Simulation
    sample_interval : float, s
        Simulated time between observations (the chunk), rounded to whole steps.
    progress : callable(dict) or None
        Receives ``{"repeat", "phase", "time", "steps", "steps_per_s", "kinetic_energy"}``.
    snapshot : callable(sim) or None
        Called every ``snapshot_every`` s of simulated time (ParaView output).
    """

    def __init__(self, sim: Simulation, sample_interval: float, repeat: int = 0, progress: Progress | None = None,
                 snapshot: Callable[[Simulation], None] | None = None, snapshot_every: float | None = None) -> None:
        self.sim = sim
        self.chunk = max(1, int(round(sample_interval / sim.dt)))
        self.repeat = repeat
        self.progress = progress
        self.snapshot = snapshot
        self.snapshot_every = snapshot_every
        self.phase = ""
        self._t0 = time.perf_counter()
        self._last_report = -1.0
        self._next_snap = sim.time
        self._steps0 = sim.step
        if snapshot is not None:
            self._maybe_snapshot(force=True)

    def advance(self) -> None:
        """Run one chunk, then report and snapshot if due."""
        self.sim.run(self.chunk)
        now = time.perf_counter()
        if self.progress is not None and now - self._last_report > 0.25:
            self._last_report = now
            wall = max(now - self._t0, 1e-9)
            self.progress({"repeat": self.repeat, "phase": self.phase, "time": self.sim.time,
                           "steps": self.sim.step, "steps_per_s": (self.sim.step - self._steps0) / wall,
                           "kinetic_energy": kinetic_energy(self.sim)})
        self._maybe_snapshot()

    def _maybe_snapshot(self, force: bool = False) -> None:
        if self.snapshot is None or self.snapshot_every is None:
            return
        if force or self.sim.time >= self._next_snap - 0.5 * self.sim.dt:
            self.snapshot(self.sim)
            self._next_snap = self.sim.time + self.snapshot_every

    @property
    def wall_seconds(self) -> float:
        return time.perf_counter() - self._t0


def run_info(sim: Simulation, driver: Driver) -> dict[str, Any]:
    """The bookkeeping every repeat reports: simulated time, steps, wall time, engine warnings."""
    return {"simulated_time": sim.time, "steps": sim.step, "wall_seconds": driver.wall_seconds,
            "engine_warnings": list(sim.warnings)}


@dataclass(frozen=True)
class RepeatResult:
    """What one repeat of a scene measured.

    Attributes
    ----------
    repeat : int
    piece : str
        Name of the clump used.
    observables : dict of str to float
        The scene's observables (units in the scene's ``OBSERVABLES``); NaN when not measurable
        (e.g. the piece never slid), with the reason in ``flags``.
    flags : tuple of str
    orientation : (4,) list of float
        Initial quaternion (w, x, y, z).
    info : dict
        ``simulated_time`` s, ``steps``, ``wall_seconds``, ``engine_warnings``, scene extras.
    """

    repeat: int
    piece: str
    observables: dict
    flags: tuple = ()
    orientation: tuple = ()
    info: dict = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"repeat": self.repeat, "piece": self.piece, "observables": dict(self.observables),
                "flags": list(self.flags), "orientation": list(self.orientation), "info": dict(self.info)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "RepeatResult":
        obs = {k: (math.nan if v is None else float(v)) for k, v in d["observables"].items()}
        return cls(int(d["repeat"]), str(d["piece"]), obs, tuple(d.get("flags", ())), tuple(d.get("orientation", ())),
                   dict(d.get("info", {})))
