"""Shared test helpers (imported by the test modules: pytest puts this folder on sys.path)."""

from __future__ import annotations

import math

import numpy as np

from gingercal.io.clump import Clump, write_clump

#: Density of the ginger spheres the tests simulate (the published figure, kg/m³).
GINGER_DENSITY = 1094.7


def sphere_clump(path, R: float = 0.02, rho: float = GINGER_DENSITY):
    """Write a one-sphere clump file of radius ``R`` m and density ``rho`` to ``path``; return ``path``."""
    v = 4 / 3 * math.pi * R ** 3
    m = v * rho
    write_clump(path, Clump(centres=np.zeros((1, 3)), radii=np.array([R]), mass=m,
                            inertia_principal=np.full(3, 0.4 * m * R * R), volume=v, density=rho,
                            rotation_from_mesh=np.eye(3), translation_from_mesh=np.zeros(3), com_mesh=np.zeros(3),
                            dimensions=np.full(3, 2 * R), name="sphere", method={"name": "test"}))
    return path
