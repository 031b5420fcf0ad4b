"""GP sequential design (`optimise search --method gp`) on analytic objectives: the acquisition's closed form,
reaching a target in fewer runs than steepest ascent + Box–Behnken, seeds, resume, the uncertainty left, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gingercal.doe.factors import Factor
from gingercal.doe.scene_task import SceneTask
from gingercal.doe.sequential import (
    FunctionTask, consistent_set, p_within, sequential_search, target_ei,
)
from gingercal.errors import BatchError, ConvergenceError, InputError
from gingercal.io.atomic import read_json
from helpers import sphere_clump

# method.md's steepest-ascent box (step 1 … step 6 of the published path)
BOX3 = [Factor("e1", 0.15, 0.65), Factor("f3", 0.37, 0.87), Factor("f4", 0.32, 0.82)]
BOX2 = BOX3[:2]

#: The lab's route to a target on method.md's study: a 6-step steepest-ascent path, a 17-run Box–Behnken
#: design (12 edges + 5 centres), then the recommended point validated with 3 replicates.
SA_BBD_BUDGET = 6 + 17 + 3


def coded(p, box):
    return [(p[f.name] - f.centre) / f.half_range for f in box]


def quad3(p, seed):
    """A known quadratic in coded units, range ≈ 24.5 … 34.8 over the box."""
    a, b, c = coded(p, BOX3)
    return 30.0 + 3.0 * a + 2.0 * b + 1.0 * c - 1.5 * a * a + 0.8 * a * b + 0.5 * c * c


def quad2(p, seed):
    a, b = coded(p, BOX2)
    return 10.0 + 2.0 * a + 1.0 * b - 0.5 * a * a + 0.3 * a * b


class Counting:
    """A FunctionTask-like task counting completed evaluations; raises KeyboardInterrupt (an interrupted batch:
    not an ordinary failure the runner retries) on evaluation ``stop_at`` (1-based) when given."""

    def __init__(self, fn, stop_at=None):
        self.fn, self.stop_at, self.calls = fn, stop_at, []

    def __call__(self, spec, folder):
        if self.stop_at is not None and len(self.calls) + 1 == self.stop_at:
            raise KeyboardInterrupt
        v = self.fn(dict(spec.params), spec.seed)
        self.calls.append((spec.folder_name, tuple(sorted(spec.params.items())), spec.seed))
        return {"response": v}


def _search(task, out, box=BOX2, target=10.8, **kw):
    opts = dict(budget=20, tol=0.05, batch_size=2, replicates=1, seed=3, workers=0, restarts=0, plot=False)
    opts.update(kw)
    return sequential_search(task, box, target, out, **opts)


def test_target_ei_is_the_monte_carlo_expectation_and_has_the_noise_free_limit():
    rng = np.random.default_rng(0)
    mu = np.array([10.0, 10.6, 11.5, 9.0])
    sd = np.array([0.5, 0.2, 1.0, 0.3])
    T, best = 10.4, 0.5
    ei = target_ei(mu, sd, T, best)
    z = mu[:, None] + sd[:, None] * rng.standard_normal((4, 400_000))
    mc = np.maximum(0.0, best - np.abs(z - T)).mean(axis=1)
    se = np.maximum(0.0, best - np.abs(z - T)).std(axis=1) / math.sqrt(z.shape[1])
    assert np.all(np.abs(ei - mc) <= 4 * se + 1e-12)  # the closed form against 400 000 draws, 4 standard errors
    # s → 0: max(0, d* − |μ − T|) exactly (to 1e-12)
    assert target_ei(mu, np.zeros(4), T, best) == pytest.approx(np.maximum(0.0, best - np.abs(mu - T)), abs=1e-12)
    # P(|f − T| < tol): Φ((T+tol−μ)/s) − Φ((T−tol−μ)/s); at μ = T, s = tol: 2Φ(1) − 1 = 0.682689492
    assert p_within(np.array([T]), np.array([0.1]), T, 0.1)[0] == pytest.approx(0.682689492, abs=1e-9)


def test_reaches_a_known_quadratics_target_in_fewer_runs_than_steepest_ascent_plus_box_behnken(tmp_path):
    T, tol = 32.4, 0.1
    r = sequential_search(FunctionTask(quad3), BOX3, T, tmp_path / "s", budget=SA_BBD_BUDGET, tol=tol, batch_size=2,
                          replicates=3, seed=0, workers=0, restarts=1)
    assert r.status == "converged", r.message
    rec = r.recommended
    assert abs(rec["mean"] - T) <= tol and rec["n"] == 3
    assert abs(quad3(rec["factors"], 0) - T) <= tol  # the truth at the recommended point, not only the runs
    assert r.n_simulations < SA_BBD_BUDGET  # the claim: fewer simulations than SA (6) + BBD (17) + validation (3)
    # everything written: JSON document, CSV of every run, the plot
    doc = read_json(r.summary_path, "gingercal.optimise_search")
    assert doc["n_simulations"] == r.n_simulations == len(doc["evaluations"])
    assert r.csv_path.read_text().count("\n") == r.n_simulations + 1
    assert r.plot_path.stat().st_size > 10_000
    # the uncertainty left: every consistent point's truth is near T (the GP is near-exact on a smooth quadratic)
    u = r.uncertainty
    assert u["n_consistent"] > 0
    C = np.asarray(u["coded"])
    truth = np.array([quad3({f.name: f.to_actual(c[j]) for j, f in enumerate(BOX3)}, 0) for c in C])
    assert np.max(np.abs(truth - T)) < 3 * tol


@pytest.mark.slow
def test_same_seed_same_search_other_seed_other_start(tmp_path):
    # initial design (6) and the first sequential batch (2): the GP fit and the acquisition are in the loop
    a = _search(FunctionTask(quad2), tmp_path / "a", budget=8, target=11.3)
    b = _search(FunctionTask(quad2), tmp_path / "b", budget=8, target=11.3)
    c = _search(FunctionTask(quad2), tmp_path / "c", budget=8, target=11.3, seed=4)
    key = lambda r: [(e["run"], e["factors"], e["seed"], e["response"]) for e in r.evaluations]  # noqa: E731
    assert len(a.evaluations) == 8 and [x["kind"] for x in a.batches] == ["initial", "acquisition"]
    assert key(a) == key(b) and a.recommended == b.recommended
    assert [e["factors"] for e in c.evaluations[:6]] != [e["factors"] for e in a.evaluations[:6]]
    assert [e["seed"] for e in c.evaluations] != [e["seed"] for e in a.evaluations]  # run seeds follow --seed


def test_an_interrupted_search_resumes_without_repeating_a_simulation(tmp_path):
    ref = _search(Counting(quad2), tmp_path / "ref")
    assert ref.n_simulations >= 8, "the reference search must go past the interruption point"
    first = Counting(quad2, stop_at=8)  # interrupted during the first sequential batch (the initial design is 6)
    with pytest.raises(KeyboardInterrupt):
        _search(first, tmp_path / "s")
    assert len(first.calls) == 7
    second = Counting(quad2)
    r = _search(second, tmp_path / "s")
    done = first.calls + second.calls
    assert len(done) == len(set(done)) == r.n_simulations  # every run once, none repeated
    assert [(e["run"], e["factors"], e["response"]) for e in r.evaluations] == \
        [(e["run"], e["factors"], e["response"]) for e in ref.evaluations]
    # a rerun of the finished search simulates nothing
    third = Counting(quad2)
    again = _search(third, tmp_path / "s")
    assert third.calls == [] and again.status == r.status
    # the same folder with other settings is refused, not mixed
    with pytest.raises(BatchError, match="other target"):
        _search(Counting(quad2), tmp_path / "s", target=11.0)


def half_flat(p, seed):
    """quad2 where e1 is above its centre, no measurable response (NaN: a flat pile) below it."""
    return quad2(p, seed) if p["e1"] > BOX2[0].centre else float("nan")


def test_runs_without_a_response_count_and_the_search_goes_on(tmp_path):
    r = _search(FunctionTask(half_flat), tmp_path / "h", target=11.6, budget=24)
    missing = [e for e in r.evaluations if e["response"] is None]
    assert missing and all(e["factors"]["e1"] <= BOX2[0].centre for e in missing)
    assert r.n_simulations == len(r.evaluations)  # counted against the budget
    assert r.batches[1]["kind"] == "random"  # 3 of the 6 initial runs measured, fewer than k + 2 = 4 for a GP
    assert r.status == "converged" and abs(r.recommended["mean"] - 11.6) <= 0.05, r.message


def test_a_target_outside_the_box_is_reported_unreachable(tmp_path):
    r = _search(FunctionTask(quad2), tmp_path / "u", target=20.0)
    assert r.status == "unreachable" and "outside what the GP reaches" in r.message
    assert r.n_simulations == 6  # decided after the initial design: T far beyond μ ± 3 SD everywhere
    assert ConvergenceError("x").exit_code == 5  # the CLI's exit code for it (test_cli_* below)


def test_bad_settings_are_input_errors(tmp_path):
    f = FunctionTask(quad2)
    with pytest.raises(InputError, match="smaller than the initial design of 6 runs"):
        _search(f, tmp_path / "a", budget=6)
    with pytest.raises(InputError, match="--tol"):
        _search(f, tmp_path / "b", tol=0.0)
    with pytest.raises(InputError, match="k \\+ 2 = 4"):
        _search(f, tmp_path / "c", initial=3)
    with pytest.raises(InputError, match="repeat"):
        _search(f, tmp_path / "d", box=[BOX2[0], BOX2[0]])
    assert not (tmp_path / "a").exists()  # refused before anything ran


def test_consistent_set_of_a_linear_mean_is_the_analytic_slab():
    # μ = 10·x₀ (coded), s = 0: consistent ⇔ |10 x₀ − T| < tol ⇔ x₀ ∈ ((T − tol)/10, (T + tol)/10)
    T, tol = 2.0, 0.5
    u = consistent_set(lambda x: (10.0 * x[:, 0], np.zeros(len(x))), BOX2, T, tol, n=4096, seed=0)
    lo, hi = BOX2[0].to_actual((T - tol) / 10), BOX2[0].to_actual((T + tol) / 10)
    rng = u["factors"]["e1"]["consistent_range"]
    assert rng[0] == pytest.approx(lo, abs=0.01) and rng[1] == pytest.approx(hi, abs=0.01)  # Sobol 4096 resolution
    assert u["fraction"] == pytest.approx(0.05, abs=0.005)  # the slab is (2·tol/10) / 2 of the box
    assert u["factors"]["f3"]["consistent_range"] == pytest.approx([0.37, 0.87], abs=0.01)  # f3 unconstrained


# --- the CLI, with the scene task replaced by the analytic objective (in-process, --workers 0) -----------------


@pytest.fixture
def fake_scene(tmp_path, cli, monkeypatch):
    def fake(self, spec, folder):
        v = quad2(spec.params, spec.seed)
        return {"response": v, "response_name": self.response, "observables": {self.response: v}, "flags": {},
                "params": dict(spec.params), "seed": spec.seed}

    monkeypatch.setattr(SceneTask, "__call__", fake)
    mats = tmp_path / "materials.toml"
    assert cli("materials", "init", mats).exit_code == 0
    return mats, sphere_clump(tmp_path / "s.clump.json", R=0.005)


def _cli_search(cli, mats, clump, out, *extra):
    return cli("optimise", "search", "--method", "gp", "--scene", "repose", "--clump", clump, "--materials", mats,
               "--factor", "e1=0.15:0.65", "--factor", "f3=0.37:0.87", "--out", out, "--workers", "0",
               "--replicates", "1", "--batch-size", "2", "--seed", "3", *extra)


@pytest.mark.slow
def test_cli_search_converges_prints_tables_and_writes_outputs(tmp_path, cli, fake_scene):
    mats, clump = fake_scene
    r = _cli_search(cli, mats, clump, tmp_path / "s", "--target", "10.8", "--tol", "0.05", "--budget", "20",
                    "--json", tmp_path / "s.json")
    assert r.exit_code == 0, r.stdout + r.stderr
    assert "Recommended point (converged)" in r.stdout and "Parameter uncertainty left" in r.stdout
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["format"] == "gingercal.optimise_search" and doc["status"] == "converged"
    assert abs(doc["recommended"]["mean"] - 10.8) <= 0.05
    assert (tmp_path / "s" / "search.png").is_file() and (tmp_path / "s" / "runs" / "batch_key.json").is_file()


def test_cli_unreachable_target_exits_5_and_bad_input_exits_3(tmp_path, cli, fake_scene):
    mats, clump = fake_scene
    r = _cli_search(cli, mats, clump, tmp_path / "u", "--target", "20", "--tol", "0.05", "--budget", "20")
    assert r.exit_code == 5 and "outside what the GP reaches" in r.stderr
    assert (tmp_path / "u" / "optimise_search.json").is_file()  # written before the exit
    r = _cli_search(cli, mats, clump, tmp_path / "b", "--target", "10.8", "--budget", "5")
    assert r.exit_code == 3 and "smaller than the initial design" in r.stderr
    r = _cli_search(cli, mats, clump, tmp_path / "b", "--target", "10.8", "--budget", "20", "--tol", "1",
                    "--target-se", "1")
    assert r.exit_code == 3 and "not both" in r.stderr
    r = _cli_search(cli, mats, clump, tmp_path / "b", "--target", "10.8", "--budget", "20", "--method", "rsm")
    assert r.exit_code == 3 and "optimise design, run and fit" in r.stderr
    assert not (tmp_path / "b" / "runs").exists()
