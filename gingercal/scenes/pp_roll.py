"""The particle-particle rolling-friction test as a simulation: down a 45° ginger-covered incline and off its end."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gingercal.bench.formulas import G_ACCEL, rolling_friction_plate_exit
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import assemble
from gingercal.dem.walls import Plane
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, RestDetector, SceneMaterials, check_choice, check_positive,
    lying_orientation, place_touching, run_info, scene_engine, world_offsets,
)
from gingercal.scenes.bed import (
    BED_KINDS, PlateFrame, Rect, bed_options, bed_walls, build_bed, check_particle_pair, first_contact, touching,
)
from gingercal.scenes.flight import ContactEpisodes, landing_from, sample

NAME = "pp-roll"
TITLE = "Particle-particle rolling friction (incline, plate exit, landing)"

#: The incline angle of the corrected formula (its ballistic fall assumes a 45° exit).
INCLINE_DEG = 45.0

OBSERVABLES = {
    "landing_distance": ("m", "Z3: horizontal distance from the plate end to the first landing point on the floor"),
    "apparent_rolling_friction": ("1", "corrected formula mu_r = 1 - Z3^2 / (2 D (Q - Z3)) "
                                       "(gingercal.bench.formulas.rolling_friction_plate_exit)"),
    "exit_speed": ("m/s", "speed of the centre of mass when the piece left the bed"),
    "exit_angle_deg": ("deg", "angle of that velocity below the horizontal"),
    "exit_rolling_friction": ("1", "1 - v_exit^2 / (2 g D): the formula's energy balance on the simulated exit speed "
                                   "(what mu_r would be if the exit were exactly the formula's)"),
    "lateral_offset": ("m", "sideways (y) position of the landing point"),
    "time_to_exit": ("s", "simulated time from release to leaving the bed"),
}

PRIMARY = "apparent_rolling_friction"
MEASURED = "landing_distance"


@dataclass(frozen=True)
class PpRollOptions:
    """Options of the pp-roll scene (SI units; defaults from method.md and its "Where the protocol is silent").

    Attributes
    ----------
    release_height : float, m
        D = 200 mm: height of the piece's contact point with the bed at release above the plate end.
    plate_height : float, m
        Q = 300 mm (not stated by the lab): height of the plate end above the floor.
    plate_length, plate_width : float, m
        The incline plate (600 mm along the slope from its end, 300 mm wide).
    long_axis : {"across", "downhill"}
        The piece's long axis across the slope (default: a rhizome rolls about it) or along it.
    tilt_sd_deg : float, deg
    aim_radius : float, m
        The release point is uniformly random in a disc of this radius (in the plate) about its
        nominal place on the centre line.
    gap : float, m
        Initial clearance between the piece and the bed.
    bed, bed_halves, bed_yaw, bed_spacing, bed_stagger, bed_sphere_radius, bed_lattice_pitch
        The bed of fixed pieces (:class:`gingercal.scenes.bed.BedOptions`).
    max_time : float, s
    rest_energy : float, J ; rest_hold : float, s
        A piece whose kinetic energies stay below ``rest_energy`` for ``rest_hold`` has stopped on
        the incline: no landing (NaN, flagged).
    sample_interval : float, s
    """

    release_height: float = 0.200
    plate_height: float = 0.300
    plate_length: float = 0.600
    plate_width: float = 0.300
    long_axis: str = "across"
    tilt_sd_deg: float = 3.0
    aim_radius: float = 0.010
    gap: float = 0.0002
    bed: str = "halves"
    bed_halves: str = "both"
    bed_yaw: str = "aligned"
    bed_spacing: float = 0.0
    bed_stagger: float = 0.5
    bed_sphere_radius: float = 0.004
    bed_lattice_pitch: float = 0.008
    max_time: float = 5.0
    rest_energy: float = 1.0e-5
    rest_hold: float = 0.05
    sample_interval: float = 2.0e-4

    def __post_init__(self) -> None:
        check_positive("pp-roll scene", release_height=self.release_height, plate_height=self.plate_height,
                       plate_length=self.plate_length, plate_width=self.plate_width, max_time=self.max_time,
                       rest_energy=self.rest_energy, rest_hold=self.rest_hold, sample_interval=self.sample_interval)
        check_choice("pp-roll scene", "long_axis", self.long_axis, ("across", "downhill"))
        check_choice("pp-roll scene", "bed", self.bed, BED_KINDS)
        if self.slope_distance >= self.plate_length:
            raise InputError(f"pp-roll scene: the release point ({self.slope_distance * 1e3:.0f} mm up the slope) is "
                             f"beyond the plate ({self.plate_length * 1e3:g} mm)")
        if not (math.isfinite(self.tilt_sd_deg) and self.tilt_sd_deg >= 0) or not (0 <= self.gap < 0.05) \
                or not (0 <= self.aim_radius < 0.1):
            raise InputError("pp-roll scene: tilt_sd_deg must be >= 0, gap in [0, 0.05) m and aim_radius in [0, 0.1) m")
        bed_options(self)

    @property
    def slope_distance(self) -> float:
        """D / sin 45°: distance of the release point from the plate end along the slope, m."""
        return self.release_height / math.sin(math.radians(INCLINE_DEG))

    def impact_speed(self) -> float:
        return math.sqrt(2.0 * G_ACCEL * self.release_height)

    def geometry(self) -> dict[str, Any]:
        return {"incline": f"{INCLINE_DEG:g} deg plate {self.plate_length * 1e3:g} x {self.plate_width * 1e3:g} mm, "
                           f"its lower end {self.plate_height * 1e3:g} mm above a steel floor (Q), steel under the bed",
                "bed": bed_options(self).describe() + "; material: the particle's own (the particle-particle pair); "
                       "trimmed at the plate's edges",
                "plate_end": "the lower edge of the bed's reference surface (the plate surface raised by the bed's "
                             "thickness): heights D and Q and the distance Z3 are measured from it",
                "release": f"from rest, touching the bed {self.release_height * 1e3:g} mm (D) above the plate end",
                "orientation": f"long axis {self.long_axis}, uniform roll about it, tilts SD {self.tilt_sd_deg:g} deg",
                "distance": "Z3 from the plate end to the first landing point (the piece's lowest point touching "
                            "the floor), horizontally along the slope's direction",
                "convention": "the corrected formula neglects the rotational energy of the piece; the simulated test "
                              "applies the same formula to simulated landings, so the convention cancels in "
                              "calibration"}


def run_repeat(piece: Piece, mats: SceneMaterials, options: PpRollOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None) -> RepeatResult:
    """Release one piece on the bed-covered incline and measure where it lands beyond the plate end.

    Returns
    -------
    RepeatResult
        Observables of :data:`OBSERVABLES`; ``info`` has ``plate_end`` (world point on the centre line),
        ``release_contact``, ``separation`` (time, com, velocity, omega when it left the bed for the
        last time) and ``landing`` (time, point).
    """
    check_particle_pair(mats, "pp-roll scene")
    settings = scene_engine(engine, mats.table, [piece], PARTICLE, options.impact_speed())
    a = math.radians(INCLINE_DEG)
    down = np.array([math.cos(a), 0.0, -math.sin(a)])
    n = np.array([math.sin(a), 0.0, math.cos(a)])
    L, hw = options.plate_length, 0.5 * options.plate_width
    # plate frame: origin at the plate end's centre on the plate surface, world (0, 0, Q - thickness / cos a)
    axis = np.array([0.0, 1.0, 0.0]) if options.long_axis == "across" else down
    q = lying_orientation(rng, axis, n, options.tilt_sd_deg)
    bed = build_bed(piece.template, (0.5 * L, hw), bed_options(options), rng)
    # the plate end E is the lower edge of the bed's reference surface; it lies Q above the floor z = 0
    end = np.array([0.0, 0.0, options.plate_height])
    end_surface = end - bed.thickness * n
    centre = end_surface - 0.5 * L * down
    pframe = PlateFrame(centre, down, np.array([0.0, 1.0, 0.0]), n)
    walls = bed_walls(bed, pframe, (0.5 * L, hw), mats.steel)
    bed_c = walls[1].centres if len(walls) > 1 else np.zeros((0, 3))
    bed_r = walls[1].radii if len(walls) > 1 else np.zeros(0)
    plate = Rect(pframe, (0.5 * L, hw))
    radii = piece.template.radii
    off = world_offsets(piece.template, q)
    ang, rad = rng.uniform(0.0, 2.0 * math.pi), options.aim_radius * math.sqrt(rng.uniform())
    along = options.slope_distance + rad * math.cos(ang)
    side = rad * math.sin(ang)
    # place the piece touching the bed with its contact point D above E (a few passes: the bed is lumpy)
    best = None
    for _ in range(12):
        target = end - along * down + np.array([0.0, side, 0.0])
        start = place_touching(piece.template, q, target, n, 0.05)
        s, contact = first_contact(start + off, radii, bed_c, bed_r, -n, plate)
        if not math.isfinite(s):
            raise InputError("pp-roll scene: the piece does not touch the bed at its release point")
        err = (contact[2] - end[2]) - options.release_height
        if best is None or abs(err) < abs(best[0]):
            best = (err, start, s, contact)
        if abs(err) < 1e-5:
            break
        along -= err / math.sin(a)
    err, start, s, contact = best
    pos = start - (s - options.gap) * n
    floor = Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), material=mats.steel)
    state = assemble([piece.template], [0], pos[None, :], q[None, :], material=PARTICLE)
    sim = Simulation(state, mats.table, walls + [floor], settings)
    drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
    flags: list[str] = []
    track = ContactEpisodes(gap_time=math.inf)
    prev = sample(sim)
    landing = None
    rest = RestDetector(options.rest_energy, options.rest_hold)
    stopped = False
    drv.phase = "rolling"
    while sim.time < options.max_time:
        drv.advance()
        cur = sample(sim)
        x = cur.spheres
        track.update(cur, touching(x, radii, bed_c, bed_r, plate))
        if track.airborne and (cur.com - end) @ down > 0:
            drv.phase = "flight"
        if float(np.min(x[:, 2] - radii)) <= 0.0:
            t, p = landing_from(prev, radii, 0.0)
            landing = (prev.time + t, p)
            break
        if abs(cur.com[1]) > hw + 0.2:
            break
        if rest.update(sim):
            stopped = True
            break
        prev = cur
    sep = track.separation
    if landing is None:
        if stopped:
            flags.append("stopped on the incline")
        elif sim.time >= options.max_time:
            flags.append(f"not landed after {options.max_time:g} s")
        else:
            flags.append("left the plate over its side")
    if sep is not None and landing is not None and (sep.com - end) @ down < -0.05:
        flags.append("left the bed more than 50 mm before the plate end")
    Z = math.nan
    lat = math.nan
    if landing is not None and sep is not None:
        Z = float(landing[1][0] - end[0])
        lat = float(landing[1][1])
        if Z <= 0:
            flags.append("landed behind the plate end")
    mu = float(rolling_friction_plate_exit(Z, options.release_height, options.plate_height))
    if math.isfinite(Z) and Z >= options.plate_height:
        flags.append("Z3 >= Q: the formula does not apply")
    if sep is not None and landing is not None:
        v = sep.velocity
        speed = float(np.linalg.norm(v))
        exit_angle = math.degrees(math.atan2(-v[2], math.hypot(v[0], v[1])))
        mu_exit = 1.0 - speed ** 2 / (2.0 * G_ACCEL * options.release_height)
        t_exit = sep.time
    else:
        speed = exit_angle = mu_exit = t_exit = math.nan
    obs = {
        "landing_distance": Z,
        "apparent_rolling_friction": mu,
        "exit_speed": speed,
        "exit_angle_deg": exit_angle,
        "exit_rolling_friction": mu_exit,
        "lateral_offset": lat,
        "time_to_exit": t_exit,
    }
    info = run_info(sim, drv) | {
        "time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt, "plate_end": end.tolist(),
        "release_contact": contact.tolist(), "release_com": pos.tolist(),
        "release_height_actual": float(contact[2] - end[2]), "final_com": sim.a["cpos"][0].tolist(),
        "separation": sep.to_json() if sep is not None else None,
        "landing": None if landing is None else {"time": landing[0], "point": landing[1].tolist()},
        "bed_spheres": bed.n_spheres, "bed_tiles": bed.tiles, "bed_thickness": bed.thickness,
    }
    return RepeatResult(repeat, piece.name, obs, tuple(flags), tuple(float(v) for v in q), info)
