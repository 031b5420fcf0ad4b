"""The pp-roll scene: a sphere rolls down a ginger incline, leaves its end and lands where its exit flight predicts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gingercal.bench.formulas import rolling_friction_plate_exit
from gingercal.dem.settings import EngineSettings
from gingercal.dem.state import ClumpTemplate
from gingercal.errors import InputError
from gingercal.io.materials import default_materials
from gingercal.scenes import pp_roll
from gingercal.scenes.base import pieces_from, repeat_rng, scene_materials
from gingercal.scenes.bed import particle_particle_materials
from gingercal.scenes.flight import ballistic_landing
from gingercal.scenes.runner import run_scene

RHO = 1094.7
R = 0.02


def sphere():
    return pieces_from(ClumpTemplate.sphere(R, RHO))[0]


def test_sphere_on_a_smooth_ginger_incline_lands_where_the_ballistic_fall_from_its_exit_predicts():
    # rolling resistance 0 and mu 0.549 > (2/7) tan 45: the sphere rolls without slip, no loss
    mats = particle_particle_materials(scene_materials(default_materials()), {"rolling_friction": 0.0})
    opts = pp_roll.PpRollOptions(bed="plate", aim_radius=0.0, tilt_sd_deg=0.0)
    res = pp_roll.run_repeat(sphere(), mats, opts, EngineSettings(), repeat_rng(5, 0))
    assert not res.flags
    assert res.info["release_height_actual"] == pytest.approx(0.2, abs=1e-5)
    sep = res.info["separation"]
    com, v = np.array(sep["com"]), np.array(sep["velocity"])
    _, d = ballistic_landing(com, v, com[2] - R)            # lands when its centre is R above the floor
    z3 = res.observables["landing_distance"]
    assert z3 == pytest.approx(com[0] + d[0] - res.info["plate_end"][0], rel=0.01)
    # energy: rolling without slip, v^2 = (10/7) g (drop of the centre), within 1 %
    drop = res.info["release_com"][2] - com[2]
    assert float(v @ v) == pytest.approx(10 / 7 * 9.81 * drop, rel=0.01)
    # the corrected lab formula on the simulated Z3 (it neglects the rotational energy, so a lossless
    # rolling sphere shows mu_r > 0: the convention that cancels in calibration)
    assert res.observables["apparent_rolling_friction"] == pytest.approx(
        float(rolling_friction_plate_exit(z3, 0.2, 0.3)))
    assert 0.05 < res.observables["apparent_rolling_friction"] < 0.3
    assert res.observables["exit_angle_deg"] == pytest.approx(45.0, abs=2.0)


def test_a_sphere_that_cannot_roll_or_slide_stops_on_the_incline():
    # cdt resistance mu_r 1.5 > tan 45 and mu 2 > tan 45: it stays where it was set down
    mats = particle_particle_materials(scene_materials(default_materials()),
                                       {"rolling_friction": 1.5, "sliding_friction": 2.0})
    opts = pp_roll.PpRollOptions(bed="lattice", aim_radius=0.0, tilt_sd_deg=0.0, max_time=1.0)
    res = pp_roll.run_repeat(sphere(), mats, opts, EngineSettings(), repeat_rng(5, 0))
    assert "stopped on the incline" in res.flags
    assert math.isnan(res.observables["landing_distance"]) and math.isnan(res.observables["apparent_rolling_friction"])
    # set down touching the lattice with its contact point D above the plate end, as near as the bumps allow:
    # the contact jumps from one bed sphere to the next as the piece moves, so within one pitch
    assert res.info["release_height_actual"] == pytest.approx(0.2, abs=opts.bed_lattice_pitch)


def test_run_scene_writes_and_resumes_a_pp_roll_repeat(tmp_path):
    mats = particle_particle_materials(scene_materials(default_materials()), {"rolling_friction": 0.0})
    opts = {"bed": "plate", "aim_radius": 0.0, "tilt_sd_deg": 0.0}
    a = run_scene("pp-roll", ClumpTemplate.sphere(R, RHO), mats, opts, repeats=1, seed=2, out=tmp_path)
    b = run_scene("pp-roll", ClumpTemplate.sphere(R, RHO), mats, opts, repeats=1, seed=2, out=tmp_path)
    assert b.resumed == 1
    assert b.summary["landing_distance"].mean == pytest.approx(a.summary["landing_distance"].mean)
    doc = a.to_json()
    assert doc["scene"] == "pp-roll" and "convention" in doc["geometry"]


def test_options_are_checked():
    with pytest.raises(InputError, match="beyond the plate"):
        pp_roll.PpRollOptions(release_height=0.5)
    with pytest.raises(InputError, match="long_axis"):
        pp_roll.PpRollOptions(long_axis="diagonal")
