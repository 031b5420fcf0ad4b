"""`gingercal optimise validate`: the solve's recommended point and a spread of its solution set simulated with
replicate seeds on the batch runner; predicted (95 % PI) vs simulated (95 % CI), error vs target, inside or not."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats

from gingercal.doe.commands import optimise_fit
from gingercal.doe.scene_task import SceneTask
from gingercal.doe.validate import SEED_OFFSET, optimise_validate, pick_points, prediction_interval
from gingercal.errors import FileFormatError, InputError
from gingercal.io.atomic import read_json
from helpers import sphere_clump

TARGETS = (("e1", "contacts.particle-particle", "restitution"), ("f3", "contacts.particle-particle", "sliding_friction"))
NOISE_SD = 0.3


def true_angle(e1: float, f3: float) -> float:
    """The 'simulated' angle of the analytic task (deg): a quadratic in e1 ∈ 0.3…0.5, f3 ∈ 0.4…0.7."""
    a, b = (e1 - 0.4) / 0.1, (f3 - 0.55) / 0.15
    return 25.0 + 1.0 * a + 3.0 * b - 0.8 * b * b


def noise(seed: int) -> float:
    return float(np.random.default_rng(seed).normal(0.0, NOISE_SD))


class AnalyticTask(SceneTask):
    """No simulation: the angle in closed form plus seeded noise (the seed of the run)."""

    def __call__(self, spec, folder):
        v = true_angle(spec.params["e1"], spec.params["f3"]) + noise(spec.seed)
        return {"response": v, "observables": {"angle_image_deg": v}, "flags": {}}



@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A face-centred CCD of the analytic angle (noise SD 0.3), fitted quadratic, solved for 25°."""
    from typer.testing import CliRunner

    from gingercal.cli.main import app

    d = tmp_path_factory.mktemp("val")
    mats = d / "materials.toml"
    assert CliRunner().invoke(app, ["materials", "init", str(mats)]).exit_code == 0
    clump = sphere_clump(d / "small.clump.json", R=0.005)
    coded = [(-1, -1), (1, -1), (-1, 1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1)] + [(0, 0)] * 5
    with open(d / "res.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["e1", "f3", "theta"])
        for i, (u, v) in enumerate(coded):
            e1, f3 = 0.4 + 0.1 * u, 0.55 + 0.15 * v
            w.writerow([e1, f3, true_angle(e1, f3) + noise(10_000 + i)])
    optimise_fit(d / "res.csv", ["e1", "f3"], "theta", model="quadratic", target=25.0, starts=8, seed=0,
                 json_path=d / "fit.json")
    return d, mats, clump


def test_points_are_the_recommended_one_then_farthest_apart(setup):
    d, _, _ = setup
    doc = read_json(d / "fit.json")
    pts = pick_points(doc, 4)
    assert [p.label for p in pts] == ["v01", "v02", "v03", "v04"]
    assert pts[0].role == "recommended" and pts[0].factors == doc["solution"]["factors"]
    C = np.array(doc["solution_set"]["coded"])
    chosen = [np.array(list(pts[0].coded.values()))]
    for p in pts[1:]:
        # brute force: the set point farthest from every point chosen so far
        far = C[np.argmax(np.min([np.linalg.norm(C - c, axis=1) for c in chosen], axis=0))]
        assert np.allclose(list(p.coded.values()), far)
        chosen.append(far)
        assert p.role == "solution set" and p.predicted == pytest.approx(25.0, abs=1e-3)
    with pytest.raises(InputError, match="--points 0"):
        pick_points(doc, 0)


def test_prediction_interval_is_the_confirmation_interval():
    # ŷ ± t(0.975, df) √(se² + σ²/n): Design-Expert's interval for the mean of n confirmation runs
    lo, hi = prediction_interval(25.0, 0.2, 0.09, 3, 7)
    half = stats.t.ppf(0.975, 7) * math.sqrt(0.04 + 0.03)
    assert (lo, hi) == (pytest.approx(25.0 - half, rel=1e-12), pytest.approx(25.0 + half, rel=1e-12))
    lo, hi = prediction_interval(25.0, 0.2, 0.09, 1, None)  # a GP: normal quantile
    assert hi - 25.0 == pytest.approx(stats.norm.ppf(0.975) * math.sqrt(0.13), rel=1e-12)


def test_validate_simulates_each_point_and_compares(tmp_path, setup):
    d, mats, clump = setup
    task = AnalyticTask("repose", str(mats), str(clump), None, TARGETS, "angle_image_deg")
    out = tmp_path / "v"
    r = optimise_validate(d / "fit.json", out, mats, clump=clump, replicates=3, points=3, seed=7, workers=0, task=task)
    assert r.report.ok and len(r.report.finished) == 9 and r.target == 25.0
    doc = read_json(d / "fit.json")
    tq = stats.t.ppf(0.975, doc["solve"]["interval_df"])
    for i, p in enumerate(r.points):
        e1, f3 = p["factors"]["e1"], p["factors"]["f3"]
        seeds = [7 + 1000 * rep + SEED_OFFSET + i + 1 for rep in (1, 2, 3)]
        vals = [true_angle(e1, f3) + noise(s) for s in seeds]  # what each run returned, recomputed here
        assert p["values"] == pytest.approx(vals, rel=1e-12) and p["n"] == 3
        mean, sd = float(np.mean(vals)), float(np.std(vals, ddof=1))
        assert p["simulated_mean"] == pytest.approx(mean, rel=1e-12)
        h = stats.t.ppf(0.975, 2) * sd / math.sqrt(3)
        assert p["simulated_ci95"] == pytest.approx([mean - h, mean + h], rel=1e-12)
        assert p["error_vs_target_percent"] == pytest.approx(100 * (mean - 25.0) / 25.0, rel=1e-9)
        half = tq * math.sqrt(_se(doc, p) ** 2 + doc["solve"]["noise_var"] / 3)
        assert p["prediction_interval"] == pytest.approx([p["predicted"] - half, p["predicted"] + half], rel=1e-9)
        assert p["inside_pi"] == (p["prediction_interval"][0] <= mean <= p["prediction_interval"][1])
        # the analytic truth is exactly quadratic: the noise-free value is 25 within the model's accuracy
        assert true_angle(e1, f3) == pytest.approx(25.0, abs=0.5)
        assert read_json(out / "runs" / (p["label"] + "_rep2") / "result.json")["seed"] == seeds[1]
    assert sum(p["inside_pi"] for p in r.points) >= 2  # a 95 % interval: 3 of 3 expected, 2 allowed
    js = read_json(out / "optimise_validate.json", expected_format="gingercal.optimise_validate")
    assert js["points"][0]["role"] == "recommended" and js["provenance"]["command"] == "optimise validate"
    assert (out / "validation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a rerun does no work
    r2 = optimise_validate(d / "fit.json", out, mats, clump=clump, replicates=3, points=3, seed=7, workers=0,
                           task=task)
    assert r2.report.finished == [] and len(r2.report.skipped) == 9
    assert [p["simulated_mean"] for p in r2.points] == [p["simulated_mean"] for p in r.points]
    # design responses that were means of 3 runs: the 3 validation runs are one such observation
    r3 = optimise_validate(d / "fit.json", out, mats, clump=clump, replicates=3, points=3, seed=7, workers=0,
                           task=task, design_replicates=3)
    for p, q in zip(r.points, r3.points):
        assert q["n_observations"] == 1.0
        half = tq * math.sqrt(_se(doc, q) ** 2 + doc["solve"]["noise_var"])
        assert q["prediction_interval"][1] - q["predicted"] == pytest.approx(half, rel=1e-9)
        assert q["prediction_interval"][1] > p["prediction_interval"][1]


def _se(doc, p):
    """The standard error of the mean prediction stored for point p (recommended or a solution-set point)."""
    if p["role"] == "recommended":
        return doc["solution"]["prediction_se"]
    ss = doc["solution_set"]
    i = int(np.argmin(np.linalg.norm(np.array(ss["coded"]) - np.array(list(p["coded"].values())), axis=1)))
    return ss["prediction_se"][i]


def test_validate_refuses_what_it_cannot_validate(tmp_path, setup, cli):
    d, mats, clump = setup
    doc = read_json(d / "fit.json")
    bad = dict(doc, feasible=False)
    (tmp_path / "inf.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match="not reachable"):
        optimise_validate(tmp_path / "inf.json", tmp_path / "o", mats, clump=clump, workers=0)
    nos = {k: v for k, v in doc.items() if k not in ("solve", "solution")}
    (tmp_path / "nos.json").write_text(json.dumps(nos))
    r = cli("optimise", "validate", tmp_path / "nos.json", "--out", tmp_path / "o", "--materials", mats,
            "--clump", clump, "--workers", "0")
    assert r.exit_code == 3 and "holds no solve" in r.stderr
    r = cli("optimise", "validate", mats, "--out", tmp_path / "o", "--materials", mats, "--clump", clump)
    assert r.exit_code == 4
    (tmp_path / "x.json").write_text('{"format": "x"}')
    with pytest.raises(FileFormatError, match="expected the --json of 'gingercal optimise fit'"):
        optimise_validate(tmp_path / "x.json", tmp_path / "o", mats, clump=clump)
    r = cli("optimise", "validate", d / "fit.json", "--out", tmp_path / "o", "--materials", mats, "--clump", clump,
            "--replicates", "0")
    assert r.exit_code == 3 and "--replicates 0" in r.stderr
    assert not (tmp_path / "o" / "runs").exists()


# a 70 mm cylinder of 100 spheres of 5 mm: 1–2 s a run, a pile with both flanks (as tests/test_optimise_run.py)
OPTS = {"cylinder_diameter": 0.07, "cylinder_height": 0.12, "count": 100, "image_width": 480, "image_height": 360,
        "fill_time_max": 1.0, "pile_time_max": 1.5}


def test_validate_cli_runs_the_reduced_repose_scene(tmp_path, setup, cli):
    d, mats, clump = setup
    sets = [a for k, v in OPTS.items() for a in ("--set", f"{k}={v}")]
    js = tmp_path / "val.json"
    r = cli("optimise", "validate", d / "fit.json", "--out", tmp_path / "v", "--materials", mats, "--clump", clump,
            "--points", "2", "--replicates", "1", "--workers", "0", *sets, "--json", js)
    assert r.exit_code == 0, r.stdout + r.stderr
    flat = " ".join(r.stdout.split())
    assert "Validation of the solution (angle_image_deg) vs target 25" in flat
    assert "2 run(s) finished" in flat
    doc = read_json(js, expected_format="gingercal.optimise_validate")
    assert [p["label"] for p in doc["points"]] == ["v01", "v02"]
    for p in doc["points"]:
        sims = [read_json(tmp_path / "v" / "runs" / f"{p['label']}{s}" / "simulation" / "result.json")
                for s in ("",)]
        vals = [s["repeats"][0]["observables"]["angle_image_deg"] for s in sims]
        # a reduced pile may have no measurable flank: left out of the mean, and said so
        assert p["values"] == pytest.approx([v for v in vals if v is not None], rel=1e-12)
        assert len(p["missing"]) == sum(v is None for v in vals)
        assert all("no angle_image_deg" in m for m in p["missing"])
        # the run's materials hold the point's factor values
        mt = (tmp_path / "v" / "runs" / p["label"] / "materials.toml").read_text()
        assert repr(p["factors"]["e1"]) in mt
    assert all(p["simulated_ci95"] is None for p in doc["points"])  # one replicate: no t interval
    assert sum(p["n"] for p in doc["points"]) >= 1
    r = cli("optimise", "validate", d / "fit.json", "--out", tmp_path / "v", "--materials", mats, "--clump", clump,
            "--points", "2", "--replicates", "1", "--workers", "0", *sets)
    assert r.exit_code == 0 and "0 run(s) finished, 2 already done" in " ".join(r.stdout.split())


def test_validate_a_gp_fit_uses_the_normal_quantile(tmp_path, setup):
    pytest.importorskip("sklearn")
    d, mats, clump = setup
    optimise_fit(d / "res.csv", ["e1", "f3"], "theta", method="gp", target=25.0, starts=4, seed=0,
                 json_path=tmp_path / "gp.json")
    doc = read_json(tmp_path / "gp.json", expected_format="gingercal.gp_fit")
    assert doc["solve"]["interval_df"] is None
    task = AnalyticTask("repose", str(mats), str(clump), None, TARGETS, "angle_image_deg")
    r = optimise_validate(tmp_path / "gp.json", tmp_path / "v", mats, clump=clump, replicates=2, points=2, seed=3,
                          workers=0, task=task)
    p = r.points[0]
    assert p["factors"] == doc["solution"]["factors"]
    half = stats.norm.ppf(0.975) * math.sqrt(doc["solution"]["prediction_se"] ** 2 + doc["solve"]["noise_var"] / 2)
    assert p["prediction_interval"] == pytest.approx([p["predicted"] - half, p["predicted"] + half], rel=1e-9)
    assert read_json(tmp_path / "v" / "optimise_validate.json")["provenance"]["parameters"]["method"] == "gp"
