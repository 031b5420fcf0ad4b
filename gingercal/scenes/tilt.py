"""The tilting-plate sliding-friction test as a simulation: the plate angle at which the piece starts to slide."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gingercal.dem.settings import EngineSettings
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import assemble, quat_to_matrix_np
from gingercal.dem.walls import BoundedPlane, Motion
from gingercal.errors import InputError
from gingercal.scenes.base import (
    PARTICLE, Driver, Piece, Progress, RepeatResult, RestDetector, SceneMaterials, check_choice, check_positive,
    lying_orientation, place_touching, run_info, scene_engine,
)

NAME = "tilt"
TITLE = "Particle-steel sliding friction (tilting plate)"

OBSERVABLES = {
    "critical_angle_deg": ("deg", "plate angle at the onset of sliding: the sliding run extrapolated back to zero "
                                  "displacement (d^(1/3) linear in the angle)"),
    "threshold_angle_deg": ("deg", "plate angle when the downhill displacement on the plate first reached "
                                   "slide_threshold"),
    "apparent_sliding_friction": ("1", "tan(critical angle), the bench formula"),
    "rotation_before_onset_deg": ("deg", "how far the piece turned relative to the plate between the start of the "
                                         "tilt and the onset (large: it rocked or tipped over first)"),
    "settle_time": ("s", "simulated time the piece took to come to rest on the flat plate"),
}

PRIMARY = "apparent_sliding_friction"
MEASURED = "critical_angle_deg"


@dataclass(frozen=True)
class TiltOptions:
    """Options of the tilt scene (SI units unless the name says otherwise; defaults from method.md).

    Attributes
    ----------
    tilt_rate_deg_s : float, deg/s
        Plate rotation rate (1°/s: "tilted slowly"; the protocol does not state it).
    plate_length, plate_width : float, m
        Plate size along and across the slope (600 mm × 300 mm).
    long_axis : {"downhill", "across"}
        The piece's long axis along the slope (default: the bench's "long axis along the plate") or across it.
    tilt_sd_deg : float, deg
        SD of the small random tilts of the long axis (placing by hand).
    slide_threshold : float, m
        Downhill displacement on the plate that counts as sliding (5 mm: well above the rocking of a
        settled piece and the elastic creep of its contacts, ~0.03 mm).
    onset_fraction : float
        The back-extrapolation fits the samples of the sliding run whose rise is at least
        onset_fraction of the threshold.
    quiet_speed : float, m/s
        The piece is still on the plate while its downhill speed on it is below this; a run (sliding
        or rocking) is measured from the last still sample.
    max_run_rotation_deg : float, deg
        A run of ``slide_threshold`` during which the piece turned more than this is a tip (it
        rolled over onto another face), not the onset of sliding: it is flagged and the tilt goes on.
    max_angle_deg : float, deg
        Stop without a result if the piece has not slid by this angle.
    settle_time_max : float, s
        Longest settling on the flat plate before the tilt starts.
    gap : float, m
        Initial height of the piece's lowest point above the plate.
    rest_energy : float, J ; rest_hold : float, s
        Rest criterion of the settling (kinetic energies below ``rest_energy`` for ``rest_hold``).
    sample_interval : float, s
    """

    tilt_rate_deg_s: float = 1.0
    plate_length: float = 0.600
    plate_width: float = 0.300
    long_axis: str = "downhill"
    tilt_sd_deg: float = 3.0
    slide_threshold: float = 0.005
    onset_fraction: float = 0.125
    quiet_speed: float = 0.001
    max_run_rotation_deg: float = 10.0
    max_angle_deg: float = 80.0
    settle_time_max: float = 2.0
    gap: float = 0.0005
    rest_energy: float = 1.0e-6
    rest_hold: float = 0.05
    sample_interval: float = 0.002

    def __post_init__(self) -> None:
        check_positive("tilt scene", quiet_speed=self.quiet_speed, max_run_rotation_deg=self.max_run_rotation_deg,
                       tilt_rate_deg_s=self.tilt_rate_deg_s, plate_length=self.plate_length,
                       plate_width=self.plate_width, slide_threshold=self.slide_threshold,
                       max_angle_deg=self.max_angle_deg, settle_time_max=self.settle_time_max,
                       rest_energy=self.rest_energy, rest_hold=self.rest_hold, sample_interval=self.sample_interval)
        check_choice("tilt scene", "long_axis", self.long_axis, ("downhill", "across"))
        if not 0.0 < self.onset_fraction < 1.0:
            raise InputError(f"tilt scene: onset_fraction must be in (0, 1), found {self.onset_fraction!r}")
        if not (math.isfinite(self.tilt_sd_deg) and self.tilt_sd_deg >= 0) or not (0 <= self.gap < 0.05):
            raise InputError("tilt scene: tilt_sd_deg must be >= 0 and gap in [0, 0.05) m")
        if self.max_angle_deg >= 90.0:
            raise InputError(f"tilt scene: max_angle_deg must be < 90, found {self.max_angle_deg}")

    def impact_speed(self) -> float:
        # the settling drop of `gap` and the sliding speed at the threshold are both slow
        return max(math.sqrt(2 * 9.81 * self.gap), 0.1)

    def geometry(self) -> dict[str, Any]:
        return {"plate": f"steel plate {self.plate_length * 1e3:g} x {self.plate_width * 1e3:g} mm, rotated about "
                         f"its centre line (y) at {self.tilt_rate_deg_s:g} deg/s after the piece has settled",
                "orientation": f"long axis {self.long_axis}, uniform roll about it, tilts SD {self.tilt_sd_deg:g} deg",
                "onset": f"downhill displacement on the plate >= {self.slide_threshold * 1e3:g} mm, extrapolated "
                         "back to its start"}


def plate_angle(sim: Simulation) -> float:
    """Current plate angle, rad (rotation about y of wall body 0)."""
    R = sim.a["body_rot"][0]
    return math.atan2(R[0, 2], R[2, 2])


def onset_angle(angles: np.ndarray, disp: np.ndarray, start: int, fraction: float) -> float:
    """Critical angle (rad) of the sliding run that starts after sample ``start`` and ends at the last sample.

    Under a linearly growing net force (tilt at a constant rate past atan μ) a rigid block slides
    d − d_start ∝ (θ − θ_c)³, so (d − d_start)^(1/3) is linear in θ: the samples of the run whose rise
    is at least ``fraction`` of the final rise are fitted by least squares and extrapolated to zero.
    Earlier rocking that came back to rest is not part of the run and is ignored.

    Parameters
    ----------
    angles, disp : (k,) float64
        Plate angle (rad) and downhill displacement on the plate (m) at each sample.
    start : int
        The last sample before the run at which the piece was still (the baseline).
    fraction : float
        In (0, 1).

    Returns
    -------
    float
        The extrapolated angle, clipped to the record; the baseline angle if too few samples.
    """
    k = angles.shape[0] - 1
    rise = disp[start:] - disp[start]
    total = rise[-1]
    sel = np.flatnonzero(rise >= fraction * total)
    th = angles[start:][sel]
    d = rise[sel]
    if th.size >= 3 and np.ptp(th) > 0 and total > 0:
        slope, icpt = np.polyfit(th, np.cbrt(d), 1)
        if slope > 0:
            return float(min(max(-icpt / slope, angles[0]), angles[k]))
    return float(angles[start])


def _angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of the rotation taking orientation Ra to Rb, deg."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def tilt_to_onset(sim: Simulation, drv: Driver, options: Any, flags: list, bodies: tuple = (0,)) -> tuple:
    """Tilt the plate from rest until the piece slides; the onset of sliding (also used by ``pp-tilt``).

    Sets the angular velocity (about y, ``options.tilt_rate_deg_s``) of every wall body in ``bodies``
    (body 0 is the plate whose angle is measured; a bed of fixed pieces glued to it turns with it),
    then follows the downhill displacement of clump 0 in the plate's frame: a run of
    ``slide_threshold`` without more than ``max_run_rotation_deg`` of turning is the slide, its onset
    extrapolated back by :func:`onset_angle`.  Appends to ``flags`` what went wrong.

    Parameters
    ----------
    sim : Simulation
        Clump 0 at rest on the plate.
    drv : Driver
    options : TiltOptions or any object with its onset fields
        ``tilt_rate_deg_s``, ``quiet_speed``, ``slide_threshold``, ``max_run_rotation_deg``,
        ``onset_fraction``, ``max_angle_deg``.
    flags : list of str
    bodies : tuple of int
        Wall bodies that turn together.

    Returns
    -------
    crit : float, rad
        Critical angle (NaN if the piece did not slide).
    thr : float, rad
        Plate angle when the run reached the threshold.
    rot : float, deg
        Rotation of the piece relative to the plate before the onset.
    """
    omega = math.radians(options.tilt_rate_deg_s)
    for b in bodies:
        sim.set_wall_motion(b, angular_velocity=(0.0, omega, 0.0))

    def in_plate(sim_: Simulation) -> tuple[np.ndarray, np.ndarray]:
        Rp = sim_.a["body_rot"][0]
        return Rp.T @ sim_.a["cpos"][0], Rp.T @ quat_to_matrix_np(sim_.a["cquat"][0])[0]

    x0, R0 = in_plate(sim)
    angles = [plate_angle(sim)]
    disp = [0.0]
    rots = [0.0]
    quiet = 0          # last sample at which the piece was still on the plate: the baseline of a run
    quiet_rot = R0
    tipped: list[float] = []
    drv.phase = "tilting"
    max_angle = math.radians(options.max_angle_deg)
    dt_s = drv.chunk * sim.dt
    crit = thr = math.nan
    while True:
        drv.advance()
        x, Rr = in_plate(sim)
        angles.append(plate_angle(sim))
        disp.append(float(x[0] - x0[0]))
        rots.append(_angle_between(R0, Rr))
        i = len(disp) - 1
        if abs(disp[i] - disp[i - 1]) < options.quiet_speed * dt_s:
            quiet, quiet_rot = i, Rr
        elif disp[i] - disp[quiet] >= options.slide_threshold:
            if _angle_between(quiet_rot, Rr) > options.max_run_rotation_deg:
                # the piece moved down the plate by turning over, not by sliding: a tip, not the onset
                tipped.append(math.degrees(angles[i]))
                quiet, quiet_rot = i, Rr
            else:
                crit = onset_angle(np.array(angles), np.array(disp), quiet, options.onset_fraction)
                thr = angles[i]
                break
        if angles[-1] >= max_angle:
            flags.append(f"did not slide by {options.max_angle_deg:g} deg")
            break
        if sim.a["cpos"][0, 2] < -1.0:
            flags.append("left the plate without sliding on it")
            break
    if tipped:
        flags.append("tipped over on the plate at " + ", ".join(f"{t:.1f}" for t in tipped) + " deg before sliding")
    if math.isfinite(crit):
        k = int(np.searchsorted(np.array(angles), crit))
        rot = float(rots[min(k, len(rots) - 1)])
    else:
        rot = math.nan
    return crit, thr, rot


def run_repeat(piece: Piece, mats: SceneMaterials, options: TiltOptions, engine: EngineSettings,
               rng: np.random.Generator, repeat: int = 0, progress: Progress | None = None,
               snapshot: Callable | None = None, snapshot_every: float | None = None) -> RepeatResult:
    """Settle one piece on the flat plate, tilt the plate, and find the angle at which it starts to slide."""
    settings = scene_engine(engine, mats.table, [piece], mats.steel, options.impact_speed())
    axis = np.array([1.0, 0, 0]) if options.long_axis == "downhill" else np.array([0.0, 1.0, 0])
    q = lying_orientation(rng, axis, np.array([0.0, 0, 1.0]), options.tilt_sd_deg)
    pos = place_touching(piece.template, q, np.zeros(3), np.array([0.0, 0, 1.0]), options.gap)
    state = assemble([piece.template], [0], pos[None, :], q[None, :], material=PARTICLE)
    plate = BoundedPlane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0),
                         (0.5 * options.plate_length, 0.5 * options.plate_width), material=mats.steel,
                         motion=Motion(pivot=(0.0, 0.0, 0.0)))
    sim = Simulation(state, mats.table, [plate], settings)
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
    crit, thr, rot = tilt_to_onset(sim, drv, options, flags)
    obs = {
        "critical_angle_deg": math.degrees(crit),
        "threshold_angle_deg": math.degrees(thr),
        "apparent_sliding_friction": math.tan(crit) if math.isfinite(crit) else math.nan,
        "rotation_before_onset_deg": rot,
        "settle_time": settle_time,
    }
    info = run_info(sim, drv) | {"time_step": sim.dt, "rayleigh_time_step": sim.rayleigh_dt}
    return RepeatResult(repeat, piece.name, obs, tuple(flags), tuple(float(v) for v in q), info)
