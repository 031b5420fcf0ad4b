"""The run loop: set-up (time step, arrays), stepping through the compiled kernels, energy, checkpoints."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numba
import numpy as np

from gingercal.dem.contact_params import MaterialTable, PairSpec, SolidSpec
from gingercal.dem.kernels.energy import elastic_energy
from gingercal.dem.kernels.forces import PAIR_CHUNK, WALL_BLOCKS, WALL_COLUMNS
from gingercal.dem.kernels.integrate import NEAR_KEYS
from gingercal.dem.kernels.stepper import (GROW, NAN, NEAR_FRACTION, NEAR_STEPS, OK, RUNAWAY, run_steps,
                                           run_steps_serial)
from gingercal.dem.kernels.wall_geometry import SPHERE, TRIANGLE
from gingercal.dem.settings import (
    BROAD_MIN_SPHERES_PER_CLUMP,
    CELLS_PER_SPHERE,
    MIN_STEPS_PER_CONTACT,
    PARALLEL_MIN_SPHERES,
    SORT_INTERVAL,
    SORT_MIN_SPHERES,
    TIME_STEP_REFUSE_FRACTION,
    TIME_STEP_WARN_FRACTION,
    EngineSettings,
    settings_from_mapping,
)
from gingercal.dem.state import State, quat_to_matrix_np, regroup_spheres, spatial_order
from gingercal.dem.walls import compile_walls
from gingercal.errors import FileFormatError, InputError, SimulationError
from gingercal.io.atomic import atomic_write_bytes
from gingercal.io.provenance import provenance

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "gingercal.dem.checkpoint"
CHECKPOINT_VERSION = 1

# The order of run_steps' array arguments after the scalars; checkpoints store exactly these.
_CLUMP = ("cpos", "cquat", "cvel", "cL", "cmass", "cinertia", "cforce", "ctorque", "cw", "cdisp", "clump_start", "cwn",
          "csph")
_SPHERE = ("sclump", "soffset", "sr", "smat", "sx", "sx_build", "sf", "st", "esph")
_NEIGH = ("grid", "cell_of", "cell_start", "cell_list", "cell_xyz", "counts", "row_start", "pair_j", "pair_i", "ht",
          "hr", "pair_f", "pair_tj", "old_start", "old_j", "old_ht", "old_hr", "tcount", "tstart", "tlist")
_WALL = ("wall_type", "wall_body", "wall_mat", "wall_geom", "body_rot", "body_pivot0", "body_pivot", "body_vel",
         "body_omega", "build_rot", "build_pivot", "reach", "wcounts", "wall_start", "wall_k", "wht", "whr",
         "old_wstart", "old_wk", "old_wht", "old_whr", "wact", "wscratch", "wplain", "wsph", "wsph_x", "wgrid",
         "wcell_of", "wcell_start", "wcell_list", "wcell_xyz")
#: The clumps' broad phase (bounding radii, their cell grid, the clump-pair list); empty arrays without it.
_BROAD = ("cbr", "cid", "cgrid", "ccell_of", "ccell_start", "ccell_list", "ccell_xyz", "cc_start", "cc_list")
#: The rebuild trigger: each clump's box of sphere displacements, its and its spheres' clearance to the walls.
_TRIGGER = ("cbox", "cclear", "sclear")
#: Scratch of the vectorised pair and wall kernels, one row a thread (forces.pair_forces_spheres,
#: forces.sphere_forces_kick_spheres); made anew on restore (the thread count may differ), not in checkpoints.
_SCRATCH = ("pbuf", "ibuf")
#: The near list's slot in the pair list of each of its pairs, the spheres' displacements when it was made, and its
#: margin with the steps a list should last (stepper.run_steps makes the list at the start of every call), and the
#: scratch of the next step's rebuild check (near_keys): not in checkpoints, made anew on restore (the margin then
#: starts from its default again; the trajectory does not depend on it).
_NEAR = ("near_op", "near_disp", "near_state", "near_keys")
#: Integer arrays kept in int32 (4 bytes a sphere each); older checkpoints may hold them in int64.
_INT32 = ("cell_of", "cell_start", "cell_list", "cell_xyz", "counts", "tcount", "wcounts", "order")
_TABLE = ("E_star", "G_star", "beta", "mu_s", "mu_r", "cohesion", "restitution")


def hertz_contact_time(m_star: float, R_star: float, E_star: float, v: float) -> float:
    """Elastic Hertz contact duration 2.868 (m*² / (R* E*² v))^{1/5}, s."""
    return 2.868 * (m_star ** 2 / (R_star * E_star ** 2 * v)) ** 0.2


#: A triangle cut into more pieces than this for the wall grid is tested one by one instead (Simulation._wall_index)
MAX_TRIANGLE_PROXIES = 1024


def _bisect_triangles(tris: np.ndarray, edge: float, cap: int) -> list:
    """Each triangle (t, 3, 3) cut by longest-edge bisection until no edge exceeds ``edge``: a list of (p, 3, 3)
    arrays of pieces in a fixed order, or None for a triangle that would need more than ``cap`` pieces."""
    t = tris.shape[0]
    e = np.linalg.norm(tris - np.roll(tris, -1, axis=1), axis=2)
    longest = e.max(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    height = np.maximum(2.0 * area / np.maximum(longest, 1e-300), edge)
    ok = 2.0 * np.ceil(longest / edge) * np.ceil(height / edge) <= cap  # a floor of two triangles: one by one
    todo, owner = tris[ok], np.flatnonzero(ok)
    done, done_owner = [], []
    while todo.shape[0]:
        d = np.linalg.norm(todo - np.roll(todo, -1, axis=1), axis=2)  # edge i joins vertex i and i + 1
        i = np.argmax(d, axis=1)
        split = d[np.arange(todo.shape[0]), i] > edge
        done.append(todo[~split])
        done_owner.append(owner[~split])
        todo, owner, i = todo[split], owner[split], i[split]
        k = np.arange(todo.shape[0])
        va, vb, vc = todo[k, i], todo[k, (i + 1) % 3], todo[k, (i + 2) % 3]
        vm = 0.5 * (va + vb)
        todo = np.concatenate([np.stack([va, vm, vc], axis=1), np.stack([vm, vb, vc], axis=1)])
        owner = np.concatenate([owner, owner])
        over = np.bincount(owner, minlength=t) > cap
        if over.any():  # drop the triangles past the cap (their pieces still to cut alone)
            keep = ~over[owner]
            todo, owner = todo[keep], owner[keep]
            ok &= ~over
    pieces = np.concatenate(done) if done else np.zeros((0, 3, 3))
    po = np.concatenate(done_owner) if done_owner else np.zeros(0, dtype=np.int64)
    order = np.argsort(po, kind="stable")  # by triangle, in the order of the bisection: deterministic
    pieces, po = pieces[order], po[order]
    bounds = np.searchsorted(po, np.arange(t + 1))
    counts = bounds[1:] - bounds[:-1]
    return [pieces[bounds[j]:bounds[j + 1]] if ok[j] and counts[j] <= cap else None for j in range(t)]


class Simulation:
    """A DEM system of clumps and walls advanced by the compiled engine.

    Parameters
    ----------
    state : State
        Clumps and spheres (copied).
    materials : MaterialTable
        Material ids used by spheres and walls; every pair that can touch must be defined.
    walls : list
        :class:`~gingercal.dem.walls.Plane`, ``BoundedPlane``, ``Cylinder``, ``TriangleMesh``; wall
        ``b`` is body ``b`` for :meth:`set_wall_motion`.
    settings : EngineSettings

    Attributes
    ----------
    dt : float, s
    rayleigh_dt : float, s          of the smallest sphere
    warnings : list of str          time-step and contact-time warnings (also logged)
    step : int                      steps done
    order : (n,) int32              input clump index of each engine clump (see below)

    From :data:`~gingercal.dem.settings.SORT_MIN_SPHERES` spheres up the engine numbers the clumps in
    spatial order at set-up and again every :data:`~gingercal.dem.settings.SORT_INTERVAL` steps
    (clumps near in space near in index: the parallel kernels' threads then read mostly their own
    data).  ``a`` and the per-clump and per-sphere observables (:meth:`sphere_positions`,
    :meth:`omega_world`, :meth:`set_velocities`) use the engine's order of the moment, which a
    :meth:`run` of that many steps can change; ``order[k]`` is the index in the input state of engine
    clump k now, and :meth:`state` and the trajectory and VTK output (``gingercal.dem.output``) are in
    the input order.  Below that size the order is the input's, always.
    """

    def __init__(self, state: State, materials: MaterialTable, walls: list | None = None,
                 settings: EngineSettings | None = None, _restore: dict | None = None) -> None:
        self.settings = settings or EngineSettings()
        self.materials = materials
        self.warnings: list[str] = []
        self._args: list | None = None  # run_steps' array arguments (see _kernel_args)
        if _restore is not None:
            self.a = _restore["arrays"]
            if "wplain" not in self.a or self.a["wsph_x"].shape[1] != 7:
                # a checkpoint from before the fixed-sphere walls or the triangles' grid: the lists it holds are
                # those the new index finds (the same elements), only the scan differs
                self.a.update(self._wall_index(self.a["wall_type"], self.a["wall_geom"],
                                               float(self.a["sr"].max()) + float(_restore["skin"])))
            if "order" not in self.a:  # a checkpoint from before the spatial order: the input's
                self.a["order"] = np.arange(self.a["cpos"].shape[0], dtype=np.int32)
            for k in _INT32:  # a checkpoint from before these were int32 (else every kernel compiles again for it)
                if k in self.a and self.a[k].dtype != np.int32:
                    self.a[k] = self.a[k].astype(np.int32)
            m = self.a["sr"].shape[0]
            slots = self._arena_slots(self.a["pair_j"].shape[0], m)
            if self.a["tlist"].shape[0] < slots:  # a checkpoint from before tlist held the scan's arenas
                t = np.zeros(slots, dtype=np.int32)
                t[: self.a["tlist"].shape[0]] = self.a["tlist"]
                self.a["tlist"] = t
            if "pair_i" not in self.a:  # a checkpoint from before the pairs' row index (the stepping loop writes it)
                self.a["pair_i"] = np.zeros(self.a["pair_j"].shape[0], dtype=np.int32)
            if "wscratch" not in self.a:  # a checkpoint from before the one-pass wall scan
                self.a["wscratch"] = np.zeros(self._arena_slots(self.a["wall_k"].shape[0], m), dtype=np.int32)
            if "csph" not in self.a:  # a checkpoint from before the sphere path
                self.a["csph"] = self._sphere_clumps(self.a["clump_start"], self.a["soffset"])
                # cwn is written with cw by the next step's kick, before any contact reads it
                self.a["cwn"] = np.zeros(self.a["cpos"].shape[0])
            if "cbr" not in self.a:  # a checkpoint from before the clumps' broad phase
                self.a.update(self._broad_arrays(self.a["clump_start"], self.a["soffset"], self.a["sr"]))
            if "cclear" not in self.a:  # ... and before the wall clearances: the skin (the rule of then) until a rebuild
                self.a.update(self._trigger_arrays(self.a["cpos"].shape[0], self.a["sr"].shape[0],
                                                   float(_restore["skin"])))
            self.a.update(self._scratch_arrays())
            self.a["near_op"] = np.zeros(self.a["pair_j"].shape[0], dtype=np.int32)
            self.a["near_disp"] = np.zeros((m, 3))
            self.a["near_state"] = self._near_state(float(_restore["skin"]))
            self.a["near_keys"] = self._near_keys()
            self._inv = self._input_index(self.a["order"])
            tab = materials.arrays()
            for k in _TABLE:  # a checkpoint from before cohesion and speed-dependent restitution
                if k not in self.a:
                    self.a[k] = np.ascontiguousarray(tab[k], dtype=np.float64)
            self.dt = float(_restore["dt"])
            self.rayleigh_dt = float(_restore["rayleigh_dt"])
            self.step = int(_restore["step"])
            self.time0 = float(_restore["time0"])
            self.skin = float(_restore["skin"])
            self.rebuilds = int(_restore["rebuilds"])
            self._info = np.zeros(12, dtype=np.int64)  # a checkpoint from before the near list's count holds 8
            info = np.array(_restore["info"], dtype=np.int64)
            self._info[: info.shape[0]] = info
            self.near_lists = int(self._info[8])
            return
        state = state.copy()
        walls = list(walls or [])
        w = compile_walls(walls)
        self._check_pairs(state, w)
        self.dt, self.rayleigh_dt = self._time_step(state, w)
        rmax = float(state.sphere_radius.max())
        self.skin = self.settings.skin if self.settings.skin is not None else 0.3 * rmax
        self.step = 0
        self.time0 = 0.0
        self.rebuilds = 0
        self.near_lists = 0  # near lists made (stepper.run_steps; the spheres' path only)
        order = np.arange(state.n_clumps, dtype=np.int32)
        if self._sorted(state.n_spheres, state.n_clumps):
            order = state.spatial_order(self._sort_cell(state.sphere_offset, state.sphere_radius)).astype(np.int32)
            state = state.take(order)
        self.a = self._allocate(state, w)
        self.a["order"] = order
        self._inv = self._input_index(order)
        self._info = np.zeros(12, dtype=np.int64)
        self._info[6] = 1
        self._call(0)

    # -- set-up ----------------------------------------------------------------------------

    @staticmethod
    def _sorted(n_spheres: int, n_clumps: int) -> bool:
        # whether the engine keeps its clumps in spatial order (set-up and every SORT_INTERVAL steps)
        return n_spheres >= SORT_MIN_SPHERES and n_clumps > 1

    def _sort_cell(self, offset: np.ndarray, radius: np.ndarray) -> float:
        # cells of the neighbour cut-off of the largest clump (its bounding sphere), m
        return 2.0 * float(np.max(np.linalg.norm(offset, axis=1) + radius)) + self.skin

    def _check_pairs(self, state: State, w: dict) -> None:
        n = len(self.materials.solids)
        used = set(np.unique(state.sphere_material).tolist())
        wall_used = set(np.unique(w["wall_mat"]).tolist())
        for mat in used | wall_used:
            if not 0 <= mat < n:
                raise InputError(f"simulation: material id {mat} is not in the material table (0..{n - 1})")
        for a in used:
            for b in used | wall_used:
                if (min(a, b), max(a, b)) not in self.materials.pairs:
                    raise InputError(
                        f"simulation: no contact parameters for materials {self.materials.solids[a].name} and "
                        f"{self.materials.solids[b].name} (pair {(min(a, b), max(a, b))})")

    def _time_step(self, state: State, w: dict) -> tuple[float, float]:
        mats = state.sphere_material
        dtR = min(self.materials.rayleigh_time_step(int(m), float(r)) for m, r in
                  set(zip(mats.tolist(), state.sphere_radius.tolist())))
        s = self.settings
        dt = s.time_step if s.time_step is not None else s.time_step_fraction * dtR
        frac = dt / dtR
        if frac > TIME_STEP_REFUSE_FRACTION:
            raise InputError(
                f"engine settings: time step {dt:.3g} s is {frac:.2f} of the Rayleigh step {dtR:.3g} s of the smallest "
                f"sphere; above {TIME_STEP_REFUSE_FRACTION} the Hertz contact integration is unstable")
        if frac > TIME_STEP_WARN_FRACTION:
            self._warn(f"time step is {frac:.2f} of the Rayleigh step (> {TIME_STEP_WARN_FRACTION}): "
                       "results may depend on the step")
        # Hertz contact time of the smallest sphere at the largest expected impact speed
        tab = self.materials.arrays()
        k = int(np.argmin(state.sphere_radius))
        r = float(state.sphere_radius[k])
        mat = int(state.sphere_material[k])
        mass = float(state.mass[state.sphere_clump[k]])
        cases = [("particle-particle", 0.5 * mass, 0.5 * r, tab["E_star"][mat, mat])]
        for wm in sorted(set(w["wall_mat"].tolist())):
            cases.append((f"sphere-{self.materials.solids[wm].name}", mass, r, tab["E_star"][mat, wm]))
        for label, ms, rs, es in cases:
            tc = hertz_contact_time(ms, rs, es, s.max_impact_speed)
            if tc < MIN_STEPS_PER_CONTACT * dt:
                self._warn(f"{label} Hertz contact at {s.max_impact_speed} m/s lasts {tc:.3g} s = {tc / dt:.1f} "
                           f"steps (< {MIN_STEPS_PER_CONTACT}): reduce the time step")
        return dt, dtR

    def _warn(self, msg: str) -> None:
        self.warnings.append(msg)
        log.warning(msg)

    def _allocate(self, state: State, w: dict) -> dict[str, np.ndarray]:
        m = state.n_spheres
        n = state.n_clumps
        rolling_hist = self.settings.rolling_model == "epsd"
        hist_w = self._history_width()
        # start small (grown inside the run when a rebuild needs more): memory per sphere matters at 1e6
        cap_p = 3 * m + 64
        cap_w = m // 2 + 16 if w["wall_type"].shape[0] else 1
        # cells of the dense grid (used while the spheres' bounding box holds at most this many cells:
        # a falling column of clumps, a pile in its cylinder) or hash buckets (a power of two below this);
        # none with the clumps' broad phase, which bins the clumps instead (~100 bytes a sphere saved)
        ncell = max(64, CELLS_PER_SPHERE * m)
        mg = m
        if self._broad(m, n):
            ncell = mg = 0
        f8 = np.float64
        a: dict[str, np.ndarray] = {}
        a["cpos"] = state.pos.copy()
        a["cquat"] = state.quat.copy()
        a["cvel"] = state.vel.copy()
        a["cL"] = state.omega_body * state.inertia
        a["cmass"] = state.mass.copy()
        a["cinertia"] = state.inertia.copy()
        for k in ("cforce", "ctorque", "cw"):
            a[k] = np.zeros((n, 3))
        a["cdisp"] = np.zeros(n)
        a["clump_start"] = state.clump_start.copy()
        a["cwn"] = np.zeros(n)  # 1/|ω| of each clump, written with cw
        a["csph"] = self._sphere_clumps(state.clump_start, state.sphere_offset)
        a["sclump"] = state.sphere_clump.copy()
        a["soffset"] = state.sphere_offset.copy()
        a["sr"] = state.sphere_radius.copy()
        a["smat"] = state.sphere_material.copy()
        a["sx"] = np.zeros((m, 3))
        a["sx_build"] = np.zeros((m, 3))
        a["near_disp"] = np.zeros((m, 3))
        a["near_state"] = self._near_state(self.skin)
        a["near_keys"] = self._near_keys()
        a["sf"] = np.zeros((m, 3))
        a["st"] = np.zeros((m, 3))
        a["esph"] = np.zeros((m, 4))
        a["grid"] = np.zeros(7)
        # int32 (the largest index is below CELLS_PER_SPHERE m; 40 bytes a sphere less than int64), and so are the
        # cell coordinates (clamped to 2^30 cells, neighbours.bin_spheres) and the per-sphere counts (pairs and
        # wall candidates of a row, the transposed index's cursor: below the list's length)
        a["cell_of"] = np.zeros(mg, dtype=np.int32)
        a["cell_start"] = np.zeros(ncell + 1, dtype=np.int32)
        a["cell_list"] = np.zeros(mg, dtype=np.int32)
        a["cell_xyz"] = np.zeros((mg, 3), dtype=np.int32)
        a["counts"] = np.zeros(m, dtype=np.int32)
        a["row_start"] = np.zeros(m + 1, dtype=np.int64)
        a["old_start"] = np.zeros(m + 1, dtype=np.int64)
        a["tcount"] = np.zeros(m, dtype=np.int32)
        a["tstart"] = np.zeros(m + 1, dtype=np.int64)
        self._alloc_pairs(a, cap_p, rolling_hist, hist_w)
        a.update({k: np.ascontiguousarray(v) for k, v in w.items()})
        nb = w["body_rot"].shape[0]
        a["build_rot"] = w["body_rot"].copy()
        a["build_pivot"] = w["body_pivot"].copy()
        a["reach"] = np.zeros(nb)
        a["wcounts"] = np.zeros(m, dtype=np.int32)
        a["wall_start"] = np.zeros(m + 1, dtype=np.int64)
        a["old_wstart"] = np.zeros(m + 1, dtype=np.int64)
        self._alloc_walls(a, cap_w, rolling_hist, hist_w)
        a.update(self._wall_index(w["wall_type"], w["wall_geom"], float(state.sphere_radius.max()) + self.skin))
        a.update(self._broad_arrays(state.clump_start, state.sphere_offset, state.sphere_radius))
        a.update(self._trigger_arrays(n, m, self.skin))
        a.update(self._scratch_arrays())
        tab = self.materials.arrays()
        for k in _TABLE:
            a[k] = np.ascontiguousarray(tab[k], dtype=f8)
        return a

    @staticmethod
    def _near_state(skin: float) -> np.ndarray:
        # the near list's margin (m) and the steps a list should last (stepper.run_steps, which adapts the margin)
        return np.array([NEAR_FRACTION * skin, NEAR_STEPS])

    @staticmethod
    def _near_keys() -> np.ndarray:
        # the rebuild check's keys of each block of the fused completion and integrator (stepper.run_steps)
        return np.zeros((WALL_BLOCKS, NEAR_KEYS), dtype=np.int64)

    @property
    def near_margin(self) -> float:
        """The margin of the spheres' near list now, m (stepper.run_steps adapts it to the motion); setting it to
        math.inf makes the pair kernel compute every listed pair, as it did before the near list existed."""
        return float(self.a["near_state"][0])

    @near_margin.setter
    def near_margin(self, value: float) -> None:
        value = float(value)
        if not value > 0.0:  # a margin of 0 or less would leave touching pairs out (NaN fails this too)
            raise ValueError(f"near_margin must be positive (m) or math.inf, got {value}")
        self.a["near_state"][0] = value

    @property
    def fused_steps(self) -> int:
        """Steps whose half kick, drift and placement the spheres' completion of the step before did (stepper.run_steps:
        with walls that do not move)."""
        return int(self._info[9])

    @property
    def local_checks(self) -> int:
        """Measures of the local rebuild rule taken (integrate.local_pair_spans; the spheres' path only)."""
        return int(self._info[10])

    @property
    def local_spared(self) -> int:
        """Steps at which the global pair bound asked for a rebuild and the local rule found none due."""
        return int(self._info[11])

    @staticmethod
    def _trigger_arrays(n: int, m: int, skin: float) -> dict[str, np.ndarray]:
        # written by every step (cbox) and rebuild (the clearances); the skin until the first rebuild
        return {"cbox": np.zeros((n, 6)), "cclear": np.full(n, skin), "sclear": np.full(m, skin)}

    @staticmethod
    def _scratch_arrays() -> dict[str, np.ndarray]:
        # one row for each thread Numba may run (numba.get_thread_id() < NUMBA_NUM_THREADS)
        t = max(1, int(numba.config.NUMBA_NUM_THREADS))
        return {"pbuf": np.zeros((t, WALL_COLUMNS * PAIR_CHUNK)), "ibuf": np.zeros((t, PAIR_CHUNK), dtype=np.int64)}

    def _broad(self, n_spheres: int, n_clumps: int) -> bool:
        # whether the pair scan goes through the clumps' bounding spheres (EngineSettings.broad_phase)
        if self.settings.broad_phase is not None:
            return self.settings.broad_phase
        return n_spheres >= BROAD_MIN_SPHERES_PER_CLUMP * n_clumps

    def _broad_arrays(self, clump_start: np.ndarray, offset: np.ndarray, radius: np.ndarray) -> dict[str, np.ndarray]:
        # Bounding radius of each clump about its centre of mass, max |b_s| + r_s, padded by 1e-9 of itself: the
        # kernels place a sphere at X + R(q) b_s, whose distance from X differs from |b_s| by round-off only, so
        # the broad phase never drops a pair the spheres' own test keeps (unless coordinates exceed ~1e6 clump sizes)
        n = clump_start.shape[0] - 1
        i64 = np.int64
        if not self._broad(radius.shape[0], n):
            return {"cbr": np.zeros(0), "cid": np.zeros(0, dtype=i64), "cgrid": np.zeros(7),
                    "ccell_of": np.zeros(0, dtype=i64), "ccell_start": np.zeros(1, dtype=i64),
                    "ccell_list": np.zeros(0, dtype=i64), "ccell_xyz": np.zeros((0, 3), dtype=i64),
                    "cc_start": np.zeros(1, dtype=i64), "cc_list": np.zeros(1, dtype=np.int32)}
        reach = np.linalg.norm(offset, axis=1) + radius
        cbr = np.maximum.reduceat(reach, clump_start[:-1]) * (1.0 + 1e-9)
        return {"cbr": cbr, "cid": np.arange(n, dtype=i64), "cgrid": np.zeros(7),
                "ccell_of": np.zeros(n, dtype=i64), "ccell_start": np.zeros(max(64, 8 * n) + 1, dtype=i64),
                "ccell_list": np.zeros(n, dtype=i64), "ccell_xyz": np.zeros((n, 3), dtype=i64),
                "cc_start": np.zeros(n + 1, dtype=i64), "cc_list": np.zeros(4 * n + 64, dtype=np.int32)}

    @staticmethod
    def _sphere_clumps(clump_start: np.ndarray, offset: np.ndarray) -> np.ndarray:
        # 1 for a clump of one sphere at its centre of mass: the kernels place it at the clump's position and
        # take its contacts' lever arms from the contact geometry (no rotation of an offset, no square root)
        single = np.diff(clump_start) == 1
        at_com = np.all(offset[clump_start[:-1]] == 0.0, axis=1)
        return (single & at_com).astype(np.int8)

    def _history_width(self) -> int:
        # tangential ξ (3), plus the approach speed at first overlap with speed-dependent restitution
        return 4 if self.settings.restitution_speed_exponent > 0 else 3

    @staticmethod
    def _arena_slots(cap: int, m: int) -> int:
        # the parallel rebuild's one-pass scan writes its rows into arenas of 5/4 of the current list's
        # entries plus a slot a row (neighbours.arena_size): for any list of at most cap entries, this many
        return cap + cap // 4 + m + 1

    @staticmethod
    def _alloc_pairs(a: dict, cap: int, rolling_hist: bool, hist_w: int = 3, keep: bool = False) -> None:
        # Growth keeps the live part of the current lists (the rebuild reads them as the old lists).
        # tlist (the transposed index) is also the parallel rebuild's scratch (_arena_slots)
        arena = Simulation._arena_slots(cap, a["sr"].shape[0])
        # pair_i: the row of each pair (written by the stepping loop, neighbours.row_owners)
        new = {"pair_j": np.zeros(cap, dtype=np.int32), "pair_i": np.zeros(cap, dtype=np.int32),
               "near_op": np.zeros(cap, dtype=np.int32),
               "ht": np.zeros((cap, hist_w)), "pair_f": np.zeros((cap, 3)), "pair_tj": np.zeros((cap, 3)),
               "old_j": np.zeros(cap, dtype=np.int32), "old_ht": np.zeros((cap, hist_w)),
               "tlist": np.zeros(arena, dtype=np.int32),
               "hr": np.zeros((cap if rolling_hist else 1, 3)), "old_hr": np.zeros((cap if rolling_hist else 1, 3))}
        if keep:
            for k, v in new.items():
                old = a[k]
                v[: old.shape[0]] = old
        a.update(new)

    @staticmethod
    def _alloc_walls(a: dict, cap: int, rolling_hist: bool, hist_w: int = 3, keep: bool = False) -> None:
        # wscratch: the parallel rebuild's one-pass wall scan (as tlist for the pairs)
        new = {"wall_k": np.zeros(cap, dtype=np.int32), "wht": np.zeros((cap, hist_w)),
               "wact": np.zeros(cap, dtype=np.int8),
               "wscratch": np.zeros(Simulation._arena_slots(cap, a["sr"].shape[0]), dtype=np.int32),
               "old_wk": np.zeros(cap, dtype=np.int32), "old_wht": np.zeros((cap, hist_w)),
               "whr": np.zeros((cap if rolling_hist else 1, 3)), "old_whr": np.zeros((cap if rolling_hist else 1, 3))}
        if keep:
            for k, v in new.items():
                old = a[k]
                v[: old.shape[0]] = old
        a.update(new)

    @staticmethod
    def _wall_index(wall_type: np.ndarray, wall_geom: np.ndarray, reach: float) -> dict[str, np.ndarray]:
        # The wall elements found through a cell grid of proxies (neighbours.wall_sphere_grid): each fixed
        # sphere, and each triangle through the pieces of its longest-edge bisection down to edges of at most
        # 2 ``reach`` (the largest sphere radius plus the skin), a proxy a piece: its centroid and its largest
        # vertex distance.  A triangle of more than MAX_TRIANGLE_PROXIES pieces (a floor of two triangles)
        # and the other elements are tested one by one (wplain).
        plain = wall_type != SPHERE
        sph = np.flatnonzero(~plain)
        cents, radii, owner = [wall_geom[sph, 0:3]], [wall_geom[sph, 3]], [sph]
        tri = np.flatnonzero(wall_type == TRIANGLE)
        if tri.size:
            pieces = _bisect_triangles(wall_geom[tri, :9].reshape(-1, 3, 3), 2.0 * reach, MAX_TRIANGLE_PROXIES)
            for t, p in zip(tri, pieces):
                if p is None:
                    continue
                c = p.mean(axis=1)
                cents.append(c)
                radii.append(np.linalg.norm(p - c[:, None, :], axis=2).max(axis=1) * (1.0 + 1e-12))
                owner.append(np.full(p.shape[0], t))
                plain[t] = False
        k = sum(o.shape[0] for o in owner)
        wx = np.zeros((k, 7))
        if k:
            wx[:, 3:6] = np.concatenate(cents)
            wx[:, 6] = np.concatenate(radii)
        ncell = max(64, 2 * k)
        return {"wplain": np.flatnonzero(plain).astype(np.int64),
                "wsph": np.concatenate(owner).astype(np.int64) if k else np.zeros(0, dtype=np.int64),
                "wsph_x": wx, "wgrid": np.zeros(7), "wcell_of": np.zeros(k, dtype=np.int64),
                "wcell_start": np.zeros(ncell + 1, dtype=np.int64), "wcell_list": np.zeros(k, dtype=np.int64),
                "wcell_xyz": np.zeros((k, 3), dtype=np.int64)}

    # -- stepping --------------------------------------------------------------------------

    @property
    def parallel(self) -> bool:
        """Whether the parallel kernels run (see EngineSettings.parallel)."""
        if self.settings.parallel is not None:
            return self.settings.parallel
        return self.a["sr"].shape[0] >= PARALLEL_MIN_SPHERES and numba.get_num_threads() > 1

    def _kernel_args(self) -> list:
        # The arrays of run_steps in its order, and the largest radius; built once (a one-clump scene calls
        # the kernel every few steps) and again only after the neighbour arrays grew.
        if self._args is None:
            a = self.a
            self._args = [a[k] for k in _CLUMP] + [a[k] for k in _SPHERE] + [float(a["sr"].max())] + \
                         [a[k] for k in _NEIGH] + [a[k] for k in _WALL] + [a[k] for k in _BROAD] + \
                         [a[k] for k in _TRIGGER] + [a[k] for k in _SCRATCH] + [a[k] for k in _NEAR] + \
                         [a[k] for k in _TABLE]
        return self._args

    def _call(self, nsteps: int) -> int:
        s = self.settings
        a = self.a
        g = s.gravity
        rolling_hist = s.rolling_model == "epsd"
        info = self._info
        info[0] = 0
        while True:
            args = self._kernel_args()
            kernel = run_steps if self.parallel else run_steps_serial
            kernel(nsteps - int(info[0]) if nsteps else 0, self.dt, g[0], g[1], g[2], self.skin, s.rolling_code,
                   s.clip_tension, s.epsd_damping, s.check_interval, s.max_speed, s.restitution_speed_exponent,
                   s.restitution_reference_speed, s.friction_anisotropy, *args, rolling_hist, info)
            status = int(info[1])
            if status == GROW:
                need_p, need_w, need_c = int(info[3]), int(info[4]), int(info[7])
                if need_c > a["cc_list"].shape[0]:
                    a["cc_list"] = np.zeros(int(need_c * 1.3) + 64, dtype=np.int32)
                if need_p > a["pair_j"].shape[0]:
                    self._alloc_pairs(a, int(need_p * 1.3) + 64, rolling_hist, a["ht"].shape[1], keep=True)
                if need_w > a["wall_k"].shape[0]:
                    self._alloc_walls(a, int(need_w * 1.3) + 16, rolling_hist, a["wht"].shape[1], keep=True)
                self._args = None
                log.debug("grew neighbour capacity to %d pairs, %d wall contacts, %d clump pairs", a["pair_j"].shape[0],
                          a["wall_k"].shape[0], a["cc_list"].shape[0])
                continue
            done = int(info[0])
            self.step += done
            self.rebuilds = int(info[2])
            self.near_lists = int(info[8])
            if status in (NAN, RUNAWAY):
                raise self._unstable(status)
            if status != OK:  # pragma: no cover - no other status exists
                raise SimulationError(f"engine: unknown kernel status {status}")
            return done

    def _unstable(self, status: int) -> SimulationError:
        path = Path(os.environ.get("GINGERCAL_CHECKPOINT_DIR", ".")) / f"gingercal-unstable-step{self.step}.npz"
        what = "a NaN appeared in the clump state" if status == NAN else \
            f"a clump exceeded max_speed {self.settings.max_speed} m/s (runaway energy)"
        try:
            self.save_checkpoint(path)
            where = f"; state written to {path}"
        except Exception as exc:  # the error must still be raised if the checkpoint cannot be written
            where = f"; could not write a checkpoint ({exc})"
        return SimulationError(
            f"simulation unstable at step {self.step} (t = {self.time:.6g} s): {what}; time step {self.dt:.3g} s "
            f"= {self.dt / self.rayleigh_dt:.2f} of Rayleigh{where}")

    def run(self, nsteps: int, callback=None, chunk: int = 0) -> None:
        """Advance ``nsteps`` steps; with ``callback(sim)`` and ``chunk`` > 0, call it every ``chunk`` steps."""
        if nsteps < 0:
            raise InputError(f"simulation: nsteps must be >= 0, found {nsteps}")
        left = int(nsteps)
        a = self.a
        sorts = self._sorted(a["sr"].shape[0], a["cpos"].shape[0])
        while left > 0:
            k = left if chunk <= 0 else min(chunk, left)
            left -= k
            while k > 0:
                # stop at the next multiple of SORT_INTERVAL (global steps) to number the clumps again
                part = min(k, SORT_INTERVAL - self.step % SORT_INTERVAL) if sorts else k
                self._call(part)
                k -= part
                if sorts and self.step % SORT_INTERVAL == 0:
                    self._resort()
            if callback is not None:
                callback(self)

    def _resort(self) -> None:
        """Number the clumps in spatial order of their current centres again (every SORT_INTERVAL steps).

        Permutes every per-clump and per-sphere array in place (references to ``a``'s arrays stay
        valid), renumbers the pair and wall-contact lists with their histories (a pair whose two
        spheres swap roles gets the opposite tangential and rolling history: both are i's relative to
        j) and forces a neighbour rebuild at the next step, which carries the histories over as any
        rebuild does.  ``order`` and the input index follow; physics is unchanged (round-off: other
        summation orders).
        """
        a = self.a
        perm = spatial_order(a["cpos"], self._sort_cell(a["soffset"], a["sr"]))
        n = perm.shape[0]
        if np.array_equal(perm, np.arange(n)):
            return
        cs = a["clump_start"]
        start, sph, sclump = regroup_spheres(cs, perm)  # sph: the old index of each new sphere
        m = sph.shape[0]
        new_of = np.empty(m, dtype=np.int64)
        new_of[sph] = np.arange(m)
        for k in (*_CLUMP, "order"):
            if k != "clump_start":
                a[k][:] = a[k][perm]
        cs[:] = start
        for k in _SPHERE:
            if k != "sclump":
                a[k][:] = a[k][sph]
        a["sclump"][:] = sclump
        if a["cbr"].shape[0]:  # the broad phase's bounding radii are per clump (its other arrays: scratch)
            a["cbr"][:] = a["cbr"][perm]
        a["cclear"][:] = a["cclear"][perm]  # (the forced rebuild writes them again)
        a["sclear"][:] = a["sclear"][sph]
        rolling_hist = self.settings.rolling_model == "epsd"
        # pairs: row min(i', j'), sorted by row then j' (the rebuild's history lookup bisects rows)
        rs = a["row_start"]
        npairs = int(rs[-1])
        i_new = new_of[np.repeat(np.arange(m), np.diff(rs))]
        j_new = new_of[a["pair_j"][:npairs]]
        swap = j_new < i_new
        row = np.where(swap, j_new, i_new)
        col = np.where(swap, i_new, j_new)
        o = np.lexsort((col, row))
        a["pair_j"][:npairs] = col[o]
        sign = np.where(swap, -1.0, 1.0)[o][:, None]
        ht = a["ht"][:npairs][o]
        ht[:, :3] *= sign  # the approach speed (column 3) is the pair's, not i's
        a["ht"][:npairs] = ht
        for k in ("pair_f",) + (("hr",) if rolling_hist else ()):
            a[k][:npairs] = a[k][:npairs][o] * sign
        a["pair_tj"][:npairs] = 0.0  # recomputed with the forces (no step reads it before)
        rs[:] = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=m))])
        # wall contacts: rows follow their sphere, each row's order (sorted by element) kept
        ws = a["wall_start"]
        nw = int(ws[-1])
        wrow = new_of[np.repeat(np.arange(m), np.diff(ws))]
        o = np.argsort(wrow, kind="stable")
        for k in ("wall_k", "wht", "wact") + (("whr",) if rolling_hist else ()):
            a[k][:nw] = a[k][:nw][o]
        ws[:] = np.concatenate([[0], np.cumsum(np.bincount(wrow, minlength=m))])
        self._inv = self._input_index(a["order"])
        self._info[6] = 1

    def run_for(self, duration: float, **kw) -> None:
        """Advance by ``duration`` seconds (rounded to whole steps)."""
        self.run(int(round(duration / self.dt)), **kw)

    @property
    def time(self) -> float:
        return self.time0 + self.step * self.dt

    def set_wall_motion(self, body: int, velocity=None, angular_velocity=None) -> None:
        """Change the prescribed velocity (m/s) and / or angular velocity (rad/s) of wall ``body``."""
        nb = self.a["body_vel"].shape[0]
        if not 0 <= body < nb:
            raise InputError(f"simulation: wall body {body} does not exist (0..{nb - 1})")
        if velocity is not None:
            self.a["body_vel"][body] = np.asarray(velocity, dtype=np.float64)
        if angular_velocity is not None:
            self.a["body_omega"][body] = np.asarray(angular_velocity, dtype=np.float64)

    def set_velocities(self, clumps, velocity=None, omega_world=None) -> None:
        """Set the velocity (m/s) and / or world angular velocity (rad/s) of the given clumps, (k, 3) or (3,)."""
        a = self.a
        idx = np.atleast_1d(np.asarray(clumps, dtype=np.int64))
        if np.any(idx < 0) or np.any(idx >= a["cpos"].shape[0]):
            raise InputError(f"simulation: clump indices must be in [0, {a['cpos'].shape[0]})")
        if velocity is not None:
            a["cvel"][idx] = np.broadcast_to(np.asarray(velocity, dtype=np.float64), (idx.size, 3))
        if omega_world is not None:
            w = np.broadcast_to(np.asarray(omega_world, dtype=np.float64), (idx.size, 3))
            R = quat_to_matrix_np(a["cquat"][idx])
            a["cL"][idx] = np.einsum("nji,nj->ni", R, w) * a["cinertia"][idx]

    # -- observables -----------------------------------------------------------------------

    @property
    def order(self) -> np.ndarray:
        """(n,) int32: the input-state index of each engine clump (the identity below SORT_MIN_SPHERES)."""
        return self.a["order"]

    @staticmethod
    def _input_index(order: np.ndarray) -> np.ndarray | None:
        # argsort(order), or None for the identity (computed when the order changes: set-up, re-sort, restore)
        return None if np.array_equal(order, np.arange(order.shape[0])) else np.argsort(order).astype(np.int32)

    def input_index(self) -> np.ndarray | None:
        """The engine index of each input clump (``argsort(order)``), or None when the orders are the same."""
        return self._inv

    def state(self) -> State:
        """A copy of the current clump state in the input order (angular velocity converted to the body frame)."""
        a = self.a
        st = State(pos=a["cpos"].copy(), quat=a["cquat"].copy(), vel=a["cvel"].copy(),
                   omega_body=a["cL"] / a["cinertia"], mass=a["cmass"].copy(), inertia=a["cinertia"].copy(),
                   sphere_clump=a["sclump"].copy(), sphere_offset=a["soffset"].copy(), sphere_radius=a["sr"].copy(),
                   sphere_material=a["smat"].copy())
        inv = self.input_index()
        return st if inv is None else st.take(inv)

    def sphere_positions(self) -> np.ndarray:
        """(m, 3) float64 current sphere centres, m."""
        return self.a["sx"].copy()

    def omega_world(self) -> np.ndarray:
        """(n, 3) float64 angular velocities in the world frame, rad/s."""
        a = self.a
        return np.einsum("nij,nj->ni", quat_to_matrix_np(a["cquat"]), a["cL"] / a["cinertia"])

    def angular_momentum(self, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
        """(3,) total angular momentum about ``origin`` (world frame), kg m²/s."""
        a = self.a
        Lw = np.einsum("nij,nj->ni", quat_to_matrix_np(a["cquat"]), a["cL"])
        r = a["cpos"] - np.asarray(origin)
        return Lw.sum(0) + np.cross(r, a["cmass"][:, None] * a["cvel"]).sum(0)

    def energy(self) -> dict[str, float]:
        """Energy bookkeeping, J.

        ``kinetic_translational``, ``kinetic_rotational``, ``gravitational`` (−Σ m g·x),
        ``elastic_normal``, ``elastic_tangential``, ``elastic_rolling`` (stored in the contacts),
        ``dissipated_damping``, ``dissipated_friction``, ``dissipated_rolling`` (cumulative),
        ``wall_work`` (cumulative work of moving walls on the particles), ``cohesion`` (the potential
        energy −½ k_c π R* δ² of the cohesive forces of the current contacts, <= 0; 0 without
        cohesion) and ``total`` = kinetic + gravitational + elastic + cohesion + dissipated − wall
        work, which is conserved up to the integration error.  ``dissipated_friction`` is the work
        absorbed by the tangential springs minus what they store now: the Coulomb sliding loss, plus
        the energy the total-displacement Mindlin spring gains or loses as its stiffness changes with
        the overlap.
        """
        a = self.a
        g = np.asarray(self.settings.gravity)
        ekt = 0.5 * float(np.sum(a["cmass"] * np.sum(a["cvel"] ** 2, axis=1)))
        ekr = 0.5 * float(np.sum(a["cL"] ** 2 / a["cinertia"]))
        eg = -float(np.sum(a["cmass"] * (a["cpos"] @ g)))
        el = elastic_energy(a["sx"], a["sr"], a["smat"], a["sclump"], a["cmass"], a["cinertia"], a["cpos"],
                            a["row_start"], a["pair_j"], a["ht"], a["hr"], a["wall_start"], a["wall_k"], a["wht"],
                            a["whr"], a["wall_type"], a["wall_body"], a["wall_mat"], a["wall_geom"], a["body_rot"],
                            a["body_pivot0"], a["body_pivot"], a["E_star"], a["G_star"], a["mu_r"], a["cohesion"],
                            self.settings.rolling_model == "epsd")
        d = a["esph"].sum(axis=0)
        # esph columns 1 and 2 hold the work absorbed by the tangential and rolling springs; what they
        # still store is elastic energy, the rest was dissipated
        out = {
            "kinetic_translational": ekt, "kinetic_rotational": ekr, "gravitational": eg,
            "elastic_normal": float(el[0]), "elastic_tangential": float(el[1]), "elastic_rolling": float(el[2]),
            "dissipated_damping": float(d[0]), "dissipated_friction": float(d[1] - el[1]),
            "dissipated_rolling": float(d[2] - el[2]), "wall_work": float(d[3]), "cohesion": float(el[3]),
        }
        out["total"] = ekt + ekr + eg + float(el[0]) + float(d[0] + d[1] + d[2]) - float(d[3])
        if el[3] != 0.0:  # without cohesion the total is the same sum as before, bit for bit
            out["total"] += float(el[3])
        return out

    def contact_count(self) -> int:
        """Number of touching sphere–sphere pairs now."""
        a = self.a
        npairs = int(a["row_start"][-1])
        return int(np.count_nonzero(np.any(a["pair_f"][:npairs] != 0.0, axis=1)))

    def memory_bytes(self) -> int:
        """Bytes held by the engine's arrays (the input index of each engine clump included)."""
        return int(sum(v.nbytes for v in self.a.values())) + (0 if self._inv is None else int(self._inv.nbytes))

    # -- checkpoints -----------------------------------------------------------------------

    def save_checkpoint(self, path: str | os.PathLike) -> Path:
        """Write every array and scalar of the engine (NPZ); :meth:`load_checkpoint` continues bit-identically."""
        import io

        meta = {
            "format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION,
            "dt": self.dt, "rayleigh_dt": self.rayleigh_dt, "step": self.step, "time0": self.time0,
            "skin": self.skin, "rebuilds": self.rebuilds, "info": self._info.tolist(),
            "settings": self.settings.to_dict(),
            "materials": {"solids": [vars(s) for s in self.materials.solids],
                          "pairs": [[a, b, vars(p)] for (a, b), p in self.materials.pairs.items()]},
            "provenance": provenance("dem checkpoint", parameters=self.settings.to_dict()),
        }
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)), **{f"a_{k}": v for k, v in self.a.items()
                                                          if k not in _SCRATCH + _NEAR})
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load_checkpoint(cls, path: str | os.PathLike) -> "Simulation":
        """Restore a simulation written by :meth:`save_checkpoint`."""
        path = Path(path)
        try:
            z = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise FileFormatError(f"{path}: file not found") from None
        except Exception as exc:
            raise FileFormatError(f"{path}: not a readable NPZ checkpoint ({exc})") from None
        with z:
            if "meta" not in z.files:
                raise FileFormatError(f"{path}: no 'meta' entry; not a gingercal checkpoint")
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != CHECKPOINT_FORMAT or meta.get("format_version") != CHECKPOINT_VERSION:
                raise FileFormatError(f"{path}: format is {meta.get('format')!r} v{meta.get('format_version')}, "
                                      f"expected {CHECKPOINT_FORMAT!r} v{CHECKPOINT_VERSION}")
            arrays = {k[2:]: np.ascontiguousarray(z[k]) for k in z.files if k.startswith("a_")}
        settings = settings_from_mapping(meta["settings"], path)
        mats = MaterialTable(tuple(SolidSpec(**s) for s in meta["materials"]["solids"]),
                             {(a, b): PairSpec(**p) for a, b, p in meta["materials"]["pairs"]})
        meta["arrays"] = arrays
        return cls(None, mats, None, settings, _restore=meta)  # type: ignore[arg-type]
