"""`calibrate pp-restitution|pp-sliding|pp-rolling --simulate`: the bench value on the particle-particle pair."""

from __future__ import annotations

import json

import pytest

from gingercal.bench.formulas import restitution_two_incline, rolling_friction_plate_exit
from helpers import sphere_clump

RHO = 1094.7



def test_pp_rolling_simulate_puts_the_bench_value_on_the_particle_particle_pair(tmp_path, cli):
    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "pp_roll.csv"
    csv.write_text("z3_mm\n170\n180\n175\n")
    clump = sphere_clump(tmp_path / "s.clump.json")
    r = cli("calibrate", "pp-rolling", csv, "--plate-height-mm", "320", "--simulate", clump, "--materials", mats,
            "--repeats", "1", "--set", "bed=\"plate\"", "--set", "aim_radius=0", "--set", "tilt_sd_deg=0",
            "--json", tmp_path / "r.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "Simulated vs measured" in r.stdout and "particle-particle" in r.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    mu_bench = float(rolling_friction_plate_exit(0.175, 0.2, 0.32))
    assert doc["dem_input"] == {"rolling_friction": pytest.approx(mu_bench)}
    assert doc["dem_input_pair"] == "particle-particle"
    sim = doc["simulation"]
    pp = [p for p in sim["materials"]["pairs"] if p["a"] == p["b"]][0]
    assert pp["rolling_friction"] == pytest.approx(mu_bench)
    assert sim["options"]["plate_height"] == pytest.approx(0.32)        # the bench's Q, not the default
    z3 = doc["simulated"]
    assert doc["apparent_parameter"] == pytest.approx(float(rolling_friction_plate_exit(z3, 0.2, 0.32)))
    assert doc["measured"] == pytest.approx(0.175)


def test_pp_restitution_simulate_reports_both_landings(tmp_path, cli):
    mats = tmp_path / "m.toml"
    assert cli("materials", "init", mats).exit_code == 0
    csv = tmp_path / "two.csv"
    csv.write_text("z1_mm,z2_mm\n160,240\n170,250\n")
    clump = sphere_clump(tmp_path / "s.clump.json")
    r = cli("calibrate", "pp-restitution", csv, "--simulate", clump, "--materials", mats, "--repeats", "1",
            "--set", "bed=\"plate\"", "--set", "aim_radius=0", "--set", "orientation=\"fixed\"",
            "--json", tmp_path / "r.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "landing_distance_2" in r.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    e_bench = float(restitution_two_incline(0.165, 0.245, 0.2, 0.2, 0.5))
    assert doc["dem_input"] == {"restitution": pytest.approx(e_bench)}
    p = doc["partner_observable"]
    assert p["measured"] == pytest.approx(0.245)
    z1 = doc["simulated"]
    assert doc["apparent_parameter"] == pytest.approx(float(restitution_two_incline(z1, p["simulated"], 0.2, 0.2, 0.5)))


def test_pp_tests_have_no_inverse(tmp_path):
    from gingercal.errors import InputError
    from gingercal.scenes.inverse import invert_bench

    csv = tmp_path / "s.csv"
    csv.write_text("critical_angle_deg\n30\n")
    with pytest.raises(InputError, match="angle of repose"):
        invert_bench("pp-sliding", csv, tmp_path / "x.json", tmp_path / "m.toml")
