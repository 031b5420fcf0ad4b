"""A user-built test from a scene file: walls with timed motions, insertion regions, stop criteria, observables.

``gingercal simulate custom --scene-file my.toml`` (docs/scene-file.md).  The tables are read by
:mod:`gingercal.scenes.custom_schema`; this module builds the engine's walls and pieces from them,
switches every wall motion on and off at the exact step of its ``start`` and ``stop`` time, stops at
``stop.time`` or earlier at rest, and measures the final state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gingercal.bench.formulas import G_ACCEL
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import ClumpTemplate, assemble
from gingercal.dem.walls import BoundedPlane, Cylinder, Motion, Plane, TriangleMesh, compile_walls, wall_triangles
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, SceneMaterials, check_positive, kinetic_energy, run_info,
    scene_engine, sphere_world,
)
from gingercal.scenes.custom_schema import OutputSpec, StopSpec, WallSpec, parse_tables
from gingercal.scenes.insertion import insert_clumps

NAME = "custom"
TITLE = "Custom scene (scene file: walls, insertion regions, motions, stop criteria)"

#: Every observable a custom scene can report; ``[output] report`` picks groups of them (unreported: absent).
OBSERVABLES = {
    "simulated_time": ("s", "simulated time at which the run stopped (group time)"),
    "time_to_rest": ("s", "simulated time at which the final quiet period began; NaN if the run reached "
                          "stop.time (group time)"),
    "kinetic_energy": ("J", "total kinetic energy (translational + rotational) of the pieces at the end"),
    "com_x_mean": ("m", "mean over the pieces of their centre-of-mass x at the end (group com)"),
    "com_y_mean": ("m", "mean of the centres of mass, y (group com)"),
    "com_z_mean": ("m", "mean of the centres of mass, z (group com)"),
    "com_x_sd": ("m", "SD over the pieces (ddof 0) of their centre-of-mass x at the end (group com)"),
    "com_y_sd": ("m", "SD of the centres of mass, y (group com)"),
    "com_z_sd": ("m", "SD of the centres of mass, z (group com)"),
    "count_in_box": ("1", "pieces whose centre of mass lies in [output.box] at the end (group box)"),
    "fraction_in_box": ("1", "count_in_box / count (group box)"),
    "pile_angle_deg": ("deg", "mean flank angle of the settled pile's outline over the viewing azimuths, "
                              "gingercal.scenes.profile (group pile_angle)"),
    "pile_angle_left_deg": ("deg", "the left flanks (group pile_angle)"),
    "pile_angle_right_deg": ("deg", "the right flanks (group pile_angle)"),
    "pile_height": ("m", "highest outline point above floor_z (group pile_angle)"),
    "pile_base_diameter": ("m", "mean footprint width over the views (group pile_angle)"),
    "count": ("1", "pieces inserted (always reported)"),
}

#: Observables of each ``[output] report`` group.
GROUPS = {
    "time": ("simulated_time", "time_to_rest"),
    "kinetic_energy": ("kinetic_energy",),
    "com": ("com_x_mean", "com_y_mean", "com_z_mean", "com_x_sd", "com_y_sd", "com_z_sd"),
    "box": ("count_in_box", "fraction_in_box"),
    "pile_angle": ("pile_angle_deg", "pile_angle_left_deg", "pile_angle_right_deg", "pile_height",
                   "pile_base_diameter"),
}

#: A custom scene has no bench counterpart: the "primary" observable is the simulated time.
PRIMARY = "simulated_time"
MEASURED = "simulated_time"

#: The scene inserts every piece of a population at once (not one piece per repeat).
ALL_PIECES = True


@dataclass(frozen=True)
class CustomOptions:
    """Options of a custom scene: the scene file's tables and a few run settings (SI units).

    ``walls``, ``insert``, ``stop`` and ``output`` take the scene file's tables (mappings, as in
    docs/scene-file.md) or ready specs; they are checked and stored as specs.

    Attributes
    ----------
    walls : tuple of WallSpec
    insert : tuple of InsertSpec
        At least one.
    stop : StopSpec
        Required (``stop.time``).
    output : OutputSpec
    sample_interval : float, s
        Simulated time between the rest checks and the progress reports (motions switch at their
        exact step regardless).
    steps_per_contact : int
        Time-step rule (see :func:`gingercal.scenes.base.scene_engine`; 20, the engine's own check).
    impact_speed : float, m/s
        Largest impact speed the time step must resolve; 0: sqrt(2 g H) with H from the top of the
        highest insertion region to the lowest wall point, plus the largest initial and wall speeds.
    """

    walls: tuple = ()
    insert: tuple = ()
    stop: Any = None
    output: Any = field(default_factory=OutputSpec)
    sample_interval: float = 0.005
    steps_per_contact: int = 20
    impact_speed: float = 0.0

    def __post_init__(self) -> None:
        if not self.walls and not self.insert and self.stop is None:
            raise InputError("a custom scene is described in a scene file: give --scene-file with [[walls]], "
                             "[[insert]] and [stop] (docs/scene-file.md)")
        t = parse_tables({"walls": list(self.walls or ()), "insert": list(self.insert or ()), "stop": self.stop,
                          "output": self.output}, "custom scene")
        for k in ("walls", "insert", "stop", "output"):
            object.__setattr__(self, k, getattr(t, k))
        check_positive("custom scene", sample_interval=self.sample_interval)
        if not isinstance(self.steps_per_contact, int) or self.steps_per_contact < 1:
            raise InputError(f"custom scene: steps_per_contact must be an integer >= 1, found {self.steps_per_contact!r}")
        if not (math.isfinite(self.impact_speed) and self.impact_speed >= 0):
            raise InputError(f"custom scene: impact_speed must be >= 0 m/s (0: automatic), found {self.impact_speed!r}")

    def geometry(self) -> dict[str, Any]:
        st: StopSpec = self.stop
        walls = []
        for w in self.walls:
            motion = ""
            if w.moves:
                motion = (f", moving v {list(w.velocity)} m/s, omega {list(w.angular_velocity)} rad/s from "
                          f"{w.start:g} s to {'the end' if w.stop is None else f'{w.stop:g} s'}")
            walls.append(f"{w.name}: {w.type} of {w.material}{motion}")
        return {"walls": walls,
                "insert": [f"{s.region['type']} region, " + (f"{s.count} pieces" if s.count else "") +
                           (f" up to {s.fill_height:g} m" if s.fill_height is not None else "") for s in self.insert],
                "stop": f"at {st.time:g} s" + ("" if st.rest_energy is None else
                        f", or earlier when every piece's {'kinetic' if st.rest_rotation else 'translational'} energy "
                        f"< {st.rest_energy:g} J for {st.rest_hold:g} s" + (" after every motion ended"
                                                                             if st.after_motion else "")),
                "report": list(self.output.report)}


# -- building the scene --------------------------------------------------------------------


def _material_id(mats: SceneMaterials, name: str, wall: str) -> int:
    names = [s.name for s in mats.table.solids]
    if name not in names[1:]:
        raise InputError(f"custom scene: wall {wall!r} has material {name!r}; the materials file's wall materials are "
                         f"{', '.join(names[1:]) or 'none'}")
    return names.index(name, 1)


def _wall_centre(w: WallSpec) -> np.ndarray:
    g = w.geometry
    if w.type == "plane":
        return np.array(g["point"])
    if w.type == "mesh":
        return np.zeros(3)  # replaced by the vertices' bounding-box centre once the mesh is read
    return np.array(g["centre"])


def build_walls(specs: tuple, mats: SceneMaterials) -> list:
    """The engine's walls of the specs, each standing still (motions are switched on by the run loop)."""
    out = []
    for w in specs:
        mat = _material_id(mats, w.material, w.name)
        g = w.geometry
        pivot = np.array(w.pivot) if w.pivot is not None else _wall_centre(w)
        if w.type == "plane":
            out.append(Plane(g["point"], g["normal"], mat, Motion(pivot=tuple(pivot))))
        elif w.type == "rectangle":
            out.append(BoundedPlane(g["centre"], g["normal"], g["axis1"], (0.5 * g["size"][0], 0.5 * g["size"][1]),
                                    mat, Motion(pivot=tuple(pivot))))
        elif w.type == "cylinder":
            out.append(Cylinder(g["centre"], g["axis"], g["radius"], g["length"], mat, Motion(pivot=tuple(pivot))))
        else:
            m = TriangleMesh.from_stl(g["path"], scale=g["scale"], material=mat)
            v = m.vertices + np.asarray(g["translate"])
            if w.pivot is None:
                pivot = 0.5 * (v.min(axis=0) + v.max(axis=0))
            out.append(TriangleMesh(v, m.faces, mat, Motion(pivot=tuple(pivot))))
    return out


def _scaled(t: ClumpTemplate, s: float) -> ClumpTemplate:
    return ClumpTemplate(t.centres * s, t.radii * s, t.mass * s ** 3, t.inertia * s ** 5)


def _auto_impact_speed(options: CustomOptions, walls: list) -> float:
    top = max(float(s.bounds()[1][2]) for s in options.insert)
    v0 = max(float(np.linalg.norm(s.velocity)) for s in options.insert)
    low, v_wall = top, 0.0
    if walls:
        tris = wall_triangles(compile_walls(walls))
        low = float(tris[..., 2].min()) if tris.size else top
        for w, spec in zip(walls, options.walls):
            reach = float(np.max(np.linalg.norm(np.array([e[1][0:3] for e in w.elements()]) - w.motion.pivot, axis=1)))
            v_wall = max(v_wall, float(np.linalg.norm(spec.velocity)) + float(np.linalg.norm(spec.angular_velocity))
                         * max(reach, 1.0))
    return math.sqrt(2.0 * G_ACCEL * max(top - low, 0.01)) + v0 + v_wall


def insert_pieces(options: CustomOptions, pieces: list[Piece], rng: np.random.Generator):
    """Fill every insertion region: (templates per clump, positions, quaternions, velocities, summaries)."""
    shapes = [(p.template.centres, p.template.radii) for p in pieces]
    templates, pos, quat, vel, summaries = [], [], [], [], []
    for k, s in enumerate(options.insert):
        if s.fractions is not None and len(s.fractions) != len(pieces):
            raise InputError(f"custom scene: insert[{k}].fractions has {len(s.fractions)} entries, but there are "
                             f"{len(pieces)} clumps (--clump: 1; --population: its clumps)")
        res = insert_clumps(s.region_object(), shapes, count=s.count, fill_height=s.fill_height,
                            fractions=s.fractions, scale_spread=s.scale_spread, gap=s.gap,
                            seed=int(rng.integers(2 ** 31)))
        if res.count == 0:
            raise InputError(f"custom scene: insert[{k}] placed no piece ({s.region_object().describe()})")
        x, r, _ = res.spheres()
        for w in options.walls:
            hit = int(np.count_nonzero(wall_overlap(x, r, w)))
            if hit:
                raise InputError(f"custom scene: {hit} sphere(s) inserted by insert[{k}] cut wall {w.name!r} (the "
                                 "insertion does not see walls): move the region clear of it")
        templates += [_scaled(pieces[t].template, sc) for t, sc in zip(res.template, res.scale)]
        pos.append(res.positions)
        quat.append(res.quaternions)
        vel.append(np.tile(np.asarray(s.velocity), (res.count, 1)))
        summaries.append(res.summary())
    return templates, np.concatenate(pos), np.concatenate(quat), np.concatenate(vel), summaries


def _unit(v: Any) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def wall_overlap(x: np.ndarray, r: np.ndarray, w: WallSpec) -> np.ndarray:
    """(m,) bool: spheres (centres (m, 3) m, radii (m,) m) that cut wall ``w`` in its starting pose.

    Exact distances to the plane, the rectangle (faces, edges and corners) and the cylinder's mantle,
    either side; meshes are not checked.
    """
    g = w.geometry
    if w.type == "plane":
        return np.abs((x - np.asarray(g["point"])) @ _unit(g["normal"])) < r
    if w.type == "rectangle":
        n = _unit(g["normal"])
        e1 = np.asarray(g["axis1"], dtype=np.float64)
        e1 = _unit(e1 - (e1 @ n) * n)
        e2 = np.cross(n, e1)
        rel = x - np.asarray(g["centre"])
        s1 = np.clip(rel @ e1, -0.5 * g["size"][0], 0.5 * g["size"][0])
        s2 = np.clip(rel @ e2, -0.5 * g["size"][1], 0.5 * g["size"][1])
        return np.linalg.norm(rel - s1[:, None] * e1 - s2[:, None] * e2, axis=1) < r
    if w.type == "cylinder":
        u = _unit(g["axis"])
        rel = x - np.asarray(g["centre"])
        s = rel @ u
        rho = np.linalg.norm(rel - s[:, None] * u, axis=1)
        return (np.abs(s) <= 0.5 * g["length"]) & (np.abs(rho - g["radius"]) < r)
    return np.zeros(r.shape[0], dtype=bool)


# -- running -------------------------------------------------------------------------------


def _events(specs: tuple, dt: float) -> list[tuple[int, int, bool]]:
    # (step, wall, on): a motion runs over the steps [round(start/dt), round(stop/dt)), so a wall moved at
    # v from start to stop is displaced by v dt (n_stop - n_start), within one step's motion of v (stop - start)
    ev = []
    for b, w in enumerate(specs):
        if not w.moves:
            continue
        n0 = int(round(w.start / dt))
        ev.append((n0, b, True))
        if w.stop is not None:
            ev.append((max(int(round(w.stop / dt)), n0), b, False))
    return sorted(ev, key=lambda e: (e[0], not e[2]))  # at one step on first, off last: a zero-length motion ends off


def run_repeat(pieces: list[Piece], mats: SceneMaterials, options: CustomOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None,
               out_dir: Path | None = None, checkpoint_dir: Path | None = None) -> RepeatResult:
    """Insert the pieces, run with the timed wall motions until ``stop``, and measure the final state.

    A repeat is the unit of resume: an interrupted one restarts from its beginning (``out_dir`` and
    ``checkpoint_dir`` are accepted for the runner's interface and not used).
    """
    walls = build_walls(options.walls, mats)
    templates, pos, quat, vel, summaries = insert_pieces(options, pieces, rng)
    state = assemble(templates, np.arange(len(templates)), pos, quat, velocities=vel, material=PARTICLE)
    speed = options.impact_speed or _auto_impact_speed(options, walls)
    wall_mats = sorted({w.material for w in walls}) or [mats.steel]
    dts = [scene_engine(engine, mats.table, pieces, m, speed, options.steps_per_contact) for m in wall_mats]
    settings = min(dts, key=lambda s: s.time_step)
    settings = dataclasses.replace(settings, parallel=bool(engine.parallel))  # serial unless asked (see repose)
    sim = Simulation(state, mats.table, walls, settings)
    drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
    chunk = drv.chunk
    st: StopSpec = options.stop
    n_end = max(1, int(round(st.time / sim.dt)))
    events = _events(options.walls, sim.dt)
    motion_end = max((e[0] for e in events if not e[2]), default=0)
    flags: list[str] = []

    def apply(step: int) -> None:
        for n, b, on in events:
            if n == step:
                w = options.walls[b]
                z = (0.0, 0.0, 0.0)
                sim.set_wall_motion(b, velocity=w.velocity if on else z, angular_velocity=w.angular_velocity if on else z)

    apply(0)
    since: float | None = None
    t_rest = math.nan
    drv.phase = "running"
    while sim.step < n_end:
        nxt = min([e[0] for e in events if e[0] > sim.step] + [n_end])
        drv.chunk = min(chunk, nxt - sim.step)
        drv.advance()
        apply(sim.step)
        if st.rest_energy is None or (st.after_motion and sim.step < motion_end):
            continue
        a = sim.a
        quiet = bool(np.all(0.5 * a["cmass"] * np.sum(a["cvel"] ** 2, axis=1) < st.rest_energy))
        if quiet and st.rest_rotation:
            quiet = bool(np.all(0.5 * np.sum(a["cL"] ** 2 / a["cinertia"], axis=1) < st.rest_energy))
        if not quiet:
            since = None
            continue
        since = sim.time if since is None else since
        if sim.time - since >= st.rest_hold - 0.5 * sim.dt:
            t_rest = since
            break
    if st.rest_energy is not None and math.isnan(t_rest):
        flags.append(f"not at rest at stop.time {st.time:g} s")
    moving = [options.walls[b].name for n, b, on in events if not on and n > sim.step]
    if moving:
        flags.append(f"stopped at rest before the motion of {', '.join(sorted(set(moving)))} ended")
    obs = measure(sim, options.output, t_rest, flags)
    info = run_info(sim, drv) | {"time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt, "impact_speed": speed,
                                 "insertion": summaries, "n_spheres": int(sim.a["sr"].shape[0]),
                                 "walls": wall_poses(sim, options.walls)}
    name = pieces[0].name if len(pieces) == 1 else f"population of {len(pieces)}"
    return RepeatResult(repeat, name, obs, tuple(flags), (), info)


def wall_poses(sim: Simulation, specs: tuple) -> list[dict[str, Any]]:
    """Each wall's displacement (m, of its pivot) and rotation (deg) since the start."""
    a = sim.a
    out = []
    for b, w in enumerate(specs):
        R = a["body_rot"][b]
        ang = math.degrees(math.acos(min(1.0, max(-1.0, 0.5 * (float(np.trace(R)) - 1.0)))))
        out.append({"name": w.name, "type": w.type,
                    "displacement": (a["body_pivot"][b] - a["body_pivot0"][b]).tolist(), "rotation_deg": ang})
    return out


def measure(sim: Simulation, out: OutputSpec, t_rest: float, flags: list[str]) -> dict[str, float]:
    """The reported observables of the final state (:data:`OBSERVABLES`, groups of ``out.report``)."""
    a = sim.a
    com = a["cpos"]
    n = com.shape[0]
    obs: dict[str, float] = {"count": float(n)}
    if "time" in out.report:
        obs.update(simulated_time=sim.time, time_to_rest=t_rest)
    if "kinetic_energy" in out.report:
        obs["kinetic_energy"] = kinetic_energy(sim)
    if "com" in out.report:
        for i, ax in enumerate("xyz"):
            obs[f"com_{ax}_mean"] = float(com[:, i].mean())
            obs[f"com_{ax}_sd"] = float(com[:, i].std())
    if "box" in out.report:
        k = int(np.count_nonzero(_in_box(com, out.box)))
        obs.update(count_in_box=float(k), fraction_in_box=k / n)
    if "pile_angle" in out.report:
        from gingercal.scenes.profile import repose_from_positions

        p = out.pile_angle
        for k in GROUPS["pile_angle"]:
            obs[k] = math.nan
        x, r = sphere_world(sim)
        if p["box"] is not None:
            keep = _in_box(com, p["box"])[a["sclump"]]
            x, r = x[keep], r[keep]
        try:
            if r.size == 0:
                raise InputError("no piece in output.pile_angle.box")
            res = repose_from_positions(x, r, p["floor_z"],
                                        azimuths_deg=tuple(180.0 * k / p["azimuths"] for k in range(p["azimuths"])),
                                        band=(p["band_low"], p["band_high"]))
            obs.update(pile_angle_deg=res.mean_deg, pile_angle_left_deg=res.left_mean_deg,
                       pile_angle_right_deg=res.right_mean_deg, pile_height=res.height,
                       pile_base_diameter=res.base_width)
        except InputError as exc:
            flags.append(f"pile angle: no flank to fit ({exc})")
    return obs


def _in_box(x: np.ndarray, box: dict) -> np.ndarray:
    return np.all((x >= np.asarray(box["lo"])) & (x <= np.asarray(box["hi"])), axis=1)
