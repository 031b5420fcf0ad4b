"""The two-incline particle-particle restitution test as a simulation: landings Z1, Z2 after a strike on ginger."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gingercal.bench.formulas import G_ACCEL, restitution_two_incline, two_incline_rebound_velocity
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import assemble
from gingercal.dem.walls import Plane
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, SceneMaterials, check_choice, check_positive,
    lying_orientation, random_orientation, run_info, scene_engine, world_offsets,
)
from gingercal.scenes.bed import (
    BED_KINDS, PlateFrame, Rect, bed_options, bed_walls, build_bed, check_particle_pair, first_contact, touching,
)
from gingercal.scenes.flight import ContactEpisodes, landing_from, sample

NAME = "two-incline"
TITLE = "Particle-particle restitution (two inclines)"

#: The incline angle of the lab's formula (it is built into it: cos(45° + arctan(V_y/V_x))).
INCLINE_DEG = 45.0

OBSERVABLES = {
    "landing_distance_1": ("m", "Z1: horizontal distance from the impact point to the first landing point on the "
                                "floor H1 below it"),
    "landing_distance_2": ("m", "Z2: the same for the floor H2 below the impact point"),
    "apparent_restitution": ("1", "the lab's two-incline formula on (Z1, Z2) with K, H1, H2 "
                                  "(gingercal.bench.formulas.restitution_two_incline); NaN (flagged) outside (0, 1], "
                                  "a row the bench refuses"),
    "formula_vx": ("m/s", "V_x the formula infers from (Z1, Z2)"),
    "formula_vy": ("m/s", "V_y (downward) the formula infers from (Z1, Z2)"),
    "rebound_speed": ("m/s", "speed of the centre of mass when the piece left the bed (post-impact velocity)"),
    "rebound_vx": ("m/s", "horizontal speed of the centre of mass when it left the bed"),
    "rebound_vy": ("m/s", "downward vertical velocity of the centre of mass when it left the bed"),
    "restitution_normal_com": ("1", "normal (to the 45-degree incline) velocity of the centre of mass after the "
                                    "impact over before it"),
    "impact_speed": ("m/s", "speed of the centre of mass at the first contact (sqrt(2 g K) by construction)"),
    "lateral_offset_1": ("m", "sideways (y) distance of the first landing point from the impact point"),
}

PRIMARY = "apparent_restitution"
MEASURED = "landing_distance_1"


@dataclass(frozen=True)
class TwoInclineOptions:
    """Options of the two-incline scene (SI units; defaults from method.md and its "Where the protocol is silent").

    Attributes
    ----------
    drop_height : float, m
        K = 200 mm: the piece falls this far, from rest, to its first contact with the bed.
    impact_height_1, impact_height_2 : float, m
        H1 = 200 mm and H2 = 500 mm: heights of the impact point above the floor in the two set-ups.
    orientation : {"random", "lying", "fixed"}
        As the drop scene: uniform on SO(3) (the bench leaves it free), long axis horizontal with a
        random roll and tilts of SD ``tilt_sd_deg``, or the clump's body frame.
    tilt_sd_deg : float, deg
    aim_radius : float, m
        The piece is aimed at a point uniformly random in a horizontal disc of this radius about
        the nominal impact point (a hand drop; the bed under it differs from repeat to repeat).
    plate_above, plate_below : float, m
        Length of the incline from the nominal impact point up and down the slope (250 and 50 mm:
        short below, so the rebounding piece clears the incline, as the lab's must).
    plate_width : float, m
    bed, bed_halves, bed_yaw, bed_spacing, bed_stagger, bed_sphere_radius, bed_lattice_pitch
        The bed of fixed pieces on the incline (:class:`gingercal.scenes.bed.BedOptions`: ``bed`` is
        its kind, ``halves`` by default).
    max_flight_time : float, s
        Longest simulated time after the impact before giving up on the landings.
    sample_interval : float, s
        Simulated time between observations (contact tests, separation; the landings are
        extrapolated exactly from the last free-flight sample).
    """

    drop_height: float = 0.200
    impact_height_1: float = 0.200
    impact_height_2: float = 0.500
    orientation: str = "random"
    tilt_sd_deg: float = 3.0
    aim_radius: float = 0.010
    plate_above: float = 0.250
    plate_below: float = 0.050
    plate_width: float = 0.300
    bed: str = "halves"
    bed_halves: str = "both"
    bed_yaw: str = "aligned"
    bed_spacing: float = 0.0
    bed_stagger: float = 0.5
    bed_sphere_radius: float = 0.004
    bed_lattice_pitch: float = 0.008
    max_flight_time: float = 2.0
    sample_interval: float = 2.0e-4

    def __post_init__(self) -> None:
        check_positive("two-incline scene", drop_height=self.drop_height, impact_height_1=self.impact_height_1,
                       impact_height_2=self.impact_height_2, plate_above=self.plate_above,
                       plate_below=self.plate_below, plate_width=self.plate_width,
                       max_flight_time=self.max_flight_time, sample_interval=self.sample_interval)
        check_choice("two-incline scene", "orientation", self.orientation, ("random", "lying", "fixed"))
        check_choice("two-incline scene", "bed", self.bed, BED_KINDS)
        if self.impact_height_1 == self.impact_height_2:
            raise InputError("two-incline scene: impact_height_1 and impact_height_2 are equal; the formula needs two "
                             "different heights")
        if not (math.isfinite(self.tilt_sd_deg) and self.tilt_sd_deg >= 0) or not (0 <= self.aim_radius < 0.1):
            raise InputError("two-incline scene: tilt_sd_deg must be >= 0 and aim_radius in [0, 0.1) m")
        bed_options(self)  # checks the bed fields

    def impact_speed(self) -> float:
        return math.sqrt(2.0 * G_ACCEL * self.drop_height)

    def geometry(self) -> dict[str, Any]:
        return {"incline": f"{INCLINE_DEG:g} deg plate, {self.plate_above * 1e3:g} mm up and "
                           f"{self.plate_below * 1e3:g} mm down the slope from the impact point, "
                           f"{self.plate_width * 1e3:g} mm wide, steel under the bed",
                "bed": bed_options(self).describe() + "; material: the particle's own (the particle-particle pair)",
                "release": f"from rest, {self.drop_height * 1e3:g} mm above its first contact with the bed (K), aimed "
                           f"within {self.aim_radius * 1e3:g} mm of the impact point",
                "floors": f"H1 {self.impact_height_1 * 1e3:g} mm and H2 {self.impact_height_2 * 1e3:g} mm below the "
                          "actual first contact point; one run gives both landings (the flight is the same until "
                          "the first landing, so the higher floor is a level the piece's lowest point crosses, the "
                          "lower one a steel plane)",
                "orientation": {"random": "uniform random on SO(3)",
                                "lying": f"long axis horizontal, uniform roll about it, tilts SD "
                                         f"{self.tilt_sd_deg:g} deg",
                                "fixed": "clump body frame"}[self.orientation],
                "distances": "Z from the first contact point to the first landing point (the piece's lowest point "
                             "touching the floor), horizontally"}


def incline_frame() -> PlateFrame:
    """The incline's plate frame: origin at the nominal impact point on the plate surface (world origin), x downhill."""
    a = math.radians(INCLINE_DEG)
    return PlateFrame.of(np.zeros(3), np.array([math.cos(a), 0.0, -math.sin(a)]),
                         np.array([math.sin(a), 0.0, math.cos(a)]))


def run_repeat(piece: Piece, mats: SceneMaterials, options: TwoInclineOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None) -> RepeatResult:
    """Drop one piece on the bed-covered incline and measure where it lands from both heights.

    Returns
    -------
    RepeatResult
        Observables of :data:`OBSERVABLES`; ``info`` has ``impact_point``, ``separation`` (time, com,
        velocity, omega of the piece when it left the bed), ``landing_1`` / ``landing_2`` (time, point).
    """
    check_particle_pair(mats, "two-incline scene")
    settings = scene_engine(engine, mats.table, [piece], PARTICLE, 1.1 * options.impact_speed())
    if options.orientation == "random":
        q = random_orientation(rng)
    elif options.orientation == "lying":
        q = lying_orientation(rng, np.array([0.0, 1.0, 0]), np.array([0.0, 0, 1.0]), options.tilt_sd_deg)
    else:
        q = np.array([1.0, 0, 0, 0])
    frame = incline_frame()
    # the plate rectangle in the plate frame, centred between its up-slope and down-slope ends
    half = (0.5 * (options.plate_above + options.plate_below), 0.5 * options.plate_width)
    centre_x = 0.5 * (options.plate_below - options.plate_above)
    pframe = PlateFrame(frame.origin + centre_x * frame.e1, frame.e1, frame.e2, frame.normal)
    bed = build_bed(piece.template, half, bed_options(options), rng)
    walls = bed_walls(bed, pframe, half, mats.steel)
    bed_c = walls[1].centres if len(walls) > 1 else np.zeros((0, 3))
    bed_r = walls[1].radii if len(walls) > 1 else np.zeros(0)
    plate = Rect(pframe, half)
    # aim: the lowest point straight above a point near the nominal impact point on the bed's surface
    ang, rad = rng.uniform(0.0, 2.0 * math.pi), options.aim_radius * math.sqrt(rng.uniform())
    nominal = frame.origin + bed.thickness * frame.normal
    aim = nominal + np.array([rad * math.cos(ang), rad * math.sin(ang), 0.0])
    off = world_offsets(piece.template, q)
    k = int(np.argmin(off[:, 2] - piece.template.radii))
    reach = float(np.max(np.linalg.norm(off, axis=1) + piece.template.radii))
    start = aim - (off[k] - piece.template.radii[k] * np.array([0.0, 0, 1.0])) + np.array([0.0, 0, 2.0 * reach + 0.05])
    down = np.array([0.0, 0.0, -1.0])
    s, contact = first_contact(start + off, piece.template.radii, bed_c, bed_r, down, plate)
    if not math.isfinite(s):
        raise InputError("two-incline scene: the piece falls past the incline; reduce aim_radius or widen the plate")
    pos = start + (s - options.drop_height) * down
    flags: list[str] = []
    if bed.n_spheres and abs((contact - pframe.origin) @ frame.normal) < 1e-9:
        flags.append("first struck the steel plate between the halves, not the bed")
    levels = (contact[2] - options.impact_height_1, contact[2] - options.impact_height_2)
    floor = Plane((0.0, 0.0, min(levels)), (0.0, 0.0, 1.0), material=mats.steel)
    state = assemble([piece.template], [0], pos[None, :], q[None, :], material=PARTICLE)
    sim = Simulation(state, mats.table, walls + [floor], settings)
    drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
    radii = piece.template.radii
    track = ContactEpisodes()
    n_in = frame.normal
    v_in = math.nan
    prev = sample(sim)
    drv.phase = "falling"
    t_fall = math.sqrt(2.0 * options.drop_height / G_ACCEL)
    landings: list[tuple[float, np.ndarray] | None] = [None, None]
    order = np.argsort([-levels[0], -levels[1]])  # the higher floor is reached first
    while True:
        drv.advance()
        cur = sample(sim)
        x = cur.spheres
        hit = touching(x, radii, bed_c, bed_r, plate)
        if hit and track.first is None:
            v_in = float(np.linalg.norm(prev.velocity))
            drv.phase = "impact"
        track.update(cur, hit)
        if track.airborne:
            drv.phase = "flight"
        low = float(np.min(x[:, 2] - radii))
        for idx in order:
            if landings[idx] is None and low <= levels[idx]:
                t, p = landing_from(prev, radii, levels[idx])
                landings[idx] = (prev.time + t, p)
        prev = cur
        if all(lnd is not None for lnd in landings):
            break
        if track.first is None and sim.time > 2.0 * t_fall + 0.05:  # pragma: no cover - the fall always lands
            flags.append("never reached the bed")
            break
        if track.first is not None and sim.time - track.first.time > options.max_flight_time:
            flags.append(f"not landed {options.max_flight_time:g} s after the impact")
            break
    if track.strikes > 1:
        flags.append("struck the incline again after leaving it (the rebound is not one free flight)")
    sep = track.separation
    if sep is not None and any(lnd is None or lnd[0] < sep.time for lnd in landings):
        sep = None
    Z = [math.nan, math.nan]
    lat = math.nan
    for i, lnd in enumerate(landings):
        if lnd is not None and track.first is not None:
            d = lnd[1][:2] - contact[:2]
            Z[i] = float(np.hypot(d[0], d[1]))
            if i == 0:
                lat = float(d[1])
    if landings[0] is not None and landings[0][1][0] < contact[0]:
        flags.append("landed behind the impact point (up the slope)")
    e_app = float(restitution_two_incline(Z[0], Z[1], options.drop_height, options.impact_height_1,
                                          options.impact_height_2))
    formula_e = e_app
    vx_f, vy_f = (float(v) for v in two_incline_rebound_velocity(Z[0], Z[1], options.impact_height_1,
                                                                 options.impact_height_2))
    if all(math.isfinite(z) for z in Z) and not math.isfinite(e_app):
        flags.append("impossible ballistics: landings no single rebound velocity explains (the formula's V_x^2 <= 0)")
    elif math.isfinite(e_app) and not 0.0 < e_app <= 1.0:
        # the bench refuses such a row (gingercal calibrate pp-restitution): so does the scene
        flags.append("impossible ballistics: the formula's e is outside (0, 1] (its value: info.formula_e)")
        formula_e, e_app = e_app, math.nan
    if sep is not None:
        v = sep.velocity
        vh = float(np.hypot(v[0], v[1]))
        e_com = float(-(v @ n_in) / (np.array([0.0, 0, -options.impact_speed()]) @ n_in))
        v_out = (float(np.linalg.norm(v)), vh, float(-v[2]), e_com)
    else:
        v_out = (math.nan,) * 4
        if track.first is not None:
            flags.append("never left the bed cleanly")
    obs = {
        "landing_distance_1": Z[0],
        "landing_distance_2": Z[1],
        "apparent_restitution": e_app,
        "formula_vx": vx_f,
        "formula_vy": vy_f,
        "rebound_speed": v_out[0],
        "rebound_vx": v_out[1],
        "rebound_vy": v_out[2],
        "restitution_normal_com": v_out[3],
        "impact_speed": v_in,
        "lateral_offset_1": lat,
    }
    info = run_info(sim, drv) | {
        "time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt,
        "impact_point": contact.tolist(), "floor_levels": [float(v) for v in levels], "formula_e": formula_e,
        "separation": sep.to_json() if sep is not None else None,
        "landing_1": None if landings[0] is None else {"time": landings[0][0], "point": landings[0][1].tolist()},
        "landing_2": None if landings[1] is None else {"time": landings[1][0], "point": landings[1][1].tolist()},
        "bed_spheres": bed.n_spheres, "bed_tiles": bed.tiles, "bed_thickness": bed.thickness,
    }
    return RepeatResult(repeat, piece.name, obs, tuple(flags), tuple(float(v) for v in q), info)
