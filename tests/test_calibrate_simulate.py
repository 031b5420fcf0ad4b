"""`gingercal calibrate restitution|sliding|rolling --simulate`: simulated vs measured with relative errors."""

from __future__ import annotations

import json
import math

import pytest

from gingercal.dem.verification.oracles import Body, ImpactCase, integrate_contact
from helpers import sphere_clump

RHO = 1094.7



def test_restitution_simulate_reports_the_lab_comparison(tmp_path, cli):
    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "drop.csv"
    csv.write_text("drop_height_mm,rebound_height_mm\n200,40.0\n200,44.0\n200,36.0\n")
    clump = sphere_clump(tmp_path / "s.clump.json")
    r = cli("calibrate", "restitution", csv, "--simulate", clump, "--materials", mats, "--repeats", "1",
            "--json", tmp_path / "r.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "Simulated vs measured" in r.stdout and "relative error" in r.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    e_bench = math.sqrt(40.0 / 200.0)
    assert doc["dem_input"] == {"restitution": pytest.approx(e_bench)}
    assert doc["measured"] == pytest.approx(0.040)
    # a sphere with the bench e as input rebounds as the contact law integrated with gravity says
    # (about 1 % below the input for this soft 20 mm sphere: gravity acts during the 3.8 ms contact)
    case = ImpactCase(Body(0.02, RHO, 2.97e6, 0.46), Body(math.inf, math.inf, 2.06e11, 0.30), e_bench, 0.482,
                      math.sqrt(2 * 9.81 * 0.2))
    ref = integrate_contact(case, gravity=9.81).restitution_achieved
    assert doc["apparent_parameter"] == pytest.approx(ref, rel=0.01)
    assert doc["apparent_parameter"] < e_bench
    assert doc["parameter_relative_error"] == pytest.approx((doc["apparent_parameter"] - e_bench) / e_bench)
    assert doc["observable_relative_error"] == pytest.approx((doc["simulated"] - 0.040) / 0.040)
    assert doc["simulation"]["materials"]["overrides_particle_steel"] == {"restitution": pytest.approx(e_bench)}


def test_rolling_simulate_uses_the_bench_geometry(tmp_path, cli):
    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "roll.csv"
    csv.write_text("release_height_mm,incline_deg,horizontal_distance_mm\n150,40,300\n150,40,320\n")
    clump = sphere_clump(tmp_path / "s.clump.json")
    r = cli("calibrate", "rolling", csv, "--simulate", clump, "--materials", mats, "--repeats", "1",
            "--set", "tilt_sd_deg=0", "--json", tmp_path / "r.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    opts = doc["simulation"]["options"]
    assert opts["release_height"] == pytest.approx(0.150) and opts["incline_deg"] == pytest.approx(40.0)
    a = math.radians(40.0)
    B = 0.15 / math.sin(a)
    mu_lab = 0.31 * math.sin(a) / (B + 0.31 * math.cos(a))
    assert doc["dem_input"]["rolling_friction"] == pytest.approx(mu_lab)
    M = doc["simulated"]
    assert doc["apparent_parameter"] == pytest.approx(M * math.sin(a) / (B + M * math.cos(a)))


def test_simulate_needs_materials(tmp_path, cli):
    csv = tmp_path / "drop.csv"
    csv.write_text("drop_height_mm,rebound_height_mm\n200,40.0\n")
    r = cli("calibrate", "restitution", csv, "--simulate", sphere_clump(tmp_path / "s.clump.json"))
    assert r.exit_code == 3 and "--materials" in r.stderr


def test_inverse_finds_the_input_that_reproduces_the_bench_and_writes_it(tmp_path, cli):
    from scipy.optimize import brentq

    from gingercal.io.materials import read_materials

    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "drop.csv"
    csv.write_text("drop_height_mm,rebound_height_mm\n200,39.5\n200,40.0\n200,40.5\n")
    clump = sphere_clump(tmp_path / "s.clump.json")
    r = cli("calibrate", "restitution", csv, "--simulate", clump, "--materials", mats, "--repeats", "2",
            "--inverse", "--update", mats, "--json", tmp_path / "inv.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "inv.json").read_text())
    assert doc["matched"] and len(doc["trials"]) >= 2
    assert abs(doc["simulated"] - 0.040) <= doc["tolerance"] + 1e-12
    # independent: the input e whose gravity-aware contact rebound is sqrt(40 / 200)
    def apparent(e):
        case = ImpactCase(Body(0.02, RHO, 2.97e6, 0.46), Body(math.inf, math.inf, 2.06e11, 0.30), e, 0.482,
                          math.sqrt(2 * 9.81 * 0.2))
        return integrate_contact(case, gravity=9.81).restitution_achieved - math.sqrt(0.2)
    e_true = brentq(apparent, 0.4, 0.5, xtol=1e-6)
    assert doc["value"] == pytest.approx(e_true, rel=0.01)
    assert doc["value"] > math.sqrt(0.2)           # above the bench formula's value
    v = read_materials(mats).contacts["particle-steel"].restitution
    assert v.value == pytest.approx(doc["value"]) and v.command == "calibrate restitution --inverse"
    assert v.ci95 is not None and v.ci95[0] < v.value < v.ci95[1]


def test_inverse_says_when_the_target_is_out_of_reach(tmp_path, cli):
    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "roll.csv"
    csv.write_text("release_height_mm,incline_deg,horizontal_distance_mm\n200,45,5000\n200,45,5100\n")
    r = cli("calibrate", "rolling", csv, "--simulate", sphere_clump(tmp_path / "s.clump.json"), "--materials",
            mats, "--repeats", "1", "--inverse", "--set", "tilt_sd_deg=0")
    # a 5 m run on a 0.6 m plate: every trial runs off the plate
    assert r.exit_code == 5 and "--inverse" in r.stderr


def test_solver_brackets_refines_and_refuses_a_saturated_response():
    from gingercal.errors import ConvergenceError
    from gingercal.scenes.inverse import Trial, _solve

    calls = []

    def f(x):
        calls.append(x)
        return Trial(x, math.tanh(3 * x), 0.0, 3)

    t = _solve(f, 0.2, 0.9, 1e-6, 1.0, (0.0, 2.0), "target", "mu")
    assert t.x == pytest.approx(math.atanh(0.9) / 3, abs=1e-5) and len(calls) < 30
    with pytest.raises(ConvergenceError, match="outside what the simulation reaches"):
        _solve(f, 0.2, 1.5, 1e-6, 1.0, (0.0, 2.0), "target", "mu")
