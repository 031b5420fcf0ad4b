"""Free flight of a piece after it leaves a surface: the state at separation and the first landing on a level."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gingercal.bench.formulas import G_ACCEL
from gingercal.dem.simulation import Simulation
from gingercal.dem.state import quat_to_matrix_np


@dataclass(frozen=True)
class Sample:
    """The state of clump 0 at one observation.

    Attributes
    ----------
    time : float, s
    com, velocity, omega : (3,) float64
        Centre of mass (m), its velocity (m/s), angular velocity in the world (rad/s).
    spheres : (m, 3) float64, m
        Sphere centres in the world.
    """

    time: float
    com: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    spheres: np.ndarray

    def to_json(self) -> dict:
        return {"time": self.time, "com": self.com.tolist(), "velocity": self.velocity.tolist(),
                "omega": self.omega.tolist()}


def sample(sim: Simulation) -> Sample:
    """The :class:`Sample` of clump 0 now (the scene's only clump: every sphere belongs to it)."""
    a = sim.a
    R = quat_to_matrix_np(a["cquat"][0])[0]
    com = a["cpos"][0].copy()
    return Sample(sim.time, com, a["cvel"][0].copy(), R @ (a["cL"][0] / a["cinertia"][0]), com + a["soffset"] @ R.T)


def landing_from(s: Sample, radii: np.ndarray, level: float, g: float = G_ACCEL) -> tuple[float, np.ndarray]:
    """When and where the piece, in free flight from sample ``s``, first touches the horizontal plane z = ``level``.

    Each sphere's lowest point moves with its centre, x_i + (v + ω × (x_i − c)) t − g t²/2 e_z
    (rotation to first order: over one sample interval the error is |ω|² |x_i − c| Δt² / 2, below
    a micrometre here); the first sphere down gives the landing.

    Returns
    -------
    t : float, s
        Time after ``s.time`` (≥ 0).
    point : (3,) float64, m
        The landing point on the level.
    """
    w = s.velocity + np.cross(s.omega, s.spheres - s.com)
    h = np.maximum(s.spheres[:, 2] - radii - level, 0.0)
    t = (w[:, 2] + np.sqrt(w[:, 2] ** 2 + 2.0 * g * h)) / g
    i = int(np.argmin(t))
    p = s.spheres[i] + w[i] * t[i]
    return float(t[i]), np.array([p[0], p[1], level])


def ballistic_landing(com: np.ndarray, velocity: np.ndarray, drop: float,
                      g: float = G_ACCEL) -> tuple[float, np.ndarray]:
    """Time (s) and horizontal displacement (2,) m of a point at ``com`` with ``velocity`` after falling ``drop`` m.

    The plain projectile: z(t) = v_z t − g t²/2 = −drop.
    """
    vz = float(velocity[2])
    t = (vz + math.sqrt(vz * vz + 2.0 * g * drop)) / g
    return t, np.asarray(velocity[:2], dtype=np.float64) * t


class ContactEpisodes:
    """Follows contact with a surface sample by sample: the first touch, and the last separation.

    ``update(sample, in_contact)`` each sample; ``separation`` is the first contact-free sample after
    the most recent contact (the start of the current flight), ``episodes`` counts the contacts
    that began after an earlier separation of at least ``gap_time`` s (a second strike).
    """

    def __init__(self, gap_time: float = 0.01) -> None:
        self.gap_time = gap_time
        self.first: Sample | None = None
        self.last_contact: Sample | None = None
        self.separation: Sample | None = None
        self.strikes = 0

    def update(self, s: Sample, in_contact: bool) -> None:
        if in_contact:
            if self.first is None:
                self.first = s
                self.strikes = 1
            elif self.separation is not None and s.time - self.separation.time >= self.gap_time:
                self.strikes += 1
            self.last_contact = s
            self.separation = None
        elif self.last_contact is not None and self.separation is None:
            self.separation = s

    @property
    def airborne(self) -> bool:
        return self.separation is not None


__all__ = ["ContactEpisodes", "Sample", "ballistic_landing", "landing_from", "sample"]
