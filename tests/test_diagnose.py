"""gingercal diagnose: study files, the statistics, and reduced twin experiments (two effects and a null).

The reduced twins use a single ginger sphere dropped on steel from 150 and 500 mm (calibration) and 30 mm (held out) (deterministic: the simulation
noise is zero, the measurement noise is what the twin adds), the particle-steel restitution re-fitted.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gingercal.diagnose import analysis as A
from gingercal.diagnose.effects import LIBRARY
from gingercal.diagnose.run import (DECISIVE_Z, DiagnoseOptions, _deciding_line, diagnose, extra_test_menu, make_plan,
                                    separation)
from gingercal.diagnose.study import read_study, write_study
from gingercal.diagnose.twin import make_twin
from gingercal.errors import FileFormatError, InputError
from helpers import sphere_clump

RHO = 1100.0



def drop_template(tmp_path, cli=None) -> object:
    mats = tmp_path / "materials.toml"
    if cli is None:
        from typer.testing import CliRunner

        from gingercal.cli.main import app

        assert CliRunner().invoke(app, ["materials", "init", str(mats)]).exit_code == 0
    else:
        assert cli("materials", "init", mats).exit_code == 0
    sphere_clump(tmp_path / "s.clump.json", R=0.015, rho=RHO)
    obs = []
    for name, h, role in (("drop_150", 0.15, "calibration"), ("drop_500", 0.5, "calibration"),
                          ("drop_30", 0.03, "holdout")):
        obs.append(f"""
[[observation]]
name = "{name}"
scene = "drop"
observable = "rebound_height_com"
role = "{role}"
spread = false
options = {{ drop_height = {h}, max_time_after_impact = 0.5, sample_interval = 0.004 }}
data = {{ mean = 0.05, sd = 0.002, n = 30 }}
""")
    (tmp_path / "t.toml").write_text("""
