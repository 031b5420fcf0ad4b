"""The three particle-particle scenes at full size: the sample ginger clump on a bed of its own halves (slow)."""

from __future__ import annotations

import math

import pytest

from conftest import SAMPLES

from gingercal.dem.settings import EngineSettings
from gingercal.io.materials import default_materials
from gingercal.scenes import pp_roll, pp_tilt, two_incline
from gingercal.scenes.base import piece_from_clump, repeat_rng, scene_materials

MESH = SAMPLES / "meshes" / "ginger_01.stl"


@pytest.fixture(scope="module")
def ginger():
    from gingercal.shape.fill import FillOptions, fill_mesh

    # the pipeline's bulk-test clump: at most 40 spheres, none below 3 mm
    res = fill_mesh(MESH, 1094.7, FillOptions(max_spheres=40, min_radius=0.003))
    return piece_from_clump(res.clump)


@pytest.mark.slow
@pytest.mark.skipif(not MESH.exists(), reason="samples/meshes not generated")
def test_ginger_on_ginger_halves_gives_bench_like_observables(ginger):
    mats = scene_materials(default_materials())     # particle-particle e 0.416, mu 0.549, mu_r 0.45
    eng = EngineSettings()
    # two-incline: a random drop; both landings ahead of the impact point, the higher one farther
    ti = two_incline.run_repeat(ginger, mats, two_incline.TwoInclineOptions(), eng, repeat_rng(0, 1))
    z1, z2 = ti.observables["landing_distance_1"], ti.observables["landing_distance_2"]
    assert 0.0 < z1 < z2 < 0.5
    assert ti.observables["impact_speed"] == pytest.approx(math.sqrt(2 * 9.81 * 0.2), rel=0.005)
    assert ti.info["bed_tiles"] >= 4 and ti.info["bed_spheres"] > 100
    # pp-tilt (5 deg/s to keep it short: the onset estimate does not depend on the rate): the piece
    # slides within the published range of particle-particle friction, 0.37-0.87, widened by 10 deg
    pt = pp_tilt.run_repeat(ginger, mats, pp_tilt.PpTiltOptions(tilt_rate_deg_s=5.0), eng, repeat_rng(0, 0))
    angle = pt.observables["critical_angle_deg"]
    assert math.degrees(math.atan(0.37)) - 10 < angle < math.degrees(math.atan(0.87)) + 10
    # pp-roll with the published values: the knobbly piece on its knobbly halves either rolls off and lands
    # between the plate end and Q, or stops on the incline (flagged, NaN) -- both are outcomes of the model
    pr = pp_roll.run_repeat(ginger, mats, pp_roll.PpRollOptions(), eng, repeat_rng(0, 0))
    z3 = pr.observables["landing_distance"]
    assert (0.0 < z3 < 0.3) or ("stopped on the incline" in pr.flags and math.isnan(z3))
    assert pr.info["release_height_actual"] == pytest.approx(0.2, abs=0.005)
