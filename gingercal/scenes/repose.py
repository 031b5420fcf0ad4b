"""The angle-of-repose test as a simulation: a filled bottomless cylinder lifted, the pile measured two ways."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import ClumpTemplate, assemble
from gingercal.dem.walls import Cylinder, Motion, Plane
from gingercal.errors import InputError
from gingercal.io.atomic import read_json, write_json
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, SceneMaterials, check_positive, run_info, scene_engine,
    sphere_world,
)
from gingercal.scenes.insertion import CylinderRegion, insert_clumps, insertion_height, pour_count

NAME = "repose"
TITLE = "Angle of repose (bottomless cylinder lifted)"

OBSERVABLES = {
    "angle_positions_deg": ("deg", "(a) mean flank angle of the outline of the settled sphere positions over the "
                                   "viewing azimuths (band of the flank fitted: see docs/scenes.md)"),
    "angle_positions_left_deg": ("deg", "(a), left flanks"),
    "angle_positions_right_deg": ("deg", "(a), right flanks"),
    "angle_image_deg": ("deg", "(b) mean of both flanks measured on the rendered front view by the same code as "
                               "gingercal repose-image"),
    "angle_image_left_deg": ("deg", "(b), left flank"),
    "angle_image_right_deg": ("deg", "(b), right flank"),
    "angle_image_lower_deg": ("deg", "(b) over the lower half of the band, both flanks (the pile's foot)"),
    "angle_image_upper_deg": ("deg", "(b) over the upper half of the band, both flanks (towards the cap)"),
    "angle_difference_deg": ("deg", "(b) - (a)"),
    "pile_height": ("m", "highest outline point above the floor, (a)"),
    "base_diameter": ("m", "mean footprint width over the views, (a)"),
    "packing_fraction_before_lift": ("1", "solid volume of the pieces / cylinder volume up to the top of the fill"),
    "time_to_rest": ("s", "simulated time from the start of the lift to rest (translational energy)"),
    "count": ("1", "pieces in the cylinder (after the strike-off at the top edge)"),
}

PRIMARY = "angle_image_deg"
MEASURED = "angle_image_deg"

#: Observables that localise a gap within one pile (``gingercal diagnose`` compares them with the photos').
PARTS = {"angle_image_left_deg": "left flank", "angle_image_right_deg": "right flank",
         "angle_image_lower_deg": "lower half of the band", "angle_image_upper_deg": "upper half of the band"}

CHECKPOINT_FORMAT = "gingercal.repose.checkpoint"

#: The scene takes every piece at once (not one per repeat) and writes its rendered piles under the run folder.
ALL_PIECES = True


@dataclass(frozen=True)
class ReposeOptions:
    """Options of the repose scene (SI units; defaults from method.md and its "Where the protocol is silent").

    Attributes
    ----------
    cylinder_diameter, cylinder_height : float, m
        Inner diameter and height of the steel cylinder (300 × 900 mm).
    lift_speed : float, m/s
        1 m/s, as the lab simulated it.
    count : int
        Pieces; 0: as many as the cylinder holds loosely poured to its top edge
        (:func:`~gingercal.scenes.insertion.pour_count` at ``pour_packing``).
    pour_packing : float
        Solid fraction assumed for "loosely poured" to size the pour (0.35: a 40-sphere ginger clump population
        settled at 0.29-0.30 in a 150 mm cylinder; a little more is poured so the strike-off has pieces to remove).
    strike_off : bool
        After the fill has settled, remove the pieces whose centre of mass is above the top edge
        (the cylinder "full to its top edge"; ``count`` then reports the pieces kept).
    insert_packing : float
        Solid fraction of the sparse insertion region the pieces fall from (0.2). Above the
        cylinder's top edge the wall is extended for the filling only (a funnel); it is lifted whole.
    scale_spread : float
        Relative SD of a random size factor per piece (0.15 for a ±15 % population; 0: none).
    settle_energy : float, J
        At rest when every piece's translational kinetic energy is below this (1e-6 J) ...
    settle_hold : float, s
        ... for this long (a constant-torque pile keeps flickering in rotation, so rotation is not judged).
    fill_time_max, pile_time_max : float, s
        Longest settling of the fill and of the pile after the lift starts.
    lift_clearance : float, m
        The lift stops once the cylinder's lower rim is this far above the highest piece.
    azimuths : int
        Views of (a), spread over [0°, 180°).
    band_low, band_high : float
        Fitted part of each flank, fractions of the pile height (0.15-0.85).
    image_width, image_height : int, px
        Rendered photo (4000 × 3000, the pile filling about half the width).
    steps_per_contact : int
        Time-step rule of the scene (20: the engine's own check; the pile is not a rebound measurement).
    sample_interval : float, s
    """

    cylinder_diameter: float = 0.300
    cylinder_height: float = 0.900
    lift_speed: float = 1.0
    count: int = 0
    pour_packing: float = 0.35
    strike_off: bool = True
    insert_packing: float = 0.2
    scale_spread: float = 0.0
    settle_energy: float = 1.0e-6
    settle_hold: float = 0.1
    fill_time_max: float = 4.0
    pile_time_max: float = 6.0
    lift_clearance: float = 0.02
    azimuths: int = 6
    band_low: float = 0.15
    band_high: float = 0.85
    image_width: int = 4000
    image_height: int = 3000
    steps_per_contact: int = 20
    sample_interval: float = 0.005

    def __post_init__(self) -> None:
        check_positive("repose scene", cylinder_diameter=self.cylinder_diameter,
                       cylinder_height=self.cylinder_height, lift_speed=self.lift_speed,
                       pour_packing=self.pour_packing, insert_packing=self.insert_packing,
                       settle_energy=self.settle_energy, settle_hold=self.settle_hold,
                       fill_time_max=self.fill_time_max, pile_time_max=self.pile_time_max,
                       lift_clearance=self.lift_clearance, sample_interval=self.sample_interval)
        for name in ("count", "azimuths", "image_width", "image_height", "steps_per_contact"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (0 if name == "count" else 1):
                raise InputError(f"repose scene: {name} must be an integer >= {0 if name == 'count' else 1}, found {v!r}")
        if not 0.0 <= self.band_low < self.band_high <= 1.0:
            raise InputError(f"repose scene: band must satisfy 0 <= band_low < band_high <= 1, found "
                             f"{self.band_low}, {self.band_high}")
        if not 0.0 <= self.scale_spread < 0.5:
            raise InputError(f"repose scene: scale_spread must be in [0, 0.5), found {self.scale_spread}")

    def impact_speed(self, fall_height: float) -> float:
        return math.sqrt(2 * 9.81 * max(fall_height, 0.01))

    def geometry(self) -> dict[str, Any]:
        return {"cylinder": f"steel, inner diameter {self.cylinder_diameter * 1e3:g} mm, height "
                            f"{self.cylinder_height * 1e3:g} mm, on a steel floor, lifted at {self.lift_speed:g} m/s",
                "fill": (f"{self.count} pieces" if self.count else
                         f"as many as the cylinder holds loosely poured (solid fraction {self.pour_packing:g}, assumed)")
                        + ", dropped from a sparse random insertion and settled",
                "observables": "(a) outline of the settled spheres over "
                               f"{self.azimuths} azimuths, (b) the rendered {self.image_width} x {self.image_height} "
                               f"front view measured like a photo; band {self.band_low:g}-{self.band_high:g} of the "
                               "pile height",
                "rest": f"every piece's translational kinetic energy < {self.settle_energy:g} J for "
                        f"{self.settle_hold:g} s"}


def _scaled(t: ClumpTemplate, s: float) -> ClumpTemplate:
    return ClumpTemplate(t.centres * s, t.radii * s, t.mass * s ** 3, t.inertia * s ** 5)


def _at_rest(sim: Simulation, energy: float) -> bool:
    a = sim.a
    return bool(np.all(0.5 * a["cmass"] * np.sum(a["cvel"] ** 2, axis=1) < energy))


def run_repeat(pieces: list[Piece], mats: SceneMaterials, options: ReposeOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None,
               out_dir: Path | None = None, checkpoint_dir: Path | None = None) -> RepeatResult:
    """Fill the cylinder, lift it, let the pile come to rest and measure its angle both ways.

    Unlike the single-piece scenes this one takes every piece (a population is mixed by number).
    ``out_dir`` receives the rendered pile (``images/pile_NNNN.png``); with ``checkpoint_dir`` the
    settled fill is checkpointed and a rerun of the same repeat continues from it.
    """
    from gingercal.imaging.measure import measure_pile
    from gingercal.imaging.options import MeasureOptions
    from gingercal.scenes.profile import repose_from_positions
    from gingercal.scenes.render import RenderOptions, render_spheres, write_render_png

    R = 0.5 * options.cylinder_diameter
    rho = mats.table.solids[PARTICLE].density
    vols = np.array([p.template.mass / rho for p in pieces])
    flags: list[str] = []
    sim: Simulation
    drv: Driver

    def settle(t_max: float, phase: str, moving: Callable[[], bool] | None = None) -> float:
        drv.phase = phase
        t0 = sim.time
        since = None
        while sim.time - t0 < t_max:
            drv.advance()
            if moving is not None and moving():
                since = None
                continue
            if _at_rest(sim, options.settle_energy):
                since = sim.time if since is None else since
                if sim.time - since >= options.settle_hold:
                    return sim.time - t0
            else:
                since = None
        flags.append(f"{phase}: not at rest after {t_max:g} s (translational energy)")
        return math.nan

    ck = Path(checkpoint_dir) / f"repeat_{repeat:04d}_filled" if checkpoint_dir is not None else None
    if ck is not None and ck.with_suffix(".json").exists():
        # the fill of this repeat was finished by an interrupted run with the same inputs: go on from there
        side = read_json(ck.with_suffix(".json"), expected_format=CHECKPOINT_FORMAT)
        sim = Simulation.load_checkpoint(ck.with_suffix(".npz"))
        drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
        kept_t, kept_s = np.array(side["template"], dtype=np.int64), np.array(side["scale"])
        count, fill_time, ins_summary = int(side["poured"]), float(side["fill_time"]), side["insertion"]
        flags += list(side["flags"]) + ["resumed from the checkpoint after the fill"]
    else:
        mean_vol = float(vols.mean()) * (1.0 + 3.0 * options.scale_spread ** 2)
        count = options.count or pour_count(R, options.cylinder_height, mean_vol, options.pour_packing)
        h_ins = max(insertion_height(count, mean_vol, R, options.insert_packing), options.cylinder_height)
        seed = int(rng.integers(2 ** 31))
        shapes = [(p.template.centres, p.template.radii) for p in pieces]
        for attempt in range(4):
            # random sequential addition jams unpredictably in a narrow cylinder: a taller region then
            try:
                ins = insert_clumps(CylinderRegion(R, 0.0, h_ins), shapes, count=count,
                                    scale_spread=options.scale_spread, seed=seed + attempt)
                break
            except InputError:
                if attempt == 3:
                    raise
                h_ins *= 1.5
        templates = [_scaled(pieces[k].template, sc) for k, sc in zip(ins.template, ins.scale)]
        state = assemble(templates, np.arange(count), ins.positions, ins.quaternions, material=PARTICLE)
        wall_len = h_ins + 0.05
        floor = Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=mats.steel)
        cyl = Cylinder((0.0, 0.0, 0.5 * wall_len), (0.0, 0.0, 1.0), R, wall_len,
                       material=mats.steel if mats.cylinder is None else mats.cylinder,
                       motion=Motion(pivot=(0.0, 0.0, 0.5 * wall_len)))
        settings = scene_engine(engine, mats.table, pieces, mats.steel, options.impact_speed(h_ins),
                                options.steps_per_contact)
        # serial unless asked: on this project's shared 2-core machine the parallel kernels ran a
        # 14 600-sphere fill at 25 steps/s against 250-350 serial (oversubscribed threads wait on each other)
        settings = dataclasses.replace(settings, parallel=bool(engine.parallel))
        sim = Simulation(state, mats.table, [floor, cyl], settings)
        drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
        settle(options.fill_time_max, "filling")
        fill_time = sim.time
        kept = np.arange(count)
        if options.strike_off:
            # "full to its top edge": the pieces whose centre of mass lies above the edge are struck off
            st = sim.state()
            kept = np.flatnonzero(st.pos[:, 2] < options.cylinder_height)
            if kept.size < count:
                sim = Simulation(st.take(kept), mats.table, [floor, cyl], settings)
                drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
                settle(min(options.fill_time_max, 1.0), "struck off")
        kept_t, kept_s, ins_summary = ins.template[kept], ins.scale[kept], ins.summary()
        if ck is not None:
            sim.save_checkpoint(ck.with_suffix(".npz"))
            write_json(ck.with_suffix(".json"), {  # written last: its presence means the checkpoint is complete
                "format": CHECKPOINT_FORMAT, "format_version": 1, "template": kept_t, "scale": kept_s,
                "poured": count, "fill_time": fill_time, "insertion": ins_summary, "flags": flags})
    x, r = sphere_world(sim)
    top = float(np.max(x[:, 2] + r))
    packing = float(np.sum(vols[kept_t] * kept_s ** 3)) / (math.pi * R * R * top)
    if top > options.cylinder_height + 0.5 * options.cylinder_diameter:
        flags.append(f"the settled fill ({top * 1e3:.0f} mm) is well above the cylinder's top edge")
    sim.set_wall_motion(1, velocity=(0.0, 0.0, options.lift_speed))
    lift_start = sim.time

    def lifting() -> bool:
        rim = (sim.time - lift_start) * options.lift_speed
        if rim < 0:
            return True
        xs, rs = sphere_world(sim)
        if rim > float(np.max(xs[:, 2] + rs)) + options.lift_clearance:
            sim.set_wall_motion(1, velocity=(0.0, 0.0, 0.0))
            return False
        return bool(np.any(sim.a["body_vel"][1] != 0.0))

    t_rest = settle(options.pile_time_max, "pile", lifting)
    x, r = sphere_world(sim)
    obs = {k: math.nan for k in OBSERVABLES}
    obs.update({"pile_height": float(np.max(x[:, 2] + r)), "packing_fraction_before_lift": packing,
                "time_to_rest": t_rest, "count": float(kept_t.size)})
    fit_a: dict = {}
    a = None
    try:
        a = repose_from_positions(x, r, 0.0,
                                  azimuths_deg=tuple(180.0 * k / options.azimuths for k in range(options.azimuths)),
                                  band=(options.band_low, options.band_high))
        obs.update({"angle_positions_deg": a.mean_deg, "angle_positions_left_deg": a.left_mean_deg,
                    "angle_positions_right_deg": a.right_mean_deg, "pile_height": a.height,
                    "base_diameter": a.base_width})
        fit_a = a.as_dict()
    except InputError as exc:
        # a pile spread (nearly) flat has no flank to fit: an angle near zero, not a failure of the run
        flags.append(f"positions: no flank to fit ({exc})")
    view = render_spheres(x, r, 0.0, RenderOptions(width=options.image_width, height=options.image_height))
    m = None
    try:
        m = measure_pile(view.image, MeasureOptions(band=(options.band_low, options.band_high),
                                                    px_per_mm=view.px_per_mm), name=f"repeat {repeat} render",
                         keep_outline=out_dir is not None)
        obs.update({"angle_image_deg": m.mean_deg, "angle_image_left_deg": m.left.angle_deg,
                    "angle_image_right_deg": m.right.angle_deg,
                    "angle_image_lower_deg": m.half_deg("lower"), "angle_image_upper_deg": m.half_deg("upper"),
                    "angle_difference_deg": m.mean_deg - obs["angle_positions_deg"]})
    except InputError as exc:
        flags.append(f"rendered view not measurable: {exc}")
    if out_dir is not None:
        write_render_png(Path(out_dir) / "images" / f"pile_{repeat:04d}.png", view)
        _write_overlays(Path(out_dir) / "images", repeat, view, m, a if fit_a else None, (options.band_low,
                                                                                           options.band_high))
    info = run_info(sim, drv) | {"fill_time": fill_time, "poured": count, "time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt,
                                 "insertion": ins_summary, "px_per_mm": view.px_per_mm,
                                 "n_spheres": int(r.shape[0]), "positions_fit": fit_a}
    name = pieces[0].name if len(pieces) == 1 else f"population of {len(pieces)}"
    return RepeatResult(repeat, name, obs, tuple(flags), (), info)


def _write_overlays(folder: Path, repeat: int, view: Any, m: Any, a: Any, band: tuple[float, float]) -> None:
    """``overlay_NNNN.png``: (b), the repose-image overlay of the render's measurement; ``profile_NNNN.png``:
    (a), the settled-position outline of the render's azimuth (0) and its flank fits drawn on the render."""
    from gingercal.imaging.overlay import draw_overlay, write_overlay
    from gingercal.scenes.render import draw_profile_overlay

    if m is not None:
        write_overlay(folder / f"overlay_{repeat:04d}.png",
                      draw_overlay(view.image, m, title=f"repeat {repeat}: (b) the rendered pile measured like a photo"))
    if a is not None:
        p = a.profiles[0]  # azimuth 0, the rendered view; its centre is the render's (both the r^3-weighted mean)
        fits = [f for f in a.flanks if f.azimuth_deg == p.azimuth_deg]
        write_overlay(folder / f"profile_{repeat:04d}.png", draw_profile_overlay(
            view, p.x, p.h, fits, band, a.height,
            title=f"repeat {repeat}: (a) outline of the settled sphere positions, azimuth {p.azimuth_deg:g} deg",
            lines=[f"all {len(a.azimuths_deg)} views: mean {a.mean_deg:.2f} deg (left {a.left_mean_deg:.2f}, right "
                   f"{a.right_mean_deg:.2f}); band {band[0]:.2f}-{band[1]:.2f} of height {a.height * 1e3:.1f} mm"]))
