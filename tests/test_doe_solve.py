"""Numeric solve: target iso-surface, the robust recommended point, infeasible targets, min/max, intervals."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from scipy import stats

from gingercal.doe.fit import fit_results
from gingercal.doe.solve import Goal, desirability, solve
from gingercal.errors import InputError


@pytest.fixture
def bowl(tmp_path):
    """y = 1 + a² + b² (+ tiny deterministic noise) on a face-centred CCD with 5 centre points, a, b in [0, 10]."""
    coded = [(-1, -1), (1, -1), (-1, 1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1)] + [(0, 0)] * 5
    noise = [0.01, -0.01, 0.005, -0.005, 0.0, 0.008, -0.008, 0.002, 0.01, -0.01, 0.004, -0.004, 0.0]
    p = tmp_path / "bowl.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["a", "b", "y"])
        for (u, v), e in zip(coded, noise):
            w.writerow([5 + 5 * u, 5 + 5 * v, 1 + u * u + v * v + e])
    return fit_results(p, ["a", "b"], "y", model="quadratic")


def test_target_solution_set_is_the_iso_curve(bowl):
    s = solve(bowl, Goal("target", 1.5), starts=16, seed=1, set_size=256)
    assert s["feasible"]
    pts = np.array(s["solution_set"]["coded"])
    assert len(pts) > 100
    # every point is on ŷ = 1.5 inside the box, and near the true circle a² + b² = 0.5
    assert np.allclose(bowl.full.predict(pts), 1.5, atol=1e-3)
    assert np.all(np.abs(pts) <= 1 + 1e-12)
    r = np.sqrt((pts**2).sum(axis=1))
    assert np.all(np.abs(r - math.sqrt(0.5)) < 0.03)
    # the points spread around the whole circle, not one point
    ang = np.arctan2(pts[:, 1], pts[:, 0])
    assert np.histogram(ang, bins=8, range=(-math.pi, math.pi))[0].min() > 0
    assert len(s["solutions"]) >= 4


def test_recommended_point_is_the_most_robust(bowl):
    # for a² + b², a ±δ move of both factors changes y by ≈ 2δ(|a| + |b|): smallest on the axes
    s = solve(bowl, Goal("target", 1.5), starts=16, seed=1, set_size=512)
    c = s["solution"]["coded"]
    assert min(abs(c["a"]), abs(c["b"])) < 0.05
    assert max(abs(c["a"]), abs(c["b"])) == pytest.approx(math.sqrt(0.5), abs=0.03)
    assert s["solution"]["sensitivity"] <= min(s["solution_set"]["sensitivity"]) + 1e-12
    assert s["solution"]["desirability"] == pytest.approx(1.0, abs=1e-3)
    assert "smallest predicted change" in s["rule"]


def test_prediction_interval_by_formula(bowl):
    s = solve(bowl, Goal("target", 1.5), starts=8, seed=0, set_size=0)
    sol = s["solution"]
    x = np.array([sol["coded"]["a"], sol["coded"]["b"]])
    X = np.column_stack([np.ones(13), bowl.x[:, 0], bowl.x[:, 1], bowl.x[:, 0] * bowl.x[:, 1], bowl.x[:, 0] ** 2,
                         bowl.x[:, 1] ** 2])
    f = np.array([1, x[0], x[1], x[0] * x[1], x[0] ** 2, x[1] ** 2])
    e = bowl.y - X @ np.linalg.lstsq(X, bowl.y, rcond=None)[0]
    mse = e @ e / 7
    half = stats.t.ppf(0.975, 7) * math.sqrt(mse * (1 + f @ np.linalg.inv(X.T @ X) @ f))
    lo, hi = sol["prediction_interval"]
    assert lo == pytest.approx(sol["predicted"] - half, rel=1e-9)
    assert hi == pytest.approx(sol["predicted"] + half, rel=1e-9)
    # the factors are reported in actual units
    assert sol["factors"]["a"] == pytest.approx(5 + 5 * x[0])


def test_unreachable_target_gives_nearest_point(bowl):
    s = solve(bowl, Goal("target", 10.0), starts=16, seed=0)
    assert s["feasible"] is False
    assert "outside what the model reaches" in s["message"]
    # the nearest reachable value is the bowl's maximum inside the box, at a corner: ≈ 3
    assert s["nearest"]["predicted"] == pytest.approx(3.0, abs=0.02)
    assert all(abs(v) == pytest.approx(1.0) for v in s["nearest"]["coded"].values())
    s2 = solve(bowl, Goal("target", 0.2), starts=16, seed=0)
    assert not s2["feasible"] and s2["nearest"]["predicted"] == pytest.approx(1.0, abs=0.02)


def test_minimise_maximise_and_bounds(bowl):
    mn = solve(bowl, Goal("minimise"), starts=16, seed=0)
    assert mn["solution"]["factors"]["a"] == pytest.approx(5.0, abs=0.1)
    assert mn["solution"]["factors"]["b"] == pytest.approx(5.0, abs=0.1)
    mx = solve(bowl, Goal("maximise"), starts=16, seed=0, bounds={"a": (5.0, 7.5), "b": (2.5, 5.0)})
    assert mx["solution"]["factors"]["a"] == pytest.approx(7.5)
    assert mx["solution"]["factors"]["b"] == pytest.approx(2.5)
    with pytest.raises(InputError, match="not a factor"):
        solve(bowl, Goal("maximise"), bounds={"zz": (0, 1)})


def test_solve_is_reproducible(bowl):
    a = solve(bowl, Goal("target", 1.5), starts=8, seed=3, set_size=64)
    b = solve(bowl, Goal("target", 1.5), starts=8, seed=3, set_size=64)
    assert a["solution"] == b["solution"]


def test_desirability_shapes():
    g = Goal("target", 5.0)
    assert desirability(np.array([0, 2.5, 5, 7.5, 10, 11]), g, 0, 10).tolist() == [0, 0.5, 1, 0.5, 0, 0]
    assert desirability(np.array([0, 5, 10]), Goal("maximise"), 0, 10).tolist() == [0, 0.5, 1]
    assert desirability(np.array([0, 5, 10]), Goal("minimise"), 0, 10).tolist() == [1, 0.5, 0]


def test_gradient_matches_finite_differences(bowl):
    m = bowl.full
    x = np.array([[0.3, -0.4], [-0.9, 0.2]])
    g = m.gradient(x)
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (m.predict(x + e) - m.predict(x - e)) / (2 * h)
        assert np.allclose(g[:, j], fd, atol=1e-6)


def test_a_reachable_target_the_search_missed_is_found_between_the_extremes(bowl, monkeypatch):
    """If every search end point misses a target inside the reachable range, the solve bisects the
    segment between the model's extremes (ŷ is continuous on the convex box) instead of calling it
    unreachable. The search is sabotaged here: every end point is sent to the box centre, ŷ ≈ 1."""
    import gingercal.doe.solve as S

    real = S._project
    calls = []

    def broken(m, x, T, box, iters=30):
        calls.append(len(x))
        return np.zeros_like(x) if len(calls) == 1 else real(m, x, T, box, iters)

    monkeypatch.setattr(S, "_project", broken)
    s = S.solve(bowl, Goal("target", 2.0), starts=4, seed=0, set_size=0)
    assert s["feasible"] and s["solution"]["predicted"] == pytest.approx(2.0, abs=1e-6)
    lo, hi = s["reachable"]
    assert lo == pytest.approx(1.0, abs=0.02) and hi == pytest.approx(3.0, abs=0.02)


def test_plausible_region_is_where_the_mean_cannot_be_told_from_the_target(bowl):
    s = solve(bowl, Goal("target", 1.5), starts=8, seed=2, set_size=1024)
    pl = s["plausible"]
    assert pl["n_sampled"] == 1024 and pl["n"] == round(pl["fraction"] * 1024)
    # the bowl's noise is ≈ 0.008: T = 1.5 is told apart from ŷ except in a thin ring about a² + b² = 0.5 (coded);
    # its area (≈ 2π r · width) is a few % of the box (4)
    assert 0.0 < pl["fraction"] < 0.1
    # brute force on the same Sobol sample: |ŷ − T| ≤ t(0.975, df) · se
    from scipy.stats import qmc

    pts = qmc.Sobol(d=2, scramble=True, rng=np.random.default_rng(2)).random_base2(10) * 2 - 1
    q = stats.t.ppf(0.975, bowl.full.df_resid)
    ok = np.abs(bowl.full.predict(pts) - 1.5) <= q * bowl.full.prediction_se(pts)
    assert pl["n"] == int(ok.sum())
    r = np.sqrt((pts[ok] ** 2).sum(axis=1))
    assert np.all(np.abs(r - math.sqrt(0.5)) < 0.05)  # the ring, within 0.05 coded
    for j, name in enumerate(("a", "b")):
        assert pl["factor_ranges"][name] == pytest.approx([5 + 5 * pts[ok, j].min(), 5 + 5 * pts[ok, j].max()])
