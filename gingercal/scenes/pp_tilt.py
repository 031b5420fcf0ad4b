"""The particle-particle sliding-friction test as a simulation: the tilt scene on a plate under fixed ginger halves."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import assemble
from gingercal.dem.walls import Motion
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, RestDetector, SceneMaterials, check_choice, check_positive,
    lying_orientation, run_info, scene_engine, world_offsets,
)
from gingercal.scenes.bed import (
    BED_KINDS, PlateFrame, Rect, bed_options, bed_walls, build_bed, check_particle_pair, first_contact,
)
from gingercal.scenes.tilt import OBSERVABLES as _TILT_OBSERVABLES
from gingercal.scenes.tilt import tilt_to_onset

NAME = "pp-tilt"
TITLE = "Particle-particle sliding friction (tilting ginger surface)"

OBSERVABLES = dict(_TILT_OBSERVABLES)
OBSERVABLES["settle_time"] = ("s", "simulated time the piece took to come to rest on the flat bed")

PRIMARY = "apparent_sliding_friction"
MEASURED = "critical_angle_deg"


@dataclass(frozen=True)
class PpTiltOptions:
    """Options of the pp-tilt scene: those of :class:`gingercal.scenes.tilt.TiltOptions` and the bed's.

    Attributes
    ----------
    tilt_rate_deg_s, plate_length, plate_width, long_axis, tilt_sd_deg, slide_threshold, onset_fraction,
    quiet_speed, max_run_rotation_deg, max_angle_deg, settle_time_max, gap, rest_energy, rest_hold,
    sample_interval
        As the tilt scene (the plate is 600 × 300 mm, tilted at 1°/s; the onset is the sliding run
        extrapolated back to zero displacement).
    orientation : {"lying", "fixed"}
        ``lying``: long axis ``long_axis`` ("axes parallel" to the bed's halves by default), uniform
        roll about it, tilts of SD ``tilt_sd_deg``; ``fixed``: the clump's body frame.
    aim_radius : float, m
        The piece's centre of mass is set down over a point uniformly random in a disc of this
        radius about the plate centre (where it rests on the bed differs from repeat to repeat).
    bed, bed_halves, bed_yaw, bed_spacing, bed_stagger, bed_sphere_radius, bed_lattice_pitch
        The bed of fixed pieces on the plate (:class:`gingercal.scenes.bed.BedOptions`); it turns
        with the plate.
    """

    tilt_rate_deg_s: float = 1.0
    plate_length: float = 0.600
    plate_width: float = 0.300
    long_axis: str = "downhill"
    orientation: str = "lying"
    tilt_sd_deg: float = 3.0
    aim_radius: float = 0.010
    slide_threshold: float = 0.005
    onset_fraction: float = 0.125
    quiet_speed: float = 0.001
    max_run_rotation_deg: float = 10.0
    max_angle_deg: float = 80.0
    settle_time_max: float = 2.0
    gap: float = 0.0005
    rest_energy: float = 1.0e-6
    rest_hold: float = 0.05
    bed: str = "halves"
    bed_halves: str = "both"
    bed_yaw: str = "aligned"
    bed_spacing: float = 0.0
    bed_stagger: float = 0.5
    bed_sphere_radius: float = 0.004
    bed_lattice_pitch: float = 0.008
    sample_interval: float = 0.002

    def __post_init__(self) -> None:
        check_positive("pp-tilt scene", quiet_speed=self.quiet_speed, max_run_rotation_deg=self.max_run_rotation_deg,
                       tilt_rate_deg_s=self.tilt_rate_deg_s, plate_length=self.plate_length,
                       plate_width=self.plate_width, slide_threshold=self.slide_threshold,
                       max_angle_deg=self.max_angle_deg, settle_time_max=self.settle_time_max,
                       rest_energy=self.rest_energy, rest_hold=self.rest_hold, sample_interval=self.sample_interval)
        check_choice("pp-tilt scene", "long_axis", self.long_axis, ("downhill", "across"))
        check_choice("pp-tilt scene", "orientation", self.orientation, ("lying", "fixed"))
        check_choice("pp-tilt scene", "bed", self.bed, BED_KINDS)
        if not 0.0 < self.onset_fraction < 1.0:
            raise InputError(f"pp-tilt scene: onset_fraction must be in (0, 1), found {self.onset_fraction!r}")
        if not (math.isfinite(self.tilt_sd_deg) and self.tilt_sd_deg >= 0) or not (0 <= self.gap < 0.05) \
                or not (0 <= self.aim_radius < 0.1):
            raise InputError("pp-tilt scene: tilt_sd_deg must be >= 0, gap in [0, 0.05) m and aim_radius in [0, 0.1) m")
        if self.max_angle_deg >= 90.0:
            raise InputError(f"pp-tilt scene: max_angle_deg must be < 90, found {self.max_angle_deg}")
        bed_options(self)

    def impact_speed(self) -> float:
        return max(math.sqrt(2 * 9.81 * self.gap), 0.1)

    def geometry(self) -> dict[str, Any]:
        return {"plate": f"steel plate {self.plate_length * 1e3:g} x {self.plate_width * 1e3:g} mm covered by the bed, "
                         f"both rotated about the plate's centre line (y) at {self.tilt_rate_deg_s:g} deg/s after the "
                         "piece has settled",
                "bed": bed_options(self).describe() + "; material: the particle's own (the particle-particle pair)",
                "orientation": (f"long axis {self.long_axis}, uniform roll about it, tilts SD {self.tilt_sd_deg:g} deg"
                                if self.orientation == "lying" else "clump body frame"),
                "placement": f"set down on the bed within {self.aim_radius * 1e3:g} mm of the plate centre",
                "onset": f"downhill displacement on the plate >= {self.slide_threshold * 1e3:g} mm, extrapolated "
                         "back to its start (the tilt scene's rule)"}


def run_repeat(piece: Piece, mats: SceneMaterials, options: PpTiltOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None) -> RepeatResult:
    """Settle one piece on the flat bed, tilt plate and bed together, and find the angle at which it slides."""
    check_particle_pair(mats, "pp-tilt scene")
    settings = scene_engine(engine, mats.table, [piece], PARTICLE, options.impact_speed())
    up = np.array([0.0, 0, 1.0])
    if options.orientation == "lying":
        axis = np.array([1.0, 0, 0]) if options.long_axis == "downhill" else np.array([0.0, 1.0, 0])
        q = lying_orientation(rng, axis, up, options.tilt_sd_deg)
    else:
        q = np.array([1.0, 0, 0, 0])
    half = (0.5 * options.plate_length, 0.5 * options.plate_width)
    frame = PlateFrame(np.zeros(3), np.array([1.0, 0, 0]), np.array([0.0, 1.0, 0]), up)
    bed = build_bed(piece.template, half, bed_options(options), rng)
    # plate and bed are two wall bodies on the same pivot; tilt_to_onset turns both
    walls = bed_walls(bed, frame, half, mats.steel, Motion(pivot=(0.0, 0.0, 0.0)))
    bed_c = walls[1].centres if len(walls) > 1 else np.zeros((0, 3))
    bed_r = walls[1].radii if len(walls) > 1 else np.zeros(0)
    ang, rad = rng.uniform(0.0, 2.0 * math.pi), options.aim_radius * math.sqrt(rng.uniform())
    off = world_offsets(piece.template, q)
    # the centre of mass straight above the chosen point, then lowered onto the bed
    reach = float(np.max(np.linalg.norm(off, axis=1) + piece.template.radii))
    start = np.array([rad * math.cos(ang), rad * math.sin(ang), bed.thickness + reach + 0.05])
    s, contact = first_contact(start + off, piece.template.radii, bed_c, bed_r, -up, Rect(frame, half))
    if not math.isfinite(s):  # pragma: no cover - the plate is under the piece
        raise InputError("pp-tilt scene: the piece does not come down on the bed")
    pos = start - (s - options.gap) * up
    state = assemble([piece.template], [0], pos[None, :], q[None, :], material=PARTICLE)
    sim = Simulation(state, mats.table, walls, settings)
    drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
    flags: list[str] = []
    rest = RestDetector(options.rest_energy, options.rest_hold)
    drv.phase = "settling"
    while not rest.update(sim):
        if sim.time >= options.settle_time_max:
            flags.append(f"not at rest after {options.settle_time_max:g} s of settling; tilted anyway")
            break
        drv.advance()
    settle_time = sim.time
    crit, thr, rot = tilt_to_onset(sim, drv, options, flags, bodies=tuple(range(len(walls))))
    obs = {
        "critical_angle_deg": math.degrees(crit),
        "threshold_angle_deg": math.degrees(thr),
        "apparent_sliding_friction": math.tan(crit) if math.isfinite(crit) else math.nan,
        "rotation_before_onset_deg": rot,
        "settle_time": settle_time,
    }
    info = run_info(sim, drv) | {"time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt,
                                 "rest_contact": contact.tolist(), "bed_spheres": bed.n_spheres,
                                 "bed_tiles": bed.tiles, "bed_thickness": bed.thickness}
    return RepeatResult(repeat, piece.name, obs, tuple(flags), tuple(float(v) for v in q), info)