format = "gingercal.study"
format_version = 1
materials = "materials.toml"
clump = "s.clump.json"
[simulation]
repeats = 3
seed = 2
refit = ["particle-steel.restitution"]
""" + "".join(obs))
    return read_study(tmp_path / "t.toml")


def needs_engine(*fields):
    from gingercal.dem.contact_params import PairSpec
    from gingercal.dem.settings import EngineSettings

    have = {f.name for f in dataclasses.fields(EngineSettings)} | {f.name for f in dataclasses.fields(PairSpec)}
    missing = [f for f in fields if f not in have]
    return pytest.mark.skipif(bool(missing), reason=f"engine lacks {missing}")


# -- the study file --------------------------------------------------------------------------------


def test_study_file_errors_name_the_key(tmp_path, cli):
    drop_template(tmp_path, cli)
    text = (tmp_path / "t.toml").read_text()
    cases = {
        "typo": text.replace("[simulation]", "[simulation]\nrepeatz = 3"),
        "role": text.replace('role = "holdout"', 'role = "test"'),
        "observable": text.replace('observable = "rebound_height_com"', 'observable = "bounce"', 1),
        "file": text.replace('clump = "s.clump.json"', 'clump = "missing.clump.json"'),
        "data": text.replace("data = { mean = 0.05, sd = 0.002, n = 30 }", "data = { mean = 0.05 }", 1),
        "statistic": text.replace("spread = false", 'spread = false\nstatistic = "mode"', 1),
        "median": text.replace("spread = false", 'spread = false\nstatistic = "median"', 1),
        "repeats": text.replace("spread = false", "spread = false\nrepeats = 2", 1),
    }
    expect = {"typo": "repeatz", "role": "'test'", "observable": "bounce", "file": "does not exist", "data": "values",
              "statistic": "'mode', expected mean, median or fraction", "median": "needs the repeats",
              "repeats": r"'drop_150'.repeats \(simulation repeats\) must be an integer >= 3"}
    for k, t in cases.items():
        p = tmp_path / f"{k}.toml"
        p.write_text(t)
        with pytest.raises(FileFormatError, match=expect[k]):
            read_study(p)


def test_study_reads_a_bench_csv_with_units(tmp_path, cli, samples):
    s = read_study(samples / "diagnose" / "study.toml")
    o = {x.name: x for x in s.observations}
    assert o["restitution"].measured.n == 30
    assert o["restitution"].measured.mean == pytest.approx(0.0386, abs=1e-6)  # mm -> m
    assert o["restitution"].measured.noise_sd == pytest.approx(0.001)
    assert o["sliding"].measured.mean == pytest.approx(25.75, abs=1e-9)


def test_median_statistic_reads_writes_and_has_a_bootstrap_error(tmp_path, cli):
    text = drop_template(tmp_path, cli) and (tmp_path / "t.toml").read_text()
    vals = ", ".join(str(0.001 * k) for k in range(1, 31))
    p = tmp_path / "m.toml"
    p.write_text(text.replace("spread = false", 'spread = false\nstatistic = "median"', 1)
                 .replace("data = { mean = 0.05, sd = 0.002, n = 30 }", f"data = {{ values = [{vals}] }}", 1))
    s = read_study(p)
    assert [o.statistic for o in s.observations] == ["median", "mean", "mean"]
    assert read_study(write_study(tmp_path / "again.toml", s)).observations[0].statistic == "median"
    from gingercal.diagnose.run import _stat_defs

    assert [d.label for d in _stat_defs(s)] == ["drop_150 (median)", "drop_500", "drop_30"]
    assert all(d.location for d in _stat_defs(s))
    # a heavy-tailed sample: the median follows the typical repeat, its bootstrap SE is that of a median
    se = [A.repeat_stats(np.random.default_rng(k).normal(0.0, 1.0, 400), np.random.default_rng(100 + k))["se_median"]
          for k in range(20)]
    assert np.mean(se) == pytest.approx(1.2533 / 20, rel=0.08)  # asymptotic sqrt(pi/2) sigma / sqrt(n)
    y = np.concatenate([np.full(11, 1e-3), [0.1]])
    st = A.repeat_stats(y, np.random.default_rng(5))
    assert st["median"] == pytest.approx(1e-3) and st["mean"] > 8e-3


def test_fraction_statistic_counts_the_repeats_beyond_its_threshold(tmp_path, cli):
    from gingercal.diagnose.run import _measured_stats, _sim_vectors, _stat_defs

    text = drop_template(tmp_path, cli) and (tmp_path / "t.toml").read_text()
    vals = ", ".join(str(0.001 * k) for k in range(1, 31))
    values = 'data = {{ values = [{}] }}'.format(vals)
    p = tmp_path / "f.toml"
    p.write_text(text.replace("spread = false", 'spread = false\nstatistic = "fraction"\nthreshold = 0.0205', 1)
                 .replace("data = { mean = 0.05, sd = 0.002, n = 30 }", values, 1))
    s = read_study(p)
    o = s.observations[0]
    assert (o.statistic, o.threshold) == ("fraction", 0.0205)
    again = read_study(write_study(tmp_path / "again.toml", s)).observations[0]
    assert (again.statistic, again.threshold) == ("fraction", 0.0205)
    defs = _stat_defs(s)
    assert defs[0].label == "drop_150 (fraction > 0.0205 m)" and defs[0].location
    st = _measured_stats(o, np.random.default_rng(0))
    assert st["fraction"] == pytest.approx(10 / 30)  # 0.021 ... 0.030
    assert st["se_fraction"] == pytest.approx(((12 / 34) * (22 / 34) / 34) ** 0.5)  # Agresti-Coull
    # all on one side: the fraction is 1, its SE still that of 30 binomial repeats
    f, se = A.fraction_beyond(np.full(30, 0.5), 0.1)
    assert f == 1.0 and se == pytest.approx(((32 / 34) * (2 / 34) / 34) ** 0.5)
    # with measurement noise, what the noisy bench would count: a repeat at the threshold counts half
    assert A.fraction_beyond(np.array([0.1, 0.1]), 0.1, noise=0.01)[0] == pytest.approx(0.5)
    assert A.fraction_beyond(np.array([0.0, 1.0]), 0.1, noise=0.01)[0] == pytest.approx(0.5)
    y, se, _ = _sim_vectors(defs, {"drop_150": np.linspace(0.001, 0.03, 30), "drop_500": np.ones(3),
                                   "drop_30": np.ones(3)}, np.random.default_rng(1), {"drop_150": 0.0})
    assert y[0] == pytest.approx(10 / 30) and y[1] == 1.0
    # a threshold without the fraction, a fraction without threshold or without the repeats: one clear line each
    cases = [("threshold = 0.0205\n", "", "needs threshold"),
             ('statistic = "fraction"\n', "", "only read with statistic"),
             (values, "data = { mean = 0.05, sd = 0.002, n = 30 }", "needs the repeats")]
    for old, new, msg in cases:
        q = tmp_path / "bad.toml"
        q.write_text(p.read_text().replace(old, new, 1))
        with pytest.raises((FileFormatError, InputError), match=msg):
            read_study(q)


def test_an_observation_can_have_repeats_of_its_own(tmp_path, cli):
    # the cheap, scattered tests get more simulated repeats than the study's; the plan counts them, the
    # evaluator runs them, the study file keeps them, and the other observations' runs (cache keys) stay the same
    from gingercal.diagnose.model import Evaluator, ModelSpec, Point

    s0 = drop_template(tmp_path, cli)
    p = tmp_path / "r.toml"
    p.write_text((tmp_path / "t.toml").read_text().replace("spread = false", "spread = false\nrepeats = 5", 1))
    s = read_study(p)
    assert s.observation_repeats == (5, 3, 3) and s0.observation_repeats == (3, 3, 3)
    assert read_study(write_study(tmp_path / "again.toml", s)).observation_repeats == (5, 3, 3)
    opts = DiagnoseOptions(effects=("speed_restitution",), levels=3, verify=0, extra_tests=False)
    assert make_plan(s, opts, ["speed_restitution"], 0).per_point == 11
    cache = tmp_path / "cache"
    ev = Evaluator(ModelSpec.of(s, cache), s.observations, s.observation_repeats, s.seed, cache)
    ev0 = Evaluator(ModelSpec.of(s0, cache), s0.observations, s0.repeats, s0.seed, cache)
    pt = Point("baseline")
    assert [ev._spec(i, pt, r, s.seed).folder_name for i, r in zip(range(3), ev.repeats)][1:] == \
        [ev0._spec(i, pt, 3, s0.seed).folder_name for i in range(3)][1:]
    res = ev.run([pt], observations=[0])
    assert res[("baseline", "drop_150")].shape == (5,) and ev.simulations == 5
    with pytest.raises(ValueError, match="2 repeat counts for 3"):
        Evaluator(ModelSpec.of(s, cache), s.observations, (3, 3), s.seed, cache)


def test_refit_prior_is_the_calibration_ci(tmp_path, cli):
    # prior SD = (high - low) / (2 · 1.96) from the study's refit_ci95, else the materials' ci95, else
    # refit_prior × value (0.25 × 0.439 = 0.10975)
    from gingercal.diagnose.model import refit_prior_sd

    drop_template(tmp_path, cli)
    assert refit_prior_sd(read_study(tmp_path / "t.toml"))["particle-steel.restitution"][0] == pytest.approx(0.10975)
    mats = tmp_path / "materials.toml"
    m = mats.read_text()
    m = m.replace("[contacts.particle-steel.restitution]\nvalue = 0.439\n",
                  "[contacts.particle-steel.restitution]\nvalue = 0.439\nci95 = [0.429, 0.449]\n")
    assert "ci95" in m
    mats.write_text(m)
    sd, src = refit_prior_sd(read_study(tmp_path / "t.toml"))["particle-steel.restitution"]
    assert sd == pytest.approx(0.02 / 3.919928, rel=1e-6) and src == "materials ci95"
    text = (tmp_path / "t.toml").read_text()
    p = tmp_path / "ci.toml"
    p.write_text(text.replace("[simulation]", '[simulation]\nrefit_ci95 = { "particle-steel.restitution" = [0.40, 0.44] }'))
    st = read_study(p)
    assert refit_prior_sd(st)["particle-steel.restitution"] == (pytest.approx(0.04 / 3.919928, rel=1e-6),
                                                                "study refit_ci95")
    assert read_study(write_study(tmp_path / "w.toml", st)).refit_ci95 == st.refit_ci95
    for bad, msg in (('{ "particle-steel.restitution" = [0.44, 0.40] }', "low < high"),
                     ('{ "particle-steel.sliding_friction" = [0.4, 0.5] }', "not in simulation.refit")):
        p.write_text(text.replace("[simulation]", f"[simulation]\nrefit_ci95 = {bad}"))
        with pytest.raises(FileFormatError, match=msg):
            read_study(p)


def test_cli_reports_a_bad_study_in_one_line(tmp_path, cli):
    p = tmp_path / "bad.toml"
    p.write_text('format = "gingercal.study"\nformat_version = 1\n')
    r = cli("diagnose", "run", p, "--out", tmp_path / "o")
    assert r.exit_code == 4
    assert "materials" in r.stderr and "Traceback" not in r.stderr


# -- the statistics ----------------------------------------------------------------------------------


def test_surface_recovers_a_quadratic_and_its_error():
    u = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.column_stack([1 + 2 * u - 0.5 * u ** 2, 3 * u])
    se = np.full_like(y, 0.01)
    s = A.Surface.fit(u, y, se)
    p, pse = s.predict(1.5)
    assert p == pytest.approx([1 + 3 - 0.5 * 2.25, 4.5], abs=1e-9)
    assert np.all(pse > 0) and np.all(pse < 0.02)


def test_refit_finds_the_parameter_and_a_profile_interval():
    # two calibration statistics y = 2 s + θ and y = -s + θ (θ0 = 1, Δθ free): the truth s = 0.3, Δθ = 0.1
    u = np.linspace(0, 1, 4)
    Y = np.column_stack([2 * u + 1.0, -u + 1.0, 4 * u + 1.0])
    SE = np.full_like(Y, 1e-4)
    lin = A.Linearisation(np.array([1.0, 1.0, 1.0]), np.full(3, 1e-4), np.ones((3, 1)), np.zeros((3, 1)),
                          np.array([1.0]), np.array([10.0]), np.array([-5.0]), np.array([5.0]))
    y = np.array([2 * 0.3 + 1.1, -0.3 + 1.1, 4 * 0.3 + 1.1])
    sig = np.full(3, 0.01)
    cal = np.array([True, True, False])
    f = A.fit_candidate("x", y, sig, cal, lin, A.Surface.fit(u, Y, SE), grid=201)
    assert f.u == pytest.approx(0.3, abs=2e-3)
    assert f.dtheta[0] == pytest.approx(0.1, abs=3e-3)
    assert f.u_ci[0] < 0.3 < f.u_ci[1] and f.u_ci[1] - f.u_ci[0] < 0.05
    assert abs(f.z[2]) < 1.5  # the held-out statistic is predicted
    base = A.fit_candidate("baseline", y, sig, cal, lin, None)
    assert A.score(f, base) > 100


def test_localise_finds_a_narrow_simulated_spread():
    rng = np.random.default_rng(0)
    m = rng.normal(10, 2, 60)
    s = rng.normal(10, 0.5, 60)
    d = A.localise(m, s, rng)
    assert d["spread_ratio"] < 0.5 and d["spread_p"] < 1e-6
    assert d["differs"][0] and d["differs"][-1] and not d["differs"][2]  # the tails differ, the median not


def test_budget_drops_parts_in_order(tmp_path, cli):
    s = drop_template(tmp_path, cli)
    opts = DiagnoseOptions(effects=("speed_restitution", "population"), levels=4, budget=9 * 13)
    plan = make_plan(s, opts, list(opts.effects), sum(o.repeats or s.repeats for o in extra_test_menu(s)))
    assert plan.needed <= 117 and plan.dropped[0] == "extra tests"
    with pytest.raises(InputError, match="budget"):
        make_plan(s, dataclasses.replace(opts, budget=5), list(opts.effects), 0)


def test_extra_tests_vary_every_prototype_and_say_what_they_keep(tmp_path, cli):
    s = drop_template(tmp_path, cli)
    lying = dataclasses.replace(s.observations[0], name="drop_900_lying", repeats=30,
                                options={"drop_height": 0.9, "orientation": "lying"})
    s = dataclasses.replace(s, observations=(*s.observations, lying))
    menu = extra_test_menu(s)
    titles = [o.note for o in menu]
    assert len(set(titles)) == len(titles)
    # the template's three drops share their conditions: one set of heights from them, one from the lying drop
    assert sum(t.startswith("drop from 800 mm") for t in titles) == 2
    by = {o.note: o for o in menu}
    ly = by["drop from 800 mm (orientation lying)"]
    assert ly.options == {"drop_height": 0.8, "orientation": "lying"} and ly.repeats == 30
    kept = next(t for t in titles if t.startswith("drop from 800 mm") and "lying" not in t)
    assert "max_time_after_impact 0.5" in kept and by[kept].repeats is None
    assert all(o.role == "holdout" for o in menu)


def test_separation_and_the_repeats_that_decide():
    a = {"n": 30, "mean": 1.0, "se_mean": 0.1, "sd": 0.5, "se_sd": 0.08}
    b = {"n": 30, "mean": 1.4, "se_mean": 0.1, "sd": 0.5, "se_sd": 0.08}
    z, need = separation(a, b, 0.1, 30, "mean")
    assert z == pytest.approx(0.4 / np.sqrt(0.03))
    # every SE shrinks as 1/sqrt(n): at the repeats it names, the separation is exactly decisive
    k = np.sqrt(30 / need)
    assert 0.4 / np.sqrt(3 * (0.1 * k) ** 2) == pytest.approx(DECISIVE_Z)
    assert separation(a, b, 0.08, 30, "sd") == (0.0, np.inf)


def test_the_deciding_line_says_why_no_test_was_named():
    plan = dataclasses.make_dataclass("P", ["extra_tests"])(True)
    opts = DiagnoseOptions()
    weak = {"test": "drop from 100 mm", "statistic": "sd", "separation_z": 1.5, "bench_repeats": 30,
            "repeats_for_decisive": 120}
    line = _deciding_line([weak], plan, opts, 3)
    assert "no extra test of the menu tells them apart" in line and "about 120 repeats" in line
    strong = dict(weak, separation_z=4.2)
    assert "run the discriminating test named below: drop from 100 mm" in _deciding_line([strong], plan, opts, 3)
    assert "--no-extra-tests" in _deciding_line([], plan, dataclasses.replace(opts, extra_tests=False), 3)
    assert "raise --budget" in _deciding_line([], dataclasses.replace(plan, extra_tests=False), opts, 3)
    assert "no test under other conditions" in _deciding_line([], plan, opts, 0)


def test_every_effect_has_bounds_and_a_story():
    for e in LIBRARY.values():
        assert e.lower < e.upper and len(e.story) > 40
        v = e.levels(4)
        assert v.min() >= e.lower - 1e-12 and v.max() <= e.upper + 1e-12
        if e.off is not None:
            assert e.off in v


# -- reduced twins --------------------------------------------------------------------------------
# slow (about 40 s each alone, 100 s on a loaded machine): they share one template and one run cache, so the
# baseline, sensitivity and candidate runs (the same for every twin of the template) are made once


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    root = tmp_path_factory.mktemp("diagnose_shared")
    return drop_template(root), root / "cache"


def _twin_and_diagnose(tmp_path, shared, effect, strength, seed=0):
    t, cache = shared
    r = make_twin(t, tmp_path / "twin", effect, strength, seed=seed, repeats=30, noise=0.02, cache=cache, workers=0)
    d = diagnose(r["study"], tmp_path / "diag", DiagnoseOptions(effects=("speed_restitution", "cohesion"), levels=4,
                                                                bootstrap=60, verify=1, extra_tests=False),
                 cache=cache, workers=0)
    return d, r["answer_key"]


def test_gap_test_is_a_nested_likelihood_ratio_on_the_means():
    # two mean statistics y = θ + 2 s and y = θ - s (θ0 = 1 re-fitted, prior SD 0.01; σ = 0.01) and a third
    # statistic, not a mean, far off. Bench (1.6, 0.7): s = 0.3 fits exactly (χ² 0); at s = 0 the re-fit takes
    # Δθ = 0.1 (minimising (0.6 - Δθ)² + (0.3 + Δθ)² + Δθ²) and leaves χ² = (0.5² + 0.4² + 0.1²) / 0.01² = 4200:
    # Δχ² = 4200 (to 1 %: the surface's own SE 1e-4 is 1 % of σ).
    u = np.linspace(0, 1, 4)
    Y = np.column_stack([2 * u + 1.0, -u + 1.0, 0 * u + 5.0])
    SE = np.full_like(Y, 1e-4)
    lin = A.Linearisation(np.array([1.0, 1.0, 5.0]), np.full(3, 1e-4), np.ones((3, 1)), np.zeros((3, 1)),
                          np.array([1.0]), np.array([0.01]), np.array([-5.0]), np.array([5.0]))
    sig = np.full(3, 0.01)
    means = np.array([True, True, False])
    sf = {"x": A.Surface.fit(u, Y, SE)}
    g = A.gap_test(np.array([1.6, 0.7, 9.0]), sig, means, lin, sf, {"x": 0.0})
    assert g.n == 2 and g.best == "x"
    assert g.delta["x"] == pytest.approx(4200, rel=0.01)
    assert g.chi2_base == pytest.approx(4200, rel=0.01) and g.p < 1e-100
    # a null bench (1.005, 0.995): χ² at s = 0 is (0.5² + 0.5²) = 0.5, the most any s can take off; the third
    # statistic, 400 σ off, is not a mean and is not tested
    g0 = A.gap_test(np.array([1.005, 0.995, 9.0]), sig, means, lin, sf, {"x": 0.0})
    assert g0.chi2_base == pytest.approx(0.5, rel=0.01) and g0.delta["x"] <= 0.5 + 1e-9
    assert g0.p_fit > 0.7 and g0.p > 0.5, g0.to_json()


def test_systematic_reduction_takes_the_noise_out_of_both_gaps():
    from gingercal.diagnose.run import _reduction

    hold = np.array([True, True, True, True, False])
    before = np.array([8.0, 1.0, -1.0, 1.0, 50.0])  # Σz² = 67 over the held-out 4, of which 4 is noise
    after = np.array([1.0, -1.0, 1.0, 1.0, 0.0])    # only noise left
    assert _reduction(after, before, hold) == pytest.approx(1 - (4 / 67) ** 0.5)  # the plain ratio: 76 %
    assert _reduction(after, before, hold, systematic=True) == pytest.approx(1.0)
    half = np.array([32.5 ** 0.5, 1.0, 1.0, 1.0, 0.0])  # excess 63 -> 31.5: the systematic RMS shrinks by 1 - 1/√2
    assert _reduction(half, before, hold, systematic=True) == pytest.approx(1 - 0.5 ** 0.5)
    assert np.isnan(_reduction(after, np.array([1.0, 1.0, 0.5, 1.0, 9.0]), hold, systematic=True))  # within noise
    from scipy import stats

    from gingercal.diagnose.run import _systematic_lower

    lo = _systematic_lower(after, before, hold)  # 4 of noise left could still hide an excess lam: cdf(4; 4, lam) = 5 %
    lam = 63 * (1 - lo) ** 2
    assert 0 < lo < 1 and stats.ncx2.cdf(4.0, 4, lam) == pytest.approx(0.05, abs=1e-6)
    assert _systematic_lower(before, before, hold) < 0  # nothing explained: the bound is below zero



def test_located_reduction_counts_the_gap_where_it_is_and_what_the_candidate_breaks():
    from gingercal.diagnose.run import _located, _reduction

    hold = np.array([True, True, True, True, False])
    before = np.array([4.3, 0.5, -1.5, -0.1, 50.0])  # one held-out mean off (Bonferroni bound for 4: 2.50)
    after = np.array([0.3, 0.0, -0.5, 2.1, 0.0])
    where = _located(after, before, hold)
    assert where.tolist() == [True, False, False, False, False]  # 2.1 is within the noise of four means
    assert _reduction(after, before, where) == pytest.approx(1 - 0.3 / 4.3)
    assert _reduction(after, before, hold) == pytest.approx(1 - ((0.09 + 0.25 + 4.41) / (18.49 + 0.25 + 2.25 + 0.01)) ** 0.5)
    broke = np.array([0.3, 0.0, -0.5, 3.0, 0.0])  # the candidate pushes the fourth mean out of the noise
    where = _located(broke, before, hold)
    assert where.tolist() == [True, False, False, True, False]
    assert _reduction(broke, before, where) == pytest.approx(1 - ((0.09 + 9.0) / (18.49 + 0.01)) ** 0.5)
    assert not _located(after, np.array([1.0, 1.0, -2.0, 0.5, 9.0]), hold).any()  # nothing located: NaN
    assert np.isnan(_reduction(after, before, _located(after, np.array([1.0, 1.0, -2.0, 0.5, 9.0]), hold)))


def test_a_gap_limited_by_simulation_noise_is_named_with_the_repeats_that_would_match_the_bench():
    from types import SimpleNamespace

    from gingercal.diagnose.run import _noise_limited

    study = SimpleNamespace(observations=[SimpleNamespace(name="roll"), SimpleNamespace(name="tilt")],
                            observation_repeats=(30, 12))
    rows = [{"statistic": "roll (median)", "observation": "roll", "kind": "median", "measured_se": 0.0009,
             "simulated_se": 0.006},
            {"statistic": "roll (SD)", "observation": "roll", "kind": "sd", "measured_se": 0.001, "simulated_se": 0.01},
            {"statistic": "tilt", "observation": "tilt", "kind": "mean", "measured_se": 0.3, "simulated_se": 0.5}]
    (r,) = _noise_limited(rows, study)  # the SD localises only; the tilt's 1.7x is within the bound of 2
    assert r["statistic"] == "roll (median)" and r["repeats"] == 30
    assert r["se_ratio"] == pytest.approx(6.0 / 0.9)
    assert r["repeats_to_match"] == 1340  # 30 x (6 / 0.9)^2 = 1333, to the next 10
    assert _noise_limited([dict(rows[2], simulated_se=float("nan"))], study) == []


def test_an_estimate_pinned_at_a_bound_of_its_range_explains_nothing():
    from types import SimpleNamespace

    from gingercal.diagnose.run import _estimate_at_bound, _verdict

    roll, coh, res = LIBRARY["rolling_model"], LIBRARY["cohesion"], LIBRARY["resolution"]
    assert _estimate_at_bound(roll, float(np.log(0.05))) == "lower"
    assert _estimate_at_bound(roll, float(np.log(0.06))) is None  # 6 % of the log range inside
    assert _estimate_at_bound(res, float(np.log(80.0))) == "upper"
    assert _estimate_at_bound(coh, 0.0) is None  # the off value: the effect is absent, the gap test judges that
    assert _estimate_at_bound(coh, 4.0e4) == "upper" and _estimate_at_bound(coh, None) is None
    gt = SimpleNamespace(p=1e-6, best="rolling_model", delta={"rolling_model": 40.0}, p_lrt=1e-7, chi2_base=60.0,
                         n=9, p_fit=1e-6)
    best = {"effect": "rolling_model", "title": roll.title, "parameter": roll.parameter, "unit": roll.unit,
            "estimate": 0.05, "ci95": [0.05, 0.06], "p_fit": 0.4, "p_score_positive": 1.0, "p_lrt": 1e-7,
            "p_best": 0.99, "score": 30.0, "score_ci90": [20.0, 40.0], "holdout_gap_reduction": 0.76,
            "estimate_at_bound": "lower"}
    v = _verdict(True, gt, [best], 0.05, True)
    assert v["kind"] == "no_candidate" and v["best_tried"] == "rolling_model" and v["pinned"] == "lower"
    assert "lower bound" in v["text"]
    v = _verdict(True, gt, [dict(best, estimate=0.07, estimate_at_bound=None)], 0.05, True)
    assert v["kind"] == "explained" and v["effect"] == "rolling_model"


@pytest.mark.slow
@needs_engine("restitution_speed_exponent", "cohesion")
def test_null_twin_reports_no_significant_gap(tmp_path, shared):
    d, _ = _twin_and_diagnose(tmp_path, shared, "none", None)
    assert d.verdict["kind"] == "no_significant_gap", d.verdict["text"]
    assert (tmp_path / "diag" / "gap.png").stat().st_size > 10_000
    assert "No significant gap" in (tmp_path / "diag" / "report.md").read_text()


@pytest.mark.slow
@needs_engine("restitution_speed_exponent", "cohesion")
def test_speed_twin_names_the_withheld_effect_and_its_strength(tmp_path, shared):
    d, key = _twin_and_diagnose(tmp_path, shared, "speed_restitution", 0.15)
    top = d.doc["ranking"][0]
    assert d.verdict["kind"] == "explained", d.verdict["text"]
    assert top["effect"] == "speed_restitution"
    assert top["ci95"][0] <= 0.15 <= top["ci95"][1], top
    assert top["holdout_gap_reduction"] >= 0.7
    doc = json.loads((tmp_path / "diag" / "result.json").read_text())
    assert doc["provenance"]["inputs"]


@pytest.mark.slow
@needs_engine("restitution_speed_exponent", "cohesion")
def test_cohesion_twin_names_cohesion(tmp_path, shared):
    d, key = _twin_and_diagnose(tmp_path, shared, "cohesion", 3.0e4)
    top = d.doc["ranking"][0]
    assert top["effect"] == "cohesion", d.verdict["text"]
    assert top["ci95"][0] <= 3.0e4 <= top["ci95"][1], top
    assert top["holdout_gap_reduction"] >= 0.7


@pytest.mark.slow
def test_cli_twin_then_run_writes_every_output(tmp_path, cli):
    drop_template(tmp_path, cli)
    r = cli("diagnose", "twin", "--template", tmp_path / "t.toml", "--effect", "none", "--seed", "3", "--out",
            tmp_path / "tw", "--repeats", "10", "--noise", "0.02", "--workers", "0", "--json", tmp_path / "key.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    key = json.loads((tmp_path / "key.json").read_text())
    assert key["effect"] == "none" and set(key["observations"]) == {"drop_150", "drop_500", "drop_30"}
    r = cli("diagnose", "run", tmp_path / "tw" / "study.toml", "--out", tmp_path / "d", "--effects",
            "population,rolling_model", "--levels", "3", "--bootstrap", "20", "--no-extra-tests", "--workers", "0",
            "--json", tmp_path / "d.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    for f in ("result.json", "report.md", "gap.png", "profiles.png"):
        assert (tmp_path / "d" / f).stat().st_size > 500, f
    doc = json.loads((tmp_path / "d.json").read_text())
    assert doc["format"] == "gingercal.diagnosis" and len(doc["ranking"]) == 2
    assert doc["cost"]["simulations_run"] > 0
    # a rerun does no simulation: every run is read back from the cache
    r = cli("diagnose", "run", tmp_path / "tw" / "study.toml", "--out", tmp_path / "d", "--effects",
            "population,rolling_model", "--levels", "3", "--bootstrap", "20", "--no-extra-tests", "--workers", "0",
            "--json", tmp_path / "d2.json")
    assert r.exit_code == 0
    assert json.loads((tmp_path / "d2.json").read_text())["cost"]["simulations_run"] == 0


def test_each_observation_has_its_own_seed_and_every_point_the_same(tmp_path, cli):
    # independent simulation errors across observations (the chi-square of the gap test assumes them),
    # common random numbers across model points (the finite differences and candidate comparisons need them)
    from gingercal.diagnose.model import Evaluator, ModelSpec, Point, observation_seed

    study = drop_template(tmp_path, cli)
    ev = Evaluator(ModelSpec.of(study, tmp_path / "cache"), study.observations, 3, study.seed, tmp_path / "cache")
    base, moved = Point("baseline"), Point("e", theta=(("particle-steel.restitution", 0.5),))
    seeds = {(p.label, i): ev._spec(i, p, 3, study.seed).seed for p in (base, moved) for i in range(3)}
    assert len({seeds[("baseline", i)] for i in range(3)}) == 3
    assert all(seeds[("baseline", i)] == seeds[("e", i)] for i in range(3))
    assert seeds[("baseline", 0)] == observation_seed(study.seed, "drop_150") != observation_seed(study.seed + 1,
                                                                                                  "drop_150")


def test_stretched_piece_is_the_stretched_solid():
    # a solid sphere stretched by (a0, a1, a2) is an ellipsoid: m' = m a0 a1 a2, I_x = m'/5 (b² + c²) ...;
    # the axes come back ordered longest first, as a proper rotation
    from gingercal.dem.state import ClumpTemplate
    from gingercal.diagnose.effects import stretched_piece
    from gingercal.scenes.base import Piece

    R, m = 0.01, 0.005
    centres = np.array([[0.002, 0.0, 0.0], [0.0, 0.003, 0.0], [0.0, 0.0, 0.001]])
    p = Piece(ClumpTemplate(centres, np.full(3, R), m, np.full(3, 0.4 * m * R * R)), "s", np.full(3, 2 * R))
    for a in ([2.0, 1.0, 1.0], [1.0, 2.0, 0.5], [0.5, 1.0, 1.5]):
        q = stretched_piece(p, a)
        ax = np.sort(np.array(a) * R)[::-1]
        mm = m * np.prod(a)
        assert q.template.mass == pytest.approx(mm)
        assert q.dimensions == pytest.approx(2 * ax)
        expect = mm / 5 * np.array([ax[1] ** 2 + ax[2] ** 2, ax[0] ** 2 + ax[2] ** 2, ax[0] ** 2 + ax[1] ** 2])
        assert q.template.inertia == pytest.approx(expect)
        assert q.template.radii == pytest.approx(np.full(3, R * np.prod(a) ** (1 / 3)))
        # the same points, rotated: distances from the centre and the handedness of the three are kept
        c = q.template.centres
        assert np.sort(np.linalg.norm(c, axis=1)) == pytest.approx(np.sort(np.linalg.norm(centres * a, axis=1)))
        assert np.linalg.det(c) == pytest.approx(np.linalg.det(centres * a))


# -- piles: the photos' angles as measured data, and the gap within a pile ---------------------------------------


def _photos_json(path, angles, band=(0.15, 0.85), failed=1):
    """A gingercal.repose_image document: one record per (left, right, lower, upper) tuple, plus failed photos."""
    mid = 0.5 * (band[0] + band[1])
    images = [{"path": f"p{i}.jpg", "status": "ok", "left_deg": l, "right_deg": r, "mean_deg": 0.5 * (l + r),
               "band": list(band), "halves": {"lower": {"band": [band[0], mid], "mean_deg": lo},
                                              "upper": {"band": [mid, band[1]], "mean_deg": up}}}
              for i, (l, r, lo, up) in enumerate(angles)]
    images += [{"path": f"bad{i}.jpg", "status": "failed", "error": "no pile"} for i in range(failed)]
    path.write_text(json.dumps({"format": "gingercal.repose_image", "format_version": 1, "images": images}))
    return path


def _pile_study(tmp_path, observable="angle_image_deg", data='data = { repose_image = "photos.json" }', options=""):
    from typer.testing import CliRunner

    from gingercal.cli.main import app

    if not (tmp_path / "materials.toml").exists():
        assert CliRunner().invoke(app, ["materials", "init", str(tmp_path / "materials.toml")]).exit_code == 0
        sphere_clump(tmp_path / "s.clump.json", R=0.005, rho=RHO)
    (tmp_path / "p.toml").write_text(f"""
