"""The free-fall restitution test as a simulation: a piece dropped on a steel plate, its largest rebound measured."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gingercal.bench.formulas import G_ACCEL
from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import assemble
from gingercal.dem.walls import BoundedPlane
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, RestDetector, SceneMaterials, check_choice, check_positive,
    lying_orientation, place_touching, random_orientation, run_info, scene_engine, sphere_world,
)

NAME = "drop"
TITLE = "Particle-steel restitution (free fall)"

#: Observable -> (unit, what it is).
OBSERVABLES = {
    "rebound_height_lowest": ("m", "largest height of the piece's lowest point above the plate after the first "
                                   "impact (what the lab's high-speed camera measures)"),
    "rebound_height_com": ("m", "largest rise of the centre of mass after the first impact, above its height at "
                                "that impact"),
    "apparent_restitution_lowest": ("1", "sqrt(h_r / h_d) of the lowest point (the bench formula)"),
    "apparent_restitution_com": ("1", "sqrt(h_r / h_d) of the centre of mass"),
    "impact_speed": ("m/s", "speed of the centre of mass at the last sample before the first impact"),
    "rebound_peak_time": ("s", "time from the first impact to the peak of the first rebound of the lowest point "
                               "(NaN: it never rose 0.1 mm)"),
    "first_rebound_height_lowest": ("m", "peak height of the lowest point in the first flight after the impact (a "
                                         "piece that rocks onto a corner may rise higher later)"),
    "second_rebound_height_lowest": ("m", "peak height of the lowest point after it next came back to the plate "
                                          "(0: no second flight)"),
    "time_to_rest": ("s", "simulated time from release to rest (NaN if the run hit max_time)"),
}

#: The observable compared with the bench, and the bench quantity it matches.
PRIMARY = "apparent_restitution_lowest"
MEASURED = "rebound_height_lowest"

#: The phases of the trajectory that localise a gap within a drop (a high-speed camera sees them), for
#: ``gingercal diagnose``: how soon and how high the first flight peaks, and what the second bounce gives.
PARTS = {"first_rebound_height_lowest": "first flight's peak", "rebound_peak_time": "time to the first peak",
         "second_rebound_height_lowest": "second rebound"}


@dataclass(frozen=True)
class DropOptions:
    """Options of the drop scene (SI units; defaults from method.md and its "Where the protocol is silent").

    Attributes
    ----------
    drop_height : float, m
        Height of the piece's lowest point above the plate at release (h_d = 200 mm).
    plate_size : float, m
        Side of the square steel plate (600 mm).
    orientation : {"random", "lying", "fixed"}
        ``random`` (default): uniform on SO(3), the bench leaves it free; ``lying``: long axis
        horizontal, uniform roll about it, small tilts (SD ``tilt_sd_deg``), as a piece held by hand;
        ``fixed``: the clump file's body frame.
    tilt_sd_deg : float, deg
        SD of the small random tilts of the ``lying`` orientation.
    max_time_after_impact : float, s
        Longest simulated time after the first impact (the run stops earlier once at rest).
    rest_energy : float, J
        At rest when translational and rotational kinetic energy stay below this ...
    rest_hold : float, s
        ... for this long.
    sample_interval : float, s
        Simulated time between observations of the heights (the apex error is g Δt² / 8).
    """

    drop_height: float = 0.200
    plate_size: float = 0.600
    orientation: str = "random"
    tilt_sd_deg: float = 3.0
    max_time_after_impact: float = 1.0
    rest_energy: float = 1.0e-6
    rest_hold: float = 0.05
    sample_interval: float = 1.0e-3

    def __post_init__(self) -> None:
        check_positive("drop scene", drop_height=self.drop_height, plate_size=self.plate_size,
                       max_time_after_impact=self.max_time_after_impact, rest_energy=self.rest_energy,
                       rest_hold=self.rest_hold, sample_interval=self.sample_interval)
        check_choice("drop scene", "orientation", self.orientation, ("random", "lying", "fixed"))
        if not (math.isfinite(self.tilt_sd_deg) and self.tilt_sd_deg >= 0):
            raise InputError(f"drop scene: tilt_sd_deg must be >= 0, found {self.tilt_sd_deg!r}")

    def impact_speed(self) -> float:
        return math.sqrt(2.0 * G_ACCEL * self.drop_height)

    def geometry(self) -> dict[str, Any]:
        return {"plate": f"horizontal steel plate {self.plate_size * 1e3:g} mm square at z = 0",
                "release": f"from rest, lowest point {self.drop_height * 1e3:g} mm above the plate",
                "orientation": {"random": "uniform random on SO(3)",
                                "lying": f"long axis horizontal, uniform roll about it, tilts SD {self.tilt_sd_deg:g} deg",
                                "fixed": "clump body frame"}[self.orientation],
                "camera": "the lab's camera measures the lowest point: rebound_height_lowest"}


def run_repeat(piece: Piece, mats: SceneMaterials, options: DropOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None) -> RepeatResult:
    """Drop one piece and measure its largest rebound.

    Parameters
    ----------
    piece : Piece
    mats : SceneMaterials
    options : DropOptions
    engine : EngineSettings
        Used as given except for the time step (see :func:`gingercal.scenes.base.scene_engine`).
    rng : numpy Generator
        The repeat's generator (orientation).

    Returns
    -------
    RepeatResult
        Observables of :data:`OBSERVABLES`.
    """
    hd = options.drop_height
    settings = scene_engine(engine, mats.table, [piece], mats.steel, 1.1 * options.impact_speed())
    if options.orientation == "random":
        q = random_orientation(rng)
    elif options.orientation == "lying":
        q = lying_orientation(rng, np.array([1.0, 0, 0]), np.array([0.0, 0, 1.0]), options.tilt_sd_deg)
    else:
        q = np.array([1.0, 0, 0, 0])
    pos = place_touching(piece.template, q, np.array([0.0, 0.0, hd]), np.array([0.0, 0.0, 1.0]))
    state = assemble([piece.template], [0], pos[None, :], q[None, :], material=PARTICLE)
    half = 0.5 * options.plate_size
    plate = BoundedPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (half, half), material=mats.steel)
    sim = Simulation(state, mats.table, [plate], settings)
    drv = Driver(sim, options.sample_interval, repeat, progress, snapshot, snapshot_every)
    # Free fall from rest does not rotate the piece, so the centre of mass has dropped exactly h_d when
    # the lowest point touches: its height at the first impact is known without interpolation.
    z_com_impact = pos[2] - hd
    rest = RestDetector(options.rest_energy, options.rest_hold)
    flags: list[str] = []
    t_fall_max = 2.0 * math.sqrt(2.0 * hd / G_ACCEL) + 0.05
    drv.phase = "falling"
    t_impact = None
    v_impact = math.nan
    while t_impact is None:
        v_before = float(np.linalg.norm(sim.a["cvel"][0]))
        drv.advance()
        x, r = sphere_world(sim)
        if float(np.min(x[:, 2] - r)) <= 0.0:
            t_impact = sim.time
            v_impact = v_before
        elif sim.time > t_fall_max:  # pragma: no cover - a free fall always lands
            flags.append("never reached the plate")
            break
    h_low = 0.0
    h_com = -math.inf
    t_rest = math.nan
    phases = _Phases()
    drv.phase = "rebounding"
    while t_impact is not None and sim.time - t_impact < options.max_time_after_impact:
        drv.advance()
        x, r = sphere_world(sim)
        z_low = float(np.min(x[:, 2] - r))
        h_low = max(h_low, z_low)
        phases.update(z_low, sim.time - t_impact)
        h_com = max(h_com, float(sim.a["cpos"][0, 2]) - z_com_impact)
        if sim.a["cpos"][0, 2] < -0.5:
            flags.append("fell off the plate")
            break
        if rest.update(sim):
            t_rest = sim.time
            break
    if t_impact is not None and math.isnan(t_rest) and "fell off the plate" not in flags:
        flags.append(f"not at rest {options.max_time_after_impact:g} s after the impact (heights still valid)")
    h_com = max(h_com, 0.0)
    obs = {
        "rebound_height_lowest": h_low,
        "rebound_height_com": h_com,
        "apparent_restitution_lowest": math.sqrt(h_low / hd),
        "apparent_restitution_com": math.sqrt(h_com / hd),
        "impact_speed": v_impact,
        "time_to_rest": t_rest,
        "rebound_peak_time": phases.t_peak,
        "first_rebound_height_lowest": phases.peak,
        "second_rebound_height_lowest": phases.second,
    }
    info = run_info(sim, drv) | {"time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt}
    return RepeatResult(repeat, piece.name, obs, tuple(flags), tuple(float(v) for v in q), info)


class _Phases:
    """The first flight and the second rebound of the lowest point, from its sampled height after the impact.

    The first flight peaks where the height stops rising; the piece is back on the plate once the height falls
    below 5 % of that peak (at least 0.05 mm); the highest point after that is the second rebound.
    """

    LIFT = 1.0e-4     # m: a first rise below this is no flight (rebound_peak_time NaN)

    def __init__(self) -> None:
        self.peak = 0.0
        self.t_peak = math.nan
        self.second = 0.0
        self.landed = False

    def update(self, z: float, t: float) -> None:
        if not self.landed:
            if z > self.peak:
                self.peak = z
                if z >= self.LIFT:
                    self.t_peak = t
            elif self.peak >= self.LIFT and z <= max(0.05 * self.peak, 5.0e-5):
                self.landed = True
        else:
            self.second = max(self.second, z)

