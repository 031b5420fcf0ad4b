"""`gingercal simulate`: result.json (statistics, inputs with hashes, engine), resume, strict scene files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gingercal.io.atomic import read_json
from gingercal.io.provenance import sha256_file
from helpers import REPOSE_CONE, scene_sets, sphere_clump

RHO = 1094.7



@pytest.fixture
def inputs(tmp_path, cli):
    mats = tmp_path / "materials.toml"
    assert cli("materials", "init", mats).exit_code == 0
    return sphere_clump(tmp_path / "sphere.clump.json"), mats


def test_simulate_drop_writes_result_and_resumes(tmp_path, cli, inputs):
    clump, mats = inputs
    out = tmp_path / "run"
    r = cli("simulate", "drop", "--clump", clump, "--materials", mats, "--repeats", "2", "--seed", "5",
            "--out", out, "--set", "max_time_after_impact=0.4", "--json", tmp_path / "copy.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "apparent_restitution_lowest" in r.stdout
    doc = read_json(out / "result.json", expected_format="gingercal.simulation")
    assert doc["format_version"] == 1 and doc["scene"] == "drop" and doc["n_repeats"] == 2
    obs = doc["observables"]["apparent_restitution_lowest"]
    vals = np.array(obs["per_repeat"])
    assert obs["mean"] == pytest.approx(vals.mean())
    assert obs["sd"] == pytest.approx(vals.std(ddof=1))
    # a sphere rebounds alike in any orientation (test_scene_drop checks the value against the oracle)
    assert np.ptp(vals) < 1e-6 * vals.mean() and 0.40 < obs["mean"] < 0.439
    prov = doc["provenance"]
    assert prov["inputs"]["clump"]["sha256"] == sha256_file(clump)
    assert prov["inputs"]["materials"]["sha256"] == sha256_file(mats)
    assert doc["engine"]["rolling_model"] == "cdt" and "own angular velocity" in doc["engine"]["rolling_convention"]
    assert doc["engine"]["time_step"]["min"] > 0
    assert doc["options"]["max_time_after_impact"] == 0.4
    assert json.loads((tmp_path / "copy.json").read_text())["scene"] == "drop"
    first = (out / "repeats" / "repeat_0001.json").read_bytes()

    # the same command again: nothing recomputed; one more repeat: only that one runs
    r2 = cli("simulate", "drop", "--clump", clump, "--materials", mats, "--repeats", "3", "--seed", "5",
             "--out", out, "--set", "max_time_after_impact=0.4")
    assert r2.exit_code == 0, r2.stderr
    doc2 = read_json(out / "result.json")
    assert doc2["resumed_repeats"] == 2 and doc2["n_repeats"] == 3
    assert (out / "repeats" / "repeat_0001.json").read_bytes() == first
    assert doc2["observables"]["apparent_restitution_lowest"]["per_repeat"][:2] == obs["per_repeat"]

    # other inputs into the same folder are refused, not mixed
    r3 = cli("simulate", "drop", "--clump", clump, "--materials", mats, "--repeats", "2", "--seed", "6", "--out", out,
             "--set", "max_time_after_impact=0.4")
    assert r3.exit_code == 3 and "other inputs" in r3.stderr


def test_scene_file_is_strict_and_sets_options(tmp_path, cli, inputs):
    clump, mats = inputs
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "gingercal.scene"\nformat_version = 1\nscene = "drop"\n[options]\ndrop_hieght = 0.1\n')
    r = cli("simulate", "--scene-file", bad, "--clump", clump, "--materials", mats, "--out", tmp_path / "o")
    assert r.exit_code == 4 and "drop_hieght" in r.stderr
    good = tmp_path / "good.toml"
    good.write_text('format = "gingercal.scene"\nformat_version = 1\nscene = "drop"\n[options]\n'
                    'drop_height = 0.1\nmax_time_after_impact = 0.3\n[engine]\nrolling_model = "epsd"\n')
    r = cli("simulate", "--scene-file", good, "--clump", clump, "--materials", mats, "--repeats", "1",
            "--out", tmp_path / "o2", "--vtk-every", "0.05")
    assert r.exit_code == 0, r.stderr
    doc = read_json(tmp_path / "o2" / "result.json")
    assert doc["options"]["drop_height"] == 0.1 and doc["engine"]["rolling_model"] == "epsd"
    assert doc["provenance"]["inputs"]["scene_file"]["sha256"] == sha256_file(good)
    assert sorted((tmp_path / "o2" / "vtk" / "repeat_0000").glob("spheres_*.vtk"))


def test_unknown_scene_and_missing_pieces_are_input_errors(tmp_path, cli, inputs):
    clump, mats = inputs
    r = cli("simulate", "bounce", "--clump", clump, "--materials", mats, "--out", tmp_path / "o")
    assert r.exit_code == 3 and "unknown scene" in r.stderr
    r = cli("simulate", "drop", "--materials", mats, "--out", tmp_path / "o")
    assert r.exit_code == 3 and "--clump" in r.stderr


# the cone of tests/helpers.py (both angle measures on any seed), rendered at 640 x 480
CONE = scene_sets(REPOSE_CONE | {"image_width": 640, "image_height": 480})


def test_simulate_repose_writes_both_angles_and_the_rendered_pile(tmp_path, cli, inputs):
    from gingercal.scenes.render import read_render_metadata

    clump = sphere_clump(tmp_path / "small.clump.json", R=0.005)
    _, mats = inputs
    out = tmp_path / "pile"
    r = cli("simulate", "repose", "--clump", clump, "--materials", mats, "--repeats", "1", "--out", out,
            *CONE)
    assert r.exit_code == 0, r.stdout + r.stderr
    doc = read_json(out / "result.json", expected_format="gingercal.simulation")
    o = doc["repeats"][0]["observables"]
    assert o["count"] <= 300 and o["pile_height"] > 0.03
    assert o["angle_positions_deg"] is not None and o["angle_image_deg"] is not None
    meta = read_render_metadata(out / "images" / "pile_0000.png")
    assert meta["px_per_mm"] > 0

    # an interrupted repeat: the settled fill was checkpointed, the repeat file is missing
    (out / "repeats" / "repeat_0000.json").unlink()
    r = cli("simulate", "repose", "--clump", clump, "--materials", mats, "--repeats", "1", "--out", out,
            *CONE)
    assert r.exit_code == 0, r.stdout + r.stderr
    again = read_json(out / "result.json")["repeats"][0]
    assert "resumed from the checkpoint after the fill" in again["flags"]
    # the engine continues a checkpoint bit-identically: the same pile
    assert again["observables"] == o
