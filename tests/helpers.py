"""Shared test helpers (imported by the test modules: pytest puts this folder on sys.path)."""

from __future__ import annotations

import math

import numpy as np

from gingercal.io.clump import Clump, write_clump

#: Density of the ginger spheres the tests simulate (the published figure, kg/m³).
GINGER_DENSITY = 1094.7

#: Repose-scene options for a small pile of 5 mm spheres that both angle measures can read on any seed: a column
#: of 300 spheres in a cylinder of six diameters collapses into a cone 4-6 diameters high (~2 s a pile here), its
#: flanks wide enough for both fits on every one of 30 seeds tried.  A 60-150-sphere mound in a wider cylinder is
#: 4 diameters high: its positions fit failed on 2 of 10 seeds ("the left flank has 5 columns in the band") and
#: its two measures differed by up to 17 deg, so a test on one such pile held by luck.
REPOSE_CONE = {"cylinder_diameter": 0.06, "cylinder_height": 0.3, "count": 300, "pile_time_max": 2.0}


def scene_sets(options: dict) -> list[str]:
    """``options`` as the ``--set key=value`` arguments of the scene commands."""
    return [a for k, v in options.items() for a in ("--set", f"{k}={v}")]


def sphere_clump(path, R: float = 0.02, rho: float = GINGER_DENSITY):
    """Write a one-sphere clump file of radius ``R`` m and density ``rho`` to ``path``; return ``path``."""
    v = 4 / 3 * math.pi * R ** 3
    m = v * rho
    write_clump(path, Clump(centres=np.zeros((1, 3)), radii=np.array([R]), mass=m,
                            inertia_principal=np.full(3, 0.4 * m * R * R), volume=v, density=rho,
                            rotation_from_mesh=np.eye(3), translation_from_mesh=np.zeros(3), com_mesh=np.zeros(3),
                            dimensions=np.full(3, 2 * R), name="sphere", method={"name": "test"}))
    return path
