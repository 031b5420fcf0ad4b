"""The drop scene: a sphere rebounds as the contact law integrated with gravity predicts; seeds and orientations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate, quat_to_matrix_np
from gingercal.dem.verification.oracles import Body, ImpactCase, integrate_contact
from gingercal.errors import FileFormatError, InputError
from gingercal.io.materials import default_materials
from gingercal.scenes import drop
from gingercal.scenes.base import (
    lying_orientation, matrix_to_quat, options_from_mapping, pieces_from, place_touching, repeat_rng,
    scene_materials,
)

GINGER = (1094.7, 2.97e6, 0.46)
STEEL_E, STEEL_NU = 2.06e11, 0.30


@pytest.mark.parametrize("e", [0.439, 0.8])
def test_sphere_rebounds_to_the_height_of_the_contact_law_with_gravity(e):
    R, hd = 0.02, 0.2
    mats = scene_materials(default_materials(), {"restitution": e})
    piece = pieces_from(ClumpTemplate.sphere(R, GINGER[0]))[0]
    res = drop.run_repeat(piece, mats, drop.DropOptions(drop_height=hd), EngineSettings(), repeat_rng(3, 0))
    # independent reference: the single-contact ODE of docs/contact-law.md with gravity during the contact
    case = ImpactCase(Body(R, *GINGER), Body(math.inf, math.inf, STEEL_E, STEEL_NU), e, 0.482,
                      math.sqrt(2 * 9.81 * hd))
    ref = integrate_contact(case, gravity=9.81).restitution_achieved
    got = res.observables["apparent_restitution_lowest"]
    assert got == pytest.approx(ref, rel=0.01)
    assert res.observables["rebound_height_lowest"] == pytest.approx(ref ** 2 * hd, rel=0.02)
    # a sphere: lowest point and centre of mass rise alike
    assert res.observables["apparent_restitution_com"] == pytest.approx(got, rel=1e-6)
    if e < 0.5:  # a livelier ball is still bouncing when max_time_after_impact (1 s) runs out
        assert math.isfinite(res.observables["time_to_rest"]) and not res.flags
    # gravity during the long soft contact makes the apparent value a little lower than the input e
    assert ref < e


def test_the_phases_of_a_sphere_drop_follow_the_contact_law_and_the_ballistics():
    # the first flight peaks after the contact and a ballistic rise; the second bounce is the contact law's at
    # the first rebound's landing speed (the ODE of the single contact, with gravity, at that speed)
    R, hd, e = 0.02, 0.2, 0.439
    mats = scene_materials(default_materials(), {"restitution": e})
    piece = pieces_from(ClumpTemplate.sphere(R, GINGER[0]))[0]
    o = drop.run_repeat(piece, mats, drop.DropOptions(drop_height=hd), EngineSettings(), repeat_rng(3, 0)).observables
    h1 = o["first_rebound_height_lowest"]
    assert h1 == o["rebound_height_lowest"]  # a sphere does not rock onto a corner
    first = integrate_contact(ImpactCase(Body(R, *GINGER), Body(math.inf, math.inf, STEEL_E, STEEL_NU), e, 0.482,
                                         math.sqrt(2 * 9.81 * hd)), gravity=9.81)
    # the impact is seen at the first sample with the lowest point at the plate (1 ms samples): within 1 ms
    assert o["rebound_peak_time"] == pytest.approx(first.contact_time + math.sqrt(2 * h1 / 9.81), abs=1.0e-3)
    second = integrate_contact(ImpactCase(Body(R, *GINGER), Body(math.inf, math.inf, STEEL_E, STEEL_NU), e, 0.482,
                                          math.sqrt(2 * 9.81 * h1)), gravity=9.81)
    assert o["second_rebound_height_lowest"] == pytest.approx(second.restitution_achieved ** 2 * h1, rel=0.02)


def test_clump_drop_is_seeded_and_reports_both_heights():
    tpl = ClumpTemplate(np.array([[-0.02, 0, 0], [0.0, 0, 0], [0.02, 0, 0.003]]), np.array([0.012, 0.014, 0.01]),
                        0.03, np.array([2.0e-6, 5.0e-6, 5.5e-6]))
    mats = scene_materials(default_materials())
    opts = drop.DropOptions(max_time_after_impact=0.3)
    a = drop.run_repeat(pieces_from(tpl)[0], mats, opts, EngineSettings(), repeat_rng(7, 1))
    b = drop.run_repeat(pieces_from(tpl)[0], mats, opts, EngineSettings(), repeat_rng(7, 1))
    c = drop.run_repeat(pieces_from(tpl)[0], mats, opts, EngineSettings(), repeat_rng(7, 2))
    assert a.observables == b.observables and a.orientation == b.orientation
    assert a.orientation != c.orientation
    for r in (a, c):
        h = r.observables["rebound_height_lowest"]
        assert 0.0 <= h < 0.2
        assert r.observables["apparent_restitution_lowest"] == pytest.approx(math.sqrt(h / 0.2))


def test_placement_puts_the_lowest_point_on_the_plane():
    tpl = ClumpTemplate(np.array([[-0.02, 0, 0], [0.02, 0.01, 0]]), np.array([0.01, 0.005]), 0.01,
                        np.array([1e-6, 2e-6, 2e-6]))
    q = np.array([0.8, 0.2, -0.4, 0.4])
    q /= np.linalg.norm(q)
    pos = place_touching(tpl, q, np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 1.0]))
    x = pos + tpl.centres @ quat_to_matrix_np(q)[0].T
    assert np.min(x[:, 2] - tpl.radii) == pytest.approx(0.2, abs=1e-12)


def test_lying_orientation_keeps_the_long_axis_along_the_plate():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = lying_orientation(rng, np.array([1.0, 0, 0]), np.array([0.0, 0, 1.0]), 0.0)
        R = quat_to_matrix_np(q)[0]
        assert np.allclose(R[:, 0], [1, 0, 0], atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
    tilted = [quat_to_matrix_np(lying_orientation(rng, np.array([0.0, 1, 0]), np.array([0.0, 0, 1.0]), 3.0))[0][:, 0]
              for _ in range(200)]
    ang = np.degrees(np.arccos(np.clip(np.abs(np.array(tilted)[:, 1]), 0, 1)))
    assert 1.0 < np.median(ang) < 8.0          # a few degrees off, as placed by hand


def test_matrix_to_quat_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        assert np.allclose(matrix_to_quat(quat_to_matrix_np(q)[0]), q, atol=1e-12)


def test_options_are_strict():
    with pytest.raises(FileFormatError, match="drop_hieght"):
        options_from_mapping(drop.DropOptions, {"drop_hieght": 0.2}, "scene.toml [options]")
    with pytest.raises(FileFormatError, match="drop_height"):
        options_from_mapping(drop.DropOptions, {"drop_height": "high"}, "scene.toml [options]")
    with pytest.raises(InputError, match="orientation"):
        drop.DropOptions(orientation="upside-down")
    assert options_from_mapping(drop.DropOptions, {"drop_height": 1}, "x").drop_height == 1.0
