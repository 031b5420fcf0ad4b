"""The two-incline scene: a sphere's landings follow the ballistic flight from its simulated post-impact state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.bench.formulas import restitution_two_incline
from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.dem.verification.oracles import Body, ImpactCase, integrate_contact
from gingercal.errors import FileFormatError, InputError
from gingercal.io.materials import default_materials
from gingercal.scenes import two_incline as ti
from gingercal.scenes.base import options_from_mapping, pieces_from, repeat_rng, scene_materials
from gingercal.scenes.flight import ballistic_landing

GINGER = (1094.7, 2.97e6, 0.46)
R = 0.02


def run(**kw):
    opts = ti.TwoInclineOptions(orientation="fixed", aim_radius=0.0, **kw)
    return ti.run_repeat(pieces_from(ClumpTemplate.sphere(R, GINGER[0]))[0], scene_materials(default_materials()),
                         opts, EngineSettings(), repeat_rng(4, 0))


def predicted(res, i):
    """Z_i of the plain projectile from the centre of mass at separation (a sphere lands when its centre is R up)."""
    sep = res.info["separation"]
    com, v = np.array(sep["com"]), np.array(sep["velocity"])
    level = res.info["floor_levels"][i]
    _, d = ballistic_landing(com, v, com[2] - R - level)
    land = com[:2] + d
    return float(np.hypot(*(land - np.array(res.info["impact_point"][:2]))))


def test_sphere_on_a_smooth_ginger_incline_lands_where_its_rebound_flight_predicts():
    res = run(bed="plate")
    assert not res.flags
    # a sphere of ginger on a flat ginger plate strikes once, normal to the 45 deg face, and flies free
    for i, name in enumerate(("landing_distance_1", "landing_distance_2")):
        assert res.observables[name] == pytest.approx(predicted(res, i), rel=0.01)
    assert res.observables["landing_distance_2"] > res.observables["landing_distance_1"] > 0
    # it fell K = 200 mm to the first contact: sqrt(2 g K) (sampled once per 0.2 ms before the touch: 0.1 %)
    assert res.observables["impact_speed"] == pytest.approx(math.sqrt(2 * 9.81 * 0.2), rel=0.002)
    # the normal rebound of the centre of mass is the contact law's, gravity's normal part g cos 45 acting
    # during the contact (the single-contact ODE of docs/contact-law.md; particle-particle e 0.416); the
    # scene reads the velocity at the first contact-free sample, up to 0.2 ms late: -0.25 % at most
    vn = math.sqrt(2 * 9.81 * 0.2) * math.cos(math.pi / 4)
    case = ImpactCase(Body(R, *GINGER), Body(math.inf, math.inf, GINGER[1], GINGER[2]), 0.416, 0.549, vn)
    ref = integrate_contact(case, gravity=9.81 * math.cos(math.pi / 4)).restitution_achieved
    assert res.observables["restitution_normal_com"] == pytest.approx(ref, rel=0.01)
    # the lab's formula treats the piece as a point leaving the impact point: for a 20 mm sphere it reads
    # about 20 % high (0.486 against 0.406 here); the simulated test applies it to simulated landings alike
    assert res.observables["apparent_restitution"] > res.observables["restitution_normal_com"]
    # the apparent e is the lab formula on the two landings with the heights given
    z1, z2 = res.observables["landing_distance_1"], res.observables["landing_distance_2"]
    e_lab = float(restitution_two_incline(z1, z2, 0.2, 0.2, 0.5))
    assert res.observables["apparent_restitution"] == pytest.approx(e_lab)
    assert abs(res.observables["lateral_offset_1"]) < 1e-9


def test_sphere_on_a_bed_of_small_spheres_lands_where_its_last_flight_predicts():
    # a flat-ish bed: 3 mm spheres touching in a square lattice; the sphere meets several of them at once
    res = run(bed="lattice", bed_sphere_radius=0.003, bed_lattice_pitch=0.006)
    assert res.info["bed_spheres"] > 1000
    for i, name in enumerate(("landing_distance_1", "landing_distance_2")):
        assert res.observables[name] == pytest.approx(predicted(res, i), rel=0.01)
    # the levels are H1 and H2 below the first contact point, which lies on a bed sphere
    z_c = res.info["impact_point"][2]
    assert z_c - np.array(res.info["floor_levels"]) == pytest.approx([0.2, 0.5], abs=1e-12)
    assert res.info["landing_2"]["time"] > res.info["landing_1"]["time"] > res.info["separation"]["time"]


def test_options_are_checked():
    with pytest.raises(InputError, match="equal"):
        ti.TwoInclineOptions(impact_height_1=0.3, impact_height_2=0.3)
    with pytest.raises(InputError, match="bed"):
        ti.TwoInclineOptions(bed="sand")
    with pytest.raises(FileFormatError, match="impact_hieght_1"):
        options_from_mapping(ti.TwoInclineOptions, {"impact_hieght_1": 0.2}, "scene.toml [options]")
    g = ti.TwoInclineOptions().geometry()
    assert "particle-particle" in g["bed"]