format = "gingercal.study"
format_version = 1
materials = "materials.toml"
clump = "s.clump.json"
[[observation]]
name = "pile"
scene = "repose"
observable = "{observable}"
role = "calibration"
{options}
{data}
""")
    return tmp_path / "p.toml"


def test_a_pile_reads_the_photos_angles_and_keeps_the_flanks_and_halves(tmp_path):
    _photos_json(tmp_path / "photos.json", [(30, 28, 32, 26), (31, 27, 33, 25), (29, 29, 31, 27)])
    o = read_study(_pile_study(tmp_path)).observations[0]
    assert o.measured.n == 3 and o.measured.mean == pytest.approx(29.0)
    assert "3 photo(s) measured, 1 failed and left out" in o.measured.source
    assert sorted(o.measured.parts) == ["angle_image_left_deg", "angle_image_lower_deg", "angle_image_right_deg",
                                        "angle_image_upper_deg"]
    assert o.measured.parts["angle_image_lower_deg"].tolist() == [32, 33, 31]
    # one flank as the observable: the other flank and the halves localise it
    left = read_study(_pile_study(tmp_path, "angle_image_left_deg")).observations[0]
    assert left.measured.values.tolist() == [30, 31, 29] and "angle_image_left_deg" not in left.measured.parts
    # a twin or a diagnosis writes the study back: the parts survive
    s = read_study(write_study(tmp_path / "again.toml", read_study(tmp_path / "p.toml")))
    assert s.observations[0].measured.parts["angle_image_upper_deg"].tolist() == [26, 25, 27]


@pytest.mark.parametrize("case, match", [
    ("observable", "a repose-image JSON gives angle_image_deg"),
    ("band", "measured over the band 0.2-0.8, the simulated pile over 0.15-0.85; set options band_low"),
    ("format", "not a gingercal.repose_image JSON"),
    ("missing", "does not exist"),
    ("old", "no halves of the band"),
])
def test_a_pile_study_says_what_is_wrong_with_its_photos_in_one_line(tmp_path, case, match):
    _photos_json(tmp_path / "photos.json", [(30, 28, 32, 26), (31, 27, 33, 25)], band=(0.2, 0.8) if case == "band"
                 else (0.15, 0.85))
    if case == "format":
        (tmp_path / "photos.json").write_text(json.dumps({"format": "gingercal.diagnosis", "images": []}))
    if case == "old":  # a file written before the halves were measured, read for a half
        doc = json.loads((tmp_path / "photos.json").read_text())
        for r in doc["images"]:
            r.pop("halves", None)
        (tmp_path / "photos.json").write_text(json.dumps(doc))
    kw = {"observable": "pile_height"} if case == "observable" else {}
    if case == "old":
        kw["observable"] = "angle_image_upper_deg"
    if case == "missing":
        kw["data"] = 'data = { repose_image = "nope.json" }'
    with pytest.raises((InputError, FileFormatError), match=match):
        read_study(_pile_study(tmp_path, **kw))
    # the band matches once the scene's is set to the photos'
    if case == "band":
        o = read_study(_pile_study(tmp_path, options="options = { band_low = 0.2, band_high = 0.8 }")).observations[0]
        assert o.measured.n == 2


def test_the_gap_within_a_pile_is_told_by_flank_and_half_of_the_band(tmp_path):
    from gingercal.diagnose.run import within_test

    _photos_json(tmp_path / "photos.json", [(30, 28, 32, 26), (31, 27, 33, 25), (29, 29, 31, 27), (30, 28, 32, 26)])
    o = read_study(_pile_study(tmp_path)).observations[0]
    rng = np.random.default_rng(0)
    sim = {"angle_image_left_deg": 30 + 0.5 * rng.standard_normal(8), "angle_image_right_deg": 28 + 0.5 * rng.standard_normal(8),
           "angle_image_lower_deg": 38 + 0.5 * rng.standard_normal(8), "angle_image_upper_deg": np.full(8, np.nan)}
    rows = {r["part"]: r for r in within_test(o, sim)}
    # the steep foot stands out, the flanks agree, a half the simulation could not measure is left out
    assert set(rows) == {"left flank", "right flank", "lower half of the band"}
    assert rows["lower half of the band"]["gap"] == pytest.approx(38 - 32, abs=0.5) and rows["lower half of the band"]["z"] > 10
    assert abs(rows["left flank"]["z"]) < 3 and rows["left flank"]["n_measured"] == 4


@pytest.mark.slow
def test_a_pile_twin_runs_through_the_diagnosis_and_localises_within_the_pile(tmp_path, cli):
    # reduced piles: 300 spheres of 5 mm collapsing from 60 and 90 mm cylinders (helpers.REPOSE_CONE), the
    # bench's lift at 0.1 m/s hidden from a model that lifts at 1 m/s; ~40 piles of ~4.5 s
    from helpers import REPOSE_CONE

    _photos_json(tmp_path / "photos.json", [(30, 28, 32, 26), (31, 27, 33, 25), (29, 29, 31, 27)])
    study = _pile_study(tmp_path)
    cone = ", ".join(f"{k} = {v}" for k, v in REPOSE_CONE.items() if k != "cylinder_diameter")
    text = study.read_text().replace('role = "calibration"\n', f'role = "calibration"\noptions = {{ cylinder_diameter '
                                                               f'= 0.06, {cone}, image_width = 1600, image_height = 1200 }}\n')
    text += text[text.index("[[observation]]"):].replace('"pile"', '"pile_90"').replace("calibration", "holdout") \
        .replace("cylinder_diameter = 0.06", "cylinder_diameter = 0.09")
    text = text.replace("[[observation]]", '[simulation]\nrepeats = 3\nseed = 3\nrefit = '
                        '["particle-particle.rolling_friction"]\n\n[[observation]]', 1)
    study.write_text(text)
    r = cli("diagnose", "twin", "--template", study, "--effect", "lift_speed", "--strength", "0.1", "--seed", "1",
            "--out", tmp_path / "tw", "--repeats", "4", "--workers", "2", "--cache", tmp_path / "runs")
    assert r.exit_code == 0, r.stdout + r.stderr
    twin = read_study(tmp_path / "tw" / "study.toml")
    assert all(set(o.measured.parts) == {"angle_image_left_deg", "angle_image_right_deg", "angle_image_lower_deg",
                                         "angle_image_upper_deg"} for o in twin.observations)
    r = cli("diagnose", "run", tmp_path / "tw" / "study.toml", "--out", tmp_path / "d", "--effects", "lift_speed",
            "--levels", "3", "--verify", "1", "--bootstrap", "20", "--no-extra-tests", "--workers", "2", "--cache",
            tmp_path / "runs", "--json", tmp_path / "d.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    doc = json.loads((tmp_path / "d.json").read_text())
    piles = [row for row in doc["gap_budget"] if row["kind"] != "sd"]
    assert {row["observation"] for row in piles} == {"pile", "pile_90"}
    for row in piles:
        assert {p["part"] for p in row["parts"]} <= {"left flank", "right flank", "lower half of the band",
                                                     "upper half of the band"} and len(row["parts"]) >= 2
    assert "within pile" in r.stdout + r.stderr and "Within the tests" in (tmp_path / "d" / "report.md").read_text()


def test_wall_friction_gives_the_cylinder_a_contact_of_its_own(tmp_path):
    from gingercal.diagnose.model import ModelSpec, Point, build_context
    from gingercal.scenes.base import PARTICLE

    _photos_json(tmp_path / "photos.json", [(30, 28, 32, 26), (31, 27, 33, 25)])
    s = read_study(_pile_study(tmp_path))
    spec = ModelSpec.of(s, tmp_path / "runs")
    from gingercal.diagnose.model import observation_key

    key = observation_key(s.observations[0])
    base = build_context(spec, key, Point("baseline"), 2, 1)
    ctx = build_context(spec, key, Point("w", "wall_friction", 2.5), 2, 1)
    steel = base.mats.steel
    assert base.mats.cylinder is None and ctx.mats.cylinder == len(base.mats.table.solids)
    mu = base.mats.pair(PARTICLE, steel).sliding_friction
    assert ctx.mats.pair(PARTICLE, ctx.mats.cylinder).sliding_friction == pytest.approx(2.5 * mu)
    # the floor keeps the calibrated steel contact, the wall the steel's elastic constants
    assert ctx.mats.pair(PARTICLE, steel) == base.mats.pair(PARTICLE, steel)
    assert ctx.mats.table.solids[ctx.mats.cylinder].youngs_modulus == base.mats.table.solids[steel].youngs_modulus
    # a drop is not a pile: the effect leaves it alone
    drop = dataclasses.replace(s.observations[0], scene="drop", observable="rebound_height_lowest", options={})
    assert build_context(spec, observation_key(drop), Point("w", "wall_friction", 2.5), 2, 1).mats.cylinder is None


def test_the_shipped_pile_template_reads_the_photos_it_names(samples):
    from gingercal import api

    s = read_study(samples / "diagnose" / "twin_pile.toml")
    assert [o.name for o in s.observations] == ["pile_90", "pile_60", "pile_45", "pile_75"]
    assert {o.role for o in s.observations[2:]} == {"holdout"} and all(o.measured.n == 4 for o in s.observations)
    assert set(s.observations[0].measured.parts) == {"angle_image_left_deg", "angle_image_right_deg",
                                                     "angle_image_lower_deg", "angle_image_upper_deg"}
    # piles.json is what repose-image gives on the sample photos today
    batch = api.repose_image([samples / "photos"])
    assert [r.measurement.mean_deg for r in batch.images] == pytest.approx(s.observations[0].measured.values.tolist(),
                                                                          abs=1e-9)


def test_a_drop_reads_the_phases_of_its_trajectory_from_the_bench_csv(tmp_path, cli):
    from gingercal.diagnose.run import within_test

    drop_template(tmp_path, cli)
    (tmp_path / "cam.csv").write_text("rebound_height_mm,peak_time_s,second_mm\n40,0.090,7.0\n41,0.091,\n39,0.089,7.4\n")
    text = (tmp_path / "t.toml").read_text()
    first = text.index("data = {")
    end = text.index("\n", first)
    text = text[:first] + 'data = { csv = "cam.csv", column = "rebound_height_mm", parts = { rebound_peak_time = ' \
        '"peak_time_s", second_rebound_height_lowest = "second_mm" } }' + text[end:]
    (tmp_path / "t.toml").write_text(text)
    o = read_study(tmp_path / "t.toml").observations[0]
    assert o.measured.values.tolist() == pytest.approx([0.040, 0.041, 0.039])
    # units from the suffixes; a phase the camera missed (an empty cell) is left out of that part only
    assert o.measured.parts["second_rebound_height_lowest"].tolist() == pytest.approx([0.0070, 0.0074])
    assert o.measured.parts["rebound_peak_time"].tolist() == pytest.approx([0.090, 0.091, 0.089])
    rows = within_test(o, {"rebound_peak_time": np.array([0.080, 0.081, 0.079, 0.080]),
                           "second_rebound_height_lowest": np.array([0.0071, 0.0073, 0.0072, 0.0072])})
    by = {r["part"]: r for r in rows}
    assert by["time to the first peak"]["z"] < -5 and abs(by["second rebound"]["z"]) < 1
    # a part the scene does not have, or a missing column: one line each
    for parts, match in (('{ time_to_rest = "peak_time_s" }', "not a part of scene drop"),
                         ('{ rebound_peak_time = "nope_s" }', "no column 'nope_s'")):
        (tmp_path / "t.toml").write_text(text.replace('{ rebound_peak_time = "peak_time_s", second_rebound_height_lowest '
                                                      '= "second_mm" }', parts))
        with pytest.raises((InputError, FileFormatError), match=match):
            read_study(tmp_path / "t.toml")
