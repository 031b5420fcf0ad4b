"""The pp-tilt scene: a cube on the tops of a fixed-sphere bed slides at atan(mu) of the particle-particle pair."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.errors import InputError
from gingercal.io.materials import default_materials
from gingercal.scenes import pp_tilt
from gingercal.scenes.base import pieces_from, repeat_rng, scene_materials
from gingercal.scenes.bed import particle_particle_materials


def cube(a=0.010, r=0.004, density=1094.7) -> ClumpTemplate:
    c = np.array(list(itertools.product([-a, a], repeat=3)), dtype=float)
    s = 2 * (a + r)
    m = density * s ** 3
    return ClumpTemplate(c, np.full(8, r), m, np.full(3, m * s * s / 6))


#: A bed whose sphere tops carry the cube: 6 mm spheres at the cube's 20 mm corner spacing, nodes at
#: (i + 1/2) 20 mm, so the cube set down over the plate centre rests with its four lower corner spheres
#: on four sphere tops, every contact normal along the plate normal.
TOPS = dict(bed="lattice", bed_sphere_radius=0.006, bed_lattice_pitch=0.02, orientation="fixed", aim_radius=0.0,
            tilt_sd_deg=0.0, tilt_rate_deg_s=10.0, plate_length=0.2, plate_width=0.1)


@pytest.mark.parametrize("mu", [0.3, 0.6])
def test_cube_on_the_bed_slides_at_atan_of_the_particle_particle_mu(mu):
    # the steel under the bed (mu 0.482) and the particle-particle mu differ: the angle says which one acts
    mats = particle_particle_materials(scene_materials(default_materials()),
                                       {"sliding_friction": mu, "rolling_friction": 0.05})
    res = pp_tilt.run_repeat(pieces_from(cube())[0], mats, pp_tilt.PpTiltOptions(**TOPS), EngineSettings(),
                             repeat_rng(1, 0))
    assert res.info["bed_spheres"] == 60 and not res.flags
    # Tolerance 0.5 deg, the tilt scene's: on sphere tops the contact normals stay within the elastic
    # creep / (r + R_w) ~ 0.2 deg of the plate normal until the slip, and the slip then runs off the
    # tops faster than on a flat plate, which the cubic back-extrapolation reads a little late
    # (measured +0.35 deg at mu 0.3, +0.16 deg at mu 0.6)
    expected = math.degrees(math.atan(mu))
    assert res.observables["critical_angle_deg"] == pytest.approx(expected, abs=0.5)
    assert res.observables["apparent_sliding_friction"] == pytest.approx(
        math.tan(math.radians(res.observables["critical_angle_deg"])))
    assert res.observables["rotation_before_onset_deg"] < 1.0


def test_the_bed_turns_with_the_plate():
    # a bed that stayed level while the plate turned would lift the cube off it at a geometric angle (as
    # it did while the bed was not turned: 25.7 deg whatever mu); with mu 2 on the tops nothing slides
    mats = particle_particle_materials(scene_materials(default_materials()),
                                       {"sliding_friction": 2.0, "rolling_friction": 0.05})
    opts = pp_tilt.PpTiltOptions(**(TOPS | {"tilt_rate_deg_s": 40.0, "max_angle_deg": 45.0}))
    res = pp_tilt.run_repeat(pieces_from(cube())[0], mats, opts, EngineSettings(), repeat_rng(1, 0))
    assert math.isnan(res.observables["critical_angle_deg"])
    assert any("did not slide" in f for f in res.flags)


def test_options_are_checked():
    with pytest.raises(InputError, match="orientation"):
        pp_tilt.PpTiltOptions(orientation="random")
    with pytest.raises(InputError, match="max_angle_deg"):
        pp_tilt.PpTiltOptions(max_angle_deg=95.0)
    assert "particle-particle" in pp_tilt.PpTiltOptions().geometry()["bed"]
