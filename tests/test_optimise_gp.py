"""`optimise fit --method gp`: the Gaussian-process surrogate, its intervals, its leave-one-out, its solve; and the
unreachable-target exit (code 5, the reachable range named) for both methods."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.stats import qmc

pytest.importorskip("sklearn")

from gingercal.doe.gp import fit_gp  # noqa: E402
from gingercal.doe.solve import Goal, solve  # noqa: E402
from gingercal.errors import InputError  # noqa: E402


def truth(x):
    """A smooth non-quadratic response in coded units (a saturating term and a wave)."""
    return 5.0 + np.tanh(1.5 * x[:, 0]) + 0.5 * np.sin(2.0 * x[:, 1])


def _csv(path, x, y, names=("a", "b")):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*names, "y"])
        for row, v in zip(x, y):
            w.writerow([*(repr(float(u)) for u in row), repr(float(v))])
    return path


@pytest.fixture(scope="module")
def lhs_fit(tmp_path_factory):
    """A 30-run Latin hypercube of ``truth`` with noise SD 0.01 in a = 0…10, b = 100…200 (actual units)."""
    rng = np.random.default_rng(3)
    xc = qmc.LatinHypercube(d=2, rng=np.random.default_rng(1)).random(30) * 2 - 1
    y = truth(xc) + rng.normal(0, 0.01, len(xc))
    xa = np.column_stack([5 + 5 * xc[:, 0], 150 + 50 * xc[:, 1]])
    p = _csv(tmp_path_factory.mktemp("gp") / "lhs.csv", xa, y)
    return fit_gp(p, ["a", "b"], "y", levels={"a": (0.0, 10.0), "b": (100.0, 200.0)}, seed=0)


def test_gp_predicts_a_non_quadratic_response(lhs_fit):
    # 30 runs, noise SD 0.01: the GP mean must follow the truth to RMSE < 0.05 (5× the noise) at 400
    # held-out points; a quadratic cannot (its RMSE on this function is ≈ 0.1, checked below)
    held = qmc.Sobol(d=2, rng=np.random.default_rng(9)).random(512)[:400] * 2 - 1
    m = lhs_fit.model("full")
    rmse = np.sqrt(np.mean((m.predict(held) - truth(held)) ** 2))
    assert rmse < 0.05
    F = np.column_stack([np.ones(len(lhs_fit.x)), lhs_fit.x, lhs_fit.x[:, 0] * lhs_fit.x[:, 1], lhs_fit.x**2])
    beta = np.linalg.lstsq(F, lhs_fit.y, rcond=None)[0]
    Fh = np.column_stack([np.ones(len(held)), held, held[:, 0] * held[:, 1], held**2])
    assert np.sqrt(np.mean((Fh @ beta - truth(held)) ** 2)) > 2 * rmse
    # the fitted noise SD is the noise added (0.01) within a factor of 3
    assert 0.0033 < m.stats["noise_sd"] < 0.03


def test_gp_intervals_split_into_mean_and_noise(lhs_fit):
    m = lhs_fit.model("full")
    x = np.array([[0.1, -0.3], [0.9, 0.9], [-1.0, 0.2]])
    se, se_new = m.prediction_se(x), m.prediction_se(x, new_observation=True)
    # scikit-learn's predictive SD is the new-observation SD; the mean's SD leaves the white noise out (exact)
    _, sd = m.gpr.predict(x, return_std=True)
    assert np.allclose(se_new, sd, rtol=1e-12)
    assert np.allclose(se_new**2 - se**2, m.noise_var, rtol=1e-9)
    assert np.all(se < se_new)


def test_gp_leave_one_out_matches_the_refit_without_each_run(lhs_fit):
    # closed-form LOO (R&W eq. 5.12) against the brute-force oracle: condition the same fitted kernel on n − 1 runs
    m = lhs_fit.model("full")
    g = m.gpr
    K = g.kernel_(lhs_fit.x)
    yn = (lhs_fit.y - lhs_fit.y.mean()) / lhs_fit.y.std()
    for i in (0, 7, 29):
        o = np.delete(np.arange(len(yn)), i)
        w = np.linalg.solve(K[np.ix_(o, o)], K[o, i])
        mean = w @ yn[o] * lhs_fit.y.std() + lhs_fit.y.mean()
        sd = np.sqrt(K[i, i] - K[i, o] @ w) * lhs_fit.y.std()
        assert m.loo["predicted"][i] == pytest.approx(mean, rel=1e-9)
        assert m.loo["loo_sd"][i] == pytest.approx(sd, rel=1e-7)


@pytest.mark.parametrize("kernel", ["matern52", "rbf", "quadratic+matern52"])
def test_closed_form_mean_and_gradient_match_scikit_learn_and_finite_differences(lhs_fit, kernel):
    from gingercal.doe.gp import fit_gp_arrays

    m, _ = fit_gp_arrays(lhs_fit.x, lhs_fit.y, ("a", "b"), kernel=kernel, seed=0, restarts=1)
    x = qmc.Sobol(d=2, rng=np.random.default_rng(2)).random(16) * 2.2 - 1.1
    assert np.allclose(m.predict(x), m.gpr.predict(x), rtol=0, atol=1e-10)
    g = m.gradient(x)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (m.gpr.predict(x + e) - m.gpr.predict(x - e)) / (2 * h)
        assert np.allclose(g[:, j], fd, atol=1e-5)


def test_gp_gradient_matches_the_analytic_truth_where_the_fit_is_good(lhs_fit):
    m = lhs_fit.model("full")
    x = np.array([[0.0, 0.0], [0.3, -0.2]])
    g = m.gradient(x)
    # the truth's gradient: (1.5 sech²(1.5 a), cos(2 b)); the GP follows it to 0.15 in the interior
    exact = np.column_stack([1.5 / np.cosh(1.5 * x[:, 0]) ** 2, np.cos(2.0 * x[:, 1])])
    assert np.allclose(g, exact, atol=0.15)
    h = 1e-4
    fd = (m.predict(x + [h, 0]) - m.predict(x - [h, 0])) / (2 * h)
    assert np.allclose(g[:, 0], fd, atol=1e-5)


def test_gp_solve_finds_the_target_set_and_its_reachable_range(lhs_fit):
    s = solve(lhs_fit, Goal("target", 5.5), starts=8, seed=0, set_size=256)
    assert s["feasible"]
    m = lhs_fit.model("full")
    pts = np.array(s["solution_set"]["coded"])
    assert np.allclose(m.predict(pts), 5.5, atol=1e-3)
    # the truth on the GP's solution set is within 0.05 of the target (the GP's accuracy)
    assert np.max(np.abs(truth(pts) - 5.5)) < 0.05
    # intervals: normal quantile (a GP has no residual df)
    sol = s["solution"]
    lo, hi = sol["prediction_interval"]
    assert (hi - lo) / 2 == pytest.approx(1.959964 * sol["prediction_se_new"], rel=1e-5)
    assert s["interval_df"] is None
    # reachable range against a dense grid of the GP mean (the search may only beat the grid)
    g = np.linspace(-1, 1, 101)
    A, B = np.meshgrid(g, g)
    grid = m.predict(np.column_stack([A.ravel(), B.ravel()]))
    lo_r, hi_r = s["reachable"]
    assert lo_r <= grid.min() + 1e-9 and hi_r >= grid.max() - 1e-9
    assert lo_r == pytest.approx(grid.min(), abs=2e-3) and hi_r == pytest.approx(grid.max(), abs=2e-3)


def test_gp_errors(lhs_fit, tmp_path):
    with pytest.raises(InputError, match="a GP has one model"):
        lhs_fit.model("reduced")
    p = _csv(tmp_path / "few.csv", np.array([[0, 0], [1, 1], [0, 1]]), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="expected at least 4 runs"):
        fit_gp(p, ["a", "b"], "y")
    with pytest.raises(InputError, match="--gp-kernel"):
        fit_gp(p, ["a", "b"], "y", kernel="laplace")


def test_fit_method_gp_cli(cli, tmp_path, lhs_fit):
    js = tmp_path / "gp.json"
    r = cli("optimise", "fit", lhs_fit.path, "--factors", "a,b", "--response", "y", "--method", "gp",
            "--levels", "a=0:10", "--levels", "b=100:200", "--target", "5.5", "--starts", "8", "--json", js,
            "--plots", tmp_path / "plots")
    assert r.exit_code == 0, r.stdout + r.stderr
    flat = " ".join(r.stdout.split())
    assert "Gaussian-process fit" in flat and "Recommended solution (GP)" in flat and "ANOVA" not in flat
    doc = json.loads(js.read_text())
    assert doc["format"] == "gingercal.gp_fit" and doc["feasible"] is True
    assert doc["solution"]["predicted"] == pytest.approx(5.5, abs=1e-3)
    assert set(doc["gp"]["length_scales_coded"]) == {"a", "b"}
    assert {p.split("/")[-1] for p in doc["plots"]} >= {"surface_a_b.png", "predicted_vs_actual.png",
                                                         "solution_set.png"}
    r = cli("optimise", "fit", lhs_fit.path, "--factors", "a,b", "--response", "y", "--method", "gp",
            "--model", "quadratic")
    assert r.exit_code == 3 and "applies to --method rsm" in r.stderr
    r = cli("optimise", "fit", lhs_fit.path, "--factors", "a,b", "--response", "y", "--method", "kriging")
    assert r.exit_code == 3 and "expected rsm or gp" in r.stderr


@pytest.mark.parametrize("method", ["rsm", "gp"])
def test_unreachable_target_exits_5_naming_the_reachable_range(cli, tmp_path, method):
    # y = 10 + a + b (+ ±0.01) on a 3² grid in coded units: the reachable range over the box is 8 … 12
    x = np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)] + [(0, 0)] * 3, float)
    y = 10 + x[:, 0] + x[:, 1] + 0.01 * np.array([(-1) ** i for i in range(len(x))])
    p = _csv(tmp_path / "lin.csv", x, y)
    js = tmp_path / "fit.json"
    extra = ["--model", "linear"] if method == "rsm" else ["--gp-kernel", "quadratic+matern52"]
    r = cli("optimise", "fit", p, "--factors", "a,b", "--response", "y", "--method", method, *extra,
            "--target", "20", "--starts", "8", "--json", js)
    assert r.exit_code == 5, r.stdout + r.stderr
    err = " ".join(r.stderr.split())
    assert "target 20 is outside what the model reaches inside the bounds" in err
    lo, hi = json.loads(js.read_text())["solve"]["reachable"]
    assert lo == pytest.approx(8.0, abs=0.05) and hi == pytest.approx(12.0, abs=0.05)
    assert f"{lo:.6g} to {hi:.6g}" in err
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("error:")]) == 1
    assert "Target not reachable: nearest point" in " ".join(r.stdout.split())  # the tables still print
    doc = json.loads(js.read_text())
    assert doc["feasible"] is False and doc["solution"]["predicted"] == pytest.approx(hi, abs=1e-6)
