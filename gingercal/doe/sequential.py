"""``optimise search --method gp``: sequential design on a Gaussian-process surrogate — a seeded space-filling
start, then batches chosen by expected improvement towards the target, run through the batch runner until a
simulated point (with replicates) meets the target — and the parameter uncertainty the GP leaves.

The loop (:func:`sequential_search`):

1. A seeded Latin hypercube of ``initial`` points (default 2k + 2) in the factor box.
2. Every planned run goes through :func:`gingercal.doe.batch.run_batch`: one folder per run, results written
   atomically, finished runs skipped on a rerun, failed or lost runs retried, a local pool or Dask.
3. The GP of :mod:`gingercal.doe.gp` is fitted to every measured run (coded units). The *candidate* is the
   evaluated point whose GP mean is nearest the target T. If that mean is within ``tol`` of T and the point has
   fewer than ``replicates`` runs, the next batch replicates it; if its simulated mean (over ≥ ``replicates`` runs)
   is within ``tol`` of T and the GP's predictive SD there is at most ``tol``, the search has converged.
   When what is left of the budget is no more than ``replicates`` runs, it goes to replicating the candidate.
4. Otherwise the next batch of q points maximises the target expected improvement
   EI(x) = E[max(0, d* − |f(x) − T|)], f(x) ~ N(μ(x), s(x)²) the GP's latent posterior and d* the smallest
   |μ − T| over the evaluated points (:func:`target_ei`, closed form); the q points of a batch come from the
   kriging-believer heuristic (each chosen point is added with its GP mean as if observed, the GP is
   conditioned on it with the hyperparameters kept, and EI is recomputed).
5. It stops when converged, when the simulation budget is spent, or when the target is out of reach: T ± tol
   outside [min(μ − 3s'), max(μ + 3s')] over the box, s' the latent SD with the uncertainty of the GP's
   constant mean level added (:meth:`_Posterior.sd_with_mean_level`).

Every planned batch is recorded in ``DIR/search_state.json`` *before* it runs, so an interrupted search rerun with
the same command runs exactly the planned runs that had not finished and then continues: no simulation is
repeated, and the proposals do not depend on the GP refit being bitwise reproducible.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy import stats
from scipy.stats import qmc

from gingercal.doe.batch import RunSpec, finished_result, make_executor, run_batch
from gingercal.doe.factors import Factor
from gingercal.errors import BatchError, InputError
from gingercal.io.atomic import atomic_write_text, read_json, to_jsonable, write_json
from gingercal.io.provenance import provenance

log = logging.getLogger(__name__)

FORMAT = "gingercal.optimise_search"
FORMAT_VERSION = 1
STATE_FORMAT = "gingercal.optimise_search.state"
STATE_VERSION = 1

RUNS_DIR = "runs"
STATE_FILE = "search_state.json"
SUMMARY_FILE = "optimise_search.json"
PLOT_FILE = "search.png"
CSV_FILE = "evaluations.csv"

#: Run seeds are seed + 1000·replicate + point number, so a search has at most 999 points.
MAX_BUDGET = 999

#: Sobol candidates per acquisition step (a power of 2), and points sampled for the uncertainty left.
N_CANDIDATES = 2048
N_UNCERTAINTY = 4096

#: Local candidates per near-target evaluated point (Gaussian, SD in coded units) and how many such points.
N_LOCAL, LOCAL_SD, N_LOCAL_CENTRES = 64, 0.15, 5

#: The target is out of reach when T ± tol lies outside [min(μ − Z s), max(μ + Z s)] over the box.
UNREACHABLE_Z = 3.0

#: A factor setting is consistent with the target when P(|f − T| < tol) under the GP is at least this.
CONSISTENT_P = 0.5

#: Settings that must match when a search folder is resumed (the budget and batch size may change).
_FIXED_SETTINGS = ("factors", "target", "tol", "initial", "replicates", "seed", "kernel", "method")


@dataclass(frozen=True)
class FunctionTask:
    """A batch task that evaluates a Python function of the factors instead of simulating a scene
    (tests and benchmarks on analytic objectives).

    ``fn(params, seed) -> float``, ``params`` mapping factor name -> actual level; it must be picklable (a
    module-level function) to run on a process pool or Dask. The result is ``{"response": value}``
    (None for a non-finite value, which the search treats as a run without a measurable response).
    """

    fn: Callable[[Mapping[str, float], int], float]

    def __call__(self, spec: RunSpec, folder: Path) -> dict:
        v = float(self.fn(dict(spec.params), int(spec.seed)))
        return {"response": v if math.isfinite(v) else None, "params": dict(spec.params), "seed": spec.seed}


@dataclass
class SearchResult:
    """What :func:`sequential_search` did.

    Attributes
    ----------
    status : str
        ``converged`` (the stopping rule met), ``budget`` (budget spent first, target inside the GP's range) or
        ``unreachable`` (the target is outside what the box reaches under the GP).
    message : str
        One line saying why it stopped.
    n_simulations : int
        Simulations planned and run (the budget used), replicates included.
    recommended : dict
        The candidate point: ``factors`` (actual), ``coded``, ``n``, ``mean``, ``sd``, ``values`` (simulated),
        ``gp_mean``, ``gp_sd``, ``error``  (simulated mean − T), ``error_percent``.
    uncertainty : dict
        :func:`consistent_set` of the final GP.
    evaluations, points, batches : list of dict
        Every run in order; every distinct point with its simulated mean; every batch (kind, points).
    gp : dict
        The final GP's statistics (:attr:`gingercal.doe.gp.GpModel.stats`).
    """

    status: str
    message: str
    n_simulations: int
    budget: int
    target: float
    tol: float
    recommended: dict | None
    uncertainty: dict | None
    evaluations: list[dict]
    points: list[dict]
    batches: list[dict]
    gp: dict
    settings: dict
    wall_s: float
    summary_path: Path | None = None
    plot_path: Path | None = None
    csv_path: Path | None = None
    provenance: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "format_version": FORMAT_VERSION, "method": "gp", "status": self.status,
                "message": self.message, "target": self.target, "tol": self.tol, "budget": self.budget,
                "n_simulations": self.n_simulations, "recommended": self.recommended,
                "uncertainty": self.uncertainty, "gp": self.gp, "settings": self.settings,
                "points": self.points, "evaluations": self.evaluations, "batches": self.batches,
                "notes": self.notes, "wall_s": self.wall_s,
                "plot": str(self.plot_path) if self.plot_path else None,
                "evaluations_csv": str(self.csv_path) if self.csv_path else None, "provenance": self.provenance}


# ---------------------------------------------------------------------------------------------------------------
# acquisition


def target_ei(mu: np.ndarray, sd: np.ndarray, target: float, best: float) -> np.ndarray:
    """(m,) expected improvement of the distance to the target, E[max(0, d* − |f − T|)] for f ~ N(μ, s²).

    With z = f − T ~ N(m, s²), m = μ − T, the integrand is (d* − z) on [0, d*] and (d* + z) on [−d*, 0]; with
    ∫_a^b (c − σz) N(z; m, s) dz = (c − σm)[Φ(β) − Φ(α)] + σs[φ(β) − φ(α)], α = (a − m)/s, β = (b − m)/s,
    summed over the two pieces. s → 0 gives max(0, d* − |m|).

    Parameters
    ----------
    mu, sd : (m,) float64
        GP latent mean and SD (response units).
    target : float
    best : float
        d* ≥ 0, the current best distance |μ − T| over the evaluated points.
    """
    mu = np.asarray(mu, dtype=np.float64)
    s = np.maximum(np.asarray(sd, dtype=np.float64), 1e-12 * max(1.0, abs(best)))
    m = mu - target
    d = max(float(best), 0.0)

    def piece(a: float, b: float, sign: float) -> np.ndarray:
        al, be = (a - m) / s, (b - m) / s
        dcdf = stats.norm.cdf(be) - stats.norm.cdf(al)
        return (d - sign * m) * dcdf + sign * s * (stats.norm.pdf(be) - stats.norm.pdf(al))

    ei = piece(0.0, d, 1.0) + piece(-d, 0.0, -1.0)
    return np.clip(ei, 0.0, None)


def p_within(mu: np.ndarray, sd: np.ndarray, target: float, tol: float) -> np.ndarray:
    """(m,) P(|f − T| < tol) for f ~ N(μ, s²) (an indicator where s = 0)."""
    mu = np.asarray(mu, dtype=np.float64)
    sd = np.asarray(sd, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        hi = stats.norm.cdf((target + tol - mu) / sd)
        lo = stats.norm.cdf((target - tol - mu) / sd)
    p = np.where(sd > 0, hi - lo, (np.abs(mu - target) < tol).astype(float))
    return np.clip(p, 0.0, 1.0)


class _Posterior:
    """The GP's latent posterior (mean, SD without the white noise) in coded units; :meth:`believe` conditions it
    on extra pseudo-observations with the fitted hyperparameters kept (kriging believer)."""

    def __init__(self, gpr, x: np.ndarray, y: np.ndarray):
        self.kernel = gpr.kernel_
        self.x = np.asarray(x, dtype=np.float64)
        self.y = np.asarray(y, dtype=np.float64)
        self.gpr = gpr

    def mu_sd(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mu, sd = self.gpr.predict(np.atleast_2d(x), return_std=True)
        # scikit-learn's std includes the WhiteKernel variance (normalize_y: in units of the training y variance)
        noise = float(self.kernel.k2.noise_level) * float(np.std(self.y)) ** 2
        return np.asarray(mu, float), np.sqrt(np.clip(np.asarray(sd, float) ** 2 - noise, 0.0, None))

    def sd_with_mean_level(self, x: np.ndarray) -> np.ndarray:
        """(m,) latent SD plus the uncertainty of the GP's constant mean level (universal kriging):
        s² + (1 − kᵀK⁻¹1)² / (1ᵀK⁻¹1), K the training covariance with the noise, k the cross-covariance.

        scikit-learn takes the level as known (the training mean, normalize_y). Where the fit explains the runs
        as noise around a flat mean (signal SD ≪ noise SD) the latent SD alone is a tiny band around the runs'
        average, which would call any target outside it unreachable; the level's own uncertainty, ≈ σ_n²/n
        there, keeps that decision honest. Near well-fitted runs kᵀK⁻¹1 ≈ 1 and the term vanishes.
        """
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        K = self.kernel(self.x)
        k = self.kernel(x, self.x)  # the white-noise term is zero off the training points
        one = np.ones(len(self.x))
        Ki1 = np.linalg.solve(K, one)
        u = 1.0 - k @ Ki1
        var_level = u * u / float(one @ Ki1) * float(np.std(self.y)) ** 2
        _, sd = self.mu_sd(x)
        return np.sqrt(sd * sd + np.clip(var_level, 0.0, None))

    def believe(self, x_new: np.ndarray, y_new: np.ndarray) -> "_Posterior":
        from sklearn.gaussian_process import GaussianProcessRegressor

        x = np.vstack([self.x, x_new])
        y = np.concatenate([self.y, y_new])
        g = GaussianProcessRegressor(kernel=self.kernel, optimizer=None, normalize_y=True)
        g.fit(x, y)
        return _Posterior(g, x, y)


def _candidates(k: int, rng_seed: int, centres: np.ndarray) -> np.ndarray:
    """Sobol points in [−1, 1]^k plus Gaussian clouds around ``centres`` (clipped to the box)."""
    sob = qmc.Sobol(d=k, scramble=True, rng=np.random.default_rng(rng_seed)).random_base2(int(math.log2(N_CANDIDATES)))
    c = [2.0 * sob - 1.0]
    rng = np.random.default_rng(rng_seed + 1)
    for x0 in centres:
        c.append(np.clip(x0 + LOCAL_SD * rng.standard_normal((N_LOCAL, k)), -1.0, 1.0))
    return np.vstack(c)


def propose_batch(post: _Posterior, x_eval: np.ndarray, target: float, q: int, rng_seed: int) -> np.ndarray:
    """(q, k) coded points of the next batch: target-EI maxima by the kriging believer (see the module doc).

    ``x_eval`` (n, k) are the distinct evaluated points (their GP means give d*). A candidate closer than 1e-6
    coded to an evaluated or chosen point is skipped; where EI vanishes everywhere the largest latent SD is taken.
    """
    k = x_eval.shape[1]
    mu_e, _ = post.mu_sd(x_eval)
    near = x_eval[np.argsort(np.abs(mu_e - target))[:N_LOCAL_CENTRES]]
    cand = _candidates(k, rng_seed, near)
    chosen: list[np.ndarray] = []
    taken = [x_eval]
    p = post
    for _ in range(q):
        mu, sd = p.mu_sd(cand)
        mu_t, _ = p.mu_sd(np.vstack(taken))
        best = float(np.min(np.abs(mu_t - target)))
        score = target_ei(mu, sd, target, best)
        dmin = np.min(np.linalg.norm(cand[:, None, :] - np.vstack(taken)[None, :, :], axis=2), axis=1)
        score = np.where(dmin > 1e-6, score, -1.0)
        i = int(np.argmax(score))
        if score[i] <= 0.0:
            i = int(np.argmax(np.where(dmin > 1e-6, sd, -1.0)))
        x = cand[i]
        chosen.append(x)
        taken.append(x[None, :])
        p = p.believe(x[None, :], mu[i : i + 1])
    return np.array(chosen)


# ---------------------------------------------------------------------------------------------------------------
# the parameter uncertainty left


def consistent_set(mu_sd: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], factors: Sequence[Factor],
                   target: float, tol: float, n: int = N_UNCERTAINTY, seed: int = 0,
                   bounds: np.ndarray | None = None) -> dict[str, Any]:
    """The factor settings consistent with the target under a surrogate: of ``n`` Sobol points in the box,
    those with P(|f − T| < tol) ≥ :data:`CONSISTENT_P`, f ~ N(μ, s²) the surrogate's mean and SD of the mean;
    and the posterior-weighted set (each point weighted by that probability).

    Parameters
    ----------
    mu_sd : callable
        (m, k) coded points -> ((m,) mean, (m,) SD of the mean), response units.
    factors : sequence of Factor
        The box (coded ±1 = low/high).
    target, tol : float
    n, seed : int
        Sobol sample size (rounded up to a power of 2) and its scrambling seed.
    bounds : (k, 2) float64, optional
        Coded bounds of the sample (default ±1).

    Returns
    -------
    dict
        ``n_sampled``, ``n_consistent``, ``fraction`` (of the box), ``weighted_fraction`` (mean probability),
        ``p_threshold``, ``tol``, and per factor under ``factors``: ``consistent_range`` ([min, max] actual, None if
        empty), ``weighted_mean``, ``weighted_ci95`` (2.5 and 97.5 % weighted quantiles, actual) and the widths
        ``consistent_width`` and ``weighted_ci95_width``. ``coded`` holds the consistent points (coded) for a plot.
    """
    k = len(factors)
    box = np.tile([-1.0, 1.0], (k, 1)) if bounds is None else np.asarray(bounds, float)
    sob = qmc.Sobol(d=k, scramble=True, rng=np.random.default_rng(seed)).random_base2(int(math.ceil(math.log2(n))))
    x = box[:, 0] + sob * (box[:, 1] - box[:, 0])
    mu, sd = mu_sd(x)
    p = p_within(mu, sd, target, tol)
    ok = p >= CONSISTENT_P
    centre = np.array([f.centre for f in factors])
    half = np.array([f.half_range for f in factors])
    a = centre + x * half
    per: dict[str, dict[str, Any]] = {}
    wsum = float(p.sum())
    for j, f in enumerate(factors):
        rng_ = [float(a[ok, j].min()), float(a[ok, j].max())] if ok.any() else None
        if wsum > 0:
            order = np.argsort(a[:, j])
            cw = np.cumsum(p[order]) / wsum
            lo = float(a[order, j][np.searchsorted(cw, 0.025)])
            hi = float(a[order, j][min(np.searchsorted(cw, 0.975), len(cw) - 1)])
            wm = float((p * a[:, j]).sum() / wsum)
            ci = [lo, hi]
        else:
            wm, ci = None, None
        per[f.name] = {"consistent_range": rng_, "consistent_width": (rng_[1] - rng_[0]) if rng_ else None,
                       "weighted_mean": wm, "weighted_ci95": ci, "weighted_ci95_width": (ci[1] - ci[0]) if ci else None,
                       "unit": f.unit}
    return {"n_sampled": int(len(x)), "n_consistent": int(ok.sum()), "fraction": float(ok.mean()),
            "weighted_fraction": float(p.mean()), "p_threshold": CONSISTENT_P, "tol": float(tol), "seed": int(seed),
            "factors": per, "coded": x[ok].tolist()}


# ---------------------------------------------------------------------------------------------------------------
# the search


def _check_inputs(factors: Sequence[Factor], target: float, tol: float, budget: int, initial: int,
                  batch_size: int, replicates: int) -> None:
    if not factors:
        raise InputError("optimise search: give at least one --factor NAME=LOW:HIGH")
    names = [f.name for f in factors]
    if len(set(names)) != len(names):
        raise InputError(f"optimise search: factor names repeat ({', '.join(names)}); give each once")
    for f in factors:
        if not (math.isfinite(f.low) and math.isfinite(f.high) and f.low < f.high):
            raise InputError(f"--factor {f.name}={f.low}:{f.high}: expected finite LOW < HIGH")
    if not math.isfinite(target):
        raise InputError(f"--target {target}: expected a finite number")
    if not (math.isfinite(tol) and tol > 0):
        raise InputError(f"--tol {tol}: expected a positive number (response units)")
    k = len(factors)
    if initial < k + 2:
        raise InputError(f"--initial {initial}: the GP needs at least k + 2 = {k + 2} runs for {k} factor(s)")
    if batch_size < 1:
        raise InputError(f"--batch-size {batch_size}: expected ≥ 1")
    if replicates < 1:
        raise InputError(f"--replicates {replicates}: expected ≥ 1")
    if budget > MAX_BUDGET:
        raise InputError(f"--budget {budget}: at most {MAX_BUDGET} simulations per search folder")
    if budget < initial + 1:
        raise InputError(f"--budget {budget} is smaller than the initial design of {initial} runs plus one "
                         f"sequential run; give --budget ≥ {initial + 1} or a smaller --initial (≥ {k + 2})")


def resolve_settings(factors: Sequence[Factor], target: float, budget: int = 30, tol: float | None = None,
                     initial: int | None = None, batch_size: int | None = None, replicates: int = 3,
                     workers: int | None = None, scheduler: str | None = None,
                     cluster: str | None = None) -> tuple[float, int, int]:
    """The search's ``(tol, initial, batch_size)`` with their defaults (see :func:`sequential_search`), checked.

    Raises
    ------
    InputError
        A budget below the initial design plus one run, tol ≤ 0, fewer than k + 2 initial runs, …
    """
    k = len(factors)
    target = float(target)
    tol = float(tol) if tol is not None else 0.01 * abs(target)
    initial = int(initial) if initial is not None else 2 * k + 2
    if batch_size is None:
        if cluster is not None and cluster.partition(":")[2].isdigit():
            batch_size = int(cluster.partition(":")[2])
        elif workers is not None:
            batch_size = max(1, workers)
        elif scheduler is not None:
            batch_size = 1
        else:
            batch_size = os.cpu_count() or 1
    _check_inputs(factors, target, tol, budget, initial, batch_size, replicates)
    return tol, initial, batch_size


def _load_state(path: Path, settings: Mapping[str, Any]) -> dict[str, Any]:
    if not path.exists():
        return {"format": STATE_FORMAT, "format_version": STATE_VERSION, "settings": dict(settings), "batches": []}
    st = read_json(path, STATE_FORMAT)
    old = st.get("settings", {})
    diff = [k for k in _FIXED_SETTINGS if to_jsonable(old.get(k)) != to_jsonable(settings[k])]
    if diff:
        raise BatchError(f"{path}: this search folder was started with other {', '.join(diff)} "
                         f"(found {[old.get(k) for k in diff]}, this run {[settings[k] for k in diff]}); "
                         "use another --out folder or the same settings")
    return st


def _spec(pt: Mapping[str, Any]) -> RunSpec:
    return RunSpec(pt["run_id"], {k: float(v) for k, v in pt["params"].items()}, seed=int(pt["seed"]),
                   replicate=int(pt["replicate"]))


def _plan(kind: str, coded: np.ndarray, factors: Sequence[Factor], first_point: int, seed: int,
          replicate_of: Mapping[str, Any] | None = None, replicates_from: int = 2) -> dict[str, Any]:
    """A batch's record: one entry per run (run id s###, replicate, seed, coded and actual levels)."""
    names = [f.name for f in factors]
    runs = []
    if replicate_of is not None:
        p = replicate_of
        for r in range(replicates_from, replicates_from + len(coded)):
            runs.append({"run_id": p["run_id"], "point": p["point"], "replicate": r,
                         "seed": seed + 1000 * r + p["point"], "coded": dict(p["coded"]), "params": dict(p["factors"])})
    else:
        for i, z in enumerate(coded):
            pnum = first_point + i
            act = [float(f.to_actual(float(c))) for f, c in zip(factors, z)]
            runs.append({"run_id": f"s{pnum:03d}", "point": pnum, "replicate": 1, "seed": seed + 1000 + pnum,
                         "coded": {n: float(c) for n, c in zip(names, z)}, "params": dict(zip(names, act))})
    return {"kind": kind, "runs": runs}


def _observations(state: dict, root: Path, factors: Sequence[Factor]) -> tuple[list[dict], list[dict]]:
    """(evaluations in run order, distinct points) from the state's batches and the finished run folders."""
    evals, points = [], {}
    order = 0
    for b, batch in enumerate(state["batches"]):
        for r in batch["runs"]:
            doc = finished_result(root / _spec(r).folder_name, _spec(r))
            v = doc["result"].get("response") if doc is not None else None
            order += 1
            evals.append({"order": order, "run": _spec(r).folder_name, "run_id": r["run_id"], "point": r["point"],
                          "replicate": r["replicate"], "seed": r["seed"], "batch": b + 1, "kind": batch["kind"],
                          "factors": dict(r["params"]), "coded": dict(r["coded"]),
                          "response": float(v) if v is not None else None,
                          "status": "finished" if doc is not None else "missing",
                          "flags": (doc["result"].get("flags") or {}) if doc is not None else {}})
            p = points.setdefault(r["run_id"], {"point": r["point"], "run_id": r["run_id"], "factors": dict(r["params"]),
                                                "coded": dict(r["coded"]), "values": [], "n_runs": 0})
            p["n_runs"] += 1
            if v is not None:
                p["values"].append(float(v))
    pts = []
    for p in points.values():
        vals = p["values"]
        p.update(n=len(vals), mean=float(np.mean(vals)) if vals else None,
                 sd=float(np.std(vals, ddof=1)) if len(vals) > 1 else None)
        pts.append(p)
    pts.sort(key=lambda p: p["point"])
    return evals, pts


def _xy(evals: list[dict], names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    m = [e for e in evals if e["response"] is not None]
    return (np.array([[e["coded"][n] for n in names] for e in m], dtype=np.float64).reshape(-1, len(names)),
            np.array([e["response"] for e in m], dtype=np.float64))


def sequential_search(
    task: Callable[[RunSpec, Path], dict],
    factors: Sequence[Factor],
    target: float,
    out: str | os.PathLike,
    budget: int = 30,
    tol: float | None = None,
    initial: int | None = None,
    batch_size: int | None = None,
    replicates: int = 3,
    seed: int = 0,
    kernel: str = "matern52",
    restarts: int = 4,
    workers: int | None = None,
    scheduler: str | None = None,
    cluster: str | None = None,
    retries: int = 2,
    progress: Callable[[str, str, int, int], None] | None = None,
    on_batch: Callable[[int, str, int, int], None] | None = None,
    plot: bool = True,
    provenance_block: Mapping[str, Any] | None = None,
) -> SearchResult:
    """GP sequential design towards a target value (see the module docstring for the loop and stopping rule).

    Parameters
    ----------
    task : callable
        The batch task ``task(spec, folder) -> dict`` whose result field ``response`` is the response
        (:class:`gingercal.doe.scene_task.SceneTask`, or :class:`FunctionTask` for an analytic objective).
    factors : sequence of Factor
        The search box (actual units; coded ±1 at low/high).
    target : float
        T, response units.
    out : path
        Search folder: ``runs/`` (one folder per run), ``search_state.json``, ``optimise_search.json``,
        ``evaluations.csv``, ``search.png``.
    budget : int
        Most simulations, replicates included (≥ initial + 1, ≤ 999).
    tol : float, optional
        Tolerance of |simulated mean − T| and of the GP's SD at the recommended point (response units); default
        1 % of |T|.
    initial : int, optional
        Runs of the initial Latin hypercube (default 2k + 2, at least k + 2).
    batch_size : int, optional
        q, points per sequential batch (default: the number of workers: ``workers``, the N of ``cluster``
        ``local:N``, else 1 for ``workers=0`` or a scheduler, else the CPU count).
    replicates : int
        Runs of the recommended point before it can be declared converged (its mean is compared with T).
    seed : int
        Seeds the initial design, the candidates, the GP restarts and the run seeds (seed + 1000·replicate + point).
    kernel, restarts
        GP kernel and marginal-likelihood restarts (:func:`gingercal.doe.gp.fit_gp_arrays`).
    workers, scheduler, cluster, retries
        As :func:`gingercal.doe.batch.run_batch`.
    progress : callable(folder, status, done, total), optional
        Per run, from the batch runner.
    on_batch : callable(batch number, kind, simulations planned, budget), optional
        Called when a batch is planned.

    Returns
    -------
    SearchResult
        ``status`` ``converged``, ``budget`` or ``unreachable`` (the CLI exits 5 unless converged).

    Raises
    ------
    InputError
        Bad settings (budget below the initial design, tol ≤ 0, …).
    BatchError
        Runs failed after their retries (rerun the same command), or the folder holds a search with other settings.
    """
    from gingercal.doe.designs import latin_hypercube
    from gingercal.doe.gp import fit_gp_arrays

    t0 = time.perf_counter()
    factors = list(factors)
    k = len(factors)
    names = [f.name for f in factors]
    target = float(target)
    tol, initial, batch_size = resolve_settings(factors, target, budget, tol, initial, batch_size, replicates,
                                                workers, scheduler, cluster)
    out = Path(out)
    root = out / RUNS_DIR
    settings = {"method": "gp", "factors": [{"name": f.name, "low": f.low, "high": f.high, "unit": f.unit}
                                            for f in factors],
                "target": target, "tol": tol, "initial": initial, "replicates": replicates, "seed": seed,
                "kernel": kernel, "batch_size": batch_size, "budget": budget, "restarts": restarts}
    state_path = out / STATE_FILE
    state = _load_state(state_path, settings)
    state["settings"].update(budget=budget, batch_size=batch_size)
    if not state["batches"]:
        lhs = latin_hypercube(factors, initial, seed=seed, randomise=False).coded
        state["batches"].append(_plan("initial", lhs, factors, 1, seed))
        write_json(state_path, state)
    notes: list[str] = []
    status = message = None
    model = None
    b = 0
    # one pool (or Dask client) for the whole search, started when a run is to be done: a batch of q runs
    # should not pay for a pool start each time, and a finished search rerun starts none
    ex = None
    try:
        while True:
            # run every planned run not yet finished (a resumed search runs the planned batches first)
            while b < len(state["batches"]):
                specs = [_spec(r) for r in state["batches"][b]["runs"]]
                n_planned = sum(len(x["runs"]) for x in state["batches"][: b + 1])
                if on_batch:
                    on_batch(b + 1, state["batches"][b]["kind"], n_planned, budget)
                if ex is None and any(finished_result(root / sp.folder_name, sp) is None for sp in specs):
                    ex = make_executor(scheduler, cluster, workers)
                rep = run_batch(task, specs, root, retries=retries, executor=ex, progress=progress)
                if not rep.ok:
                    raise BatchError(f"{out}: {len(rep.failed)} run(s) of batch {b + 1} failed after {retries} retries "
                                     f"({'; '.join(f'{n}: {e}' for n, e in rep.failed.items())[:300]}); rerun the same "
                                     "command to retry them, finished runs are kept")
                b += 1
            used = sum(len(x["runs"]) for x in state["batches"])
            evals, points = _observations(state, root, factors)
            x, y = _xy(evals, names)
            left = budget - used
            next_point = max(p["point"] for p in points) + 1
            if len(y) < k + 2 or not np.ptp(y) > 0:
                # too few measured runs for a GP (piles with no measurable flank, a constant response): more random points
                if left <= 0:
                    status = "budget"
                    message = (f"budget of {budget} simulations spent with {len(y)} measured response(s): too few "
                               "for the GP; check the runs' flags")
                    break
                more = np.random.default_rng([seed, len(state["batches"])]).uniform(-1.0, 1.0, (min(batch_size, left), k))
                state["batches"].append(_plan("random", more, factors, next_point, seed))
                write_json(state_path, state)
                continue
            model, gp_notes = fit_gp_arrays(x, y, names, kernel=kernel, seed=seed, restarts=restarts)
            for n_ in gp_notes:
                if n_ not in notes:
                    notes.append(n_)
            post = _Posterior(model.gpr, x, y)
            xp = np.array([[p["coded"][n] for n in names] for p in points], dtype=np.float64)
            mu_p, sd_p = post.mu_sd(xp)
            for p, m_, s_ in zip(points, mu_p, sd_p):
                p["gp_mean"], p["gp_sd"] = float(m_), float(s_)
            measured = [i for i, p in enumerate(points) if p["n"] > 0]
            c = min(measured, key=lambda i: abs(mu_p[i] - target))
            cand = points[c]
            if cand["n"] >= replicates and abs(cand["mean"] - target) <= tol and cand["gp_sd"] <= tol:
                status = "converged"
                message = (f"point {cand['run_id']}: simulated mean {cand['mean']:.6g} over {cand['n']} runs is within "
                           f"{tol:g} of the target {target:g} and the GP's SD there is {cand['gp_sd']:.3g} ≤ {tol:g}")
                break
            # reach: the box under the GP, μ ± Z s over a Sobol sample and the evaluated points (s with the
            # uncertainty of the mean level: a fit that sees only noise must not call a target unreachable)
            probe = np.vstack([_candidates(k, seed + 104729, np.zeros((0, k))), xp])
            mu_b, _ = post.mu_sd(probe)
            sd_b = post.sd_with_mean_level(probe)
            lo, hi = float(np.min(mu_b - UNREACHABLE_Z * sd_b)), float(np.max(mu_b + UNREACHABLE_Z * sd_b))
            if target + tol < lo or target - tol > hi:
                status = "unreachable"
                message = (f"target {target:g} is outside what the GP reaches inside the box, {lo:.6g} to {hi:.6g} "
                           f"(mean ± {UNREACHABLE_Z:g} SD) after {used} simulations; nearest: {cand['run_id']} "
                           f"simulated {cand['mean']:.6g}; give a target in that range or widen the factor ranges")
                break
            if left <= 0:
                rmin, rmax = float(mu_b.min()), float(mu_b.max())
                status = "budget" if rmin - tol <= target <= rmax + tol else "unreachable"
                far = ("" if status == "budget" else
                       f"; the GP mean spans {rmin:.6g} to {rmax:.6g}: the target looks out of reach")
                message = (f"budget of {budget} simulations spent; best {cand['run_id']}: GP mean "
                           f"{cand['gp_mean']:.6g}, simulated mean {cand['mean']:.6g} over {cand['n']} run(s), "
                           f"GP SD {cand['gp_sd']:.3g} (tol {tol:g})" + far)
                break
            # replicate the candidate when the GP puts it within tol, or when what is left of the budget is no
            # more than one point's replicates (the search then ends on a replicated point, not a single run)
            if cand["n_runs"] < replicates and (abs(cand["gp_mean"] - target) <= tol or left <= replicates):
                r = min(replicates - cand["n_runs"], left)
                state["batches"].append(_plan("replicate", np.zeros((r, k)), factors, 0, seed, replicate_of=cand,
                                              replicates_from=cand["n_runs"] + 1))
            else:
                q = min(batch_size, left)
                z = propose_batch(post, xp, target, q, rng_seed=seed + 31 * len(state["batches"]))
                state["batches"].append(_plan("acquisition", z, factors, next_point, seed))
            write_json(state_path, state)
    finally:
        if ex is not None:
            ex.close()

    used = sum(len(x_["runs"]) for x_ in state["batches"])
    rec = None
    unc = None
    gp_stats: dict[str, Any] = {}
    if model is not None:
        rec = {"point": cand["point"], "run_id": cand["run_id"], "factors": dict(cand["factors"]),
               "coded": dict(cand["coded"]), "n": cand["n"], "mean": cand["mean"], "sd": cand["sd"],
               "values": list(cand["values"]), "gp_mean": cand["gp_mean"], "gp_sd": cand["gp_sd"],
               "error": cand["mean"] - target if cand["mean"] is not None else None,
               "error_percent": (100.0 * (cand["mean"] - target) / target
                                 if cand["mean"] is not None and target != 0 else None)}
        unc = consistent_set(post.mu_sd, factors, target, tol, seed=seed)
        gp_stats = {kk: v for kk, v in model.stats.items() if kk != "r2"}
    res = SearchResult(status, message, used, budget, target, tol, rec, unc, evals, points,
                       [{"batch": i + 1, "kind": bt["kind"], "runs": [r["run_id"] if r["replicate"] == 1 else
                                                                        f"{r['run_id']}_rep{r['replicate']}"
                                                                        for r in bt["runs"]]}
                        for i, bt in enumerate(state["batches"])],
                       gp_stats, dict(state["settings"]), time.perf_counter() - t0, notes=notes,
                       provenance=dict(provenance_block or provenance("optimise search", {}, settings)))
    res.csv_path = write_evaluations_csv(out / CSV_FILE, evals, names)
    if plot and model is not None:
        res.plot_path = search_plot(post, model, factors, points, rec, unc, target, tol, out / PLOT_FILE)
    res.summary_path = write_json(out / SUMMARY_FILE, res.to_json())
    log.info("optimise search %s: %s after %d simulations", out, status, used)
    return res


def write_evaluations_csv(path: Path, evals: list[dict], names: Sequence[str]) -> Path:
    """Every run as a row (order, run, point, replicate, seed, batch, kind, factors, response): a plain CSV that
    ``optimise fit --method gp`` reads (coding from each column's min/max, or ``--levels``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["order", "run", "point", "replicate", "seed", "batch", "kind", *names, "response"])
    for e in evals:
        w.writerow([e["order"], e["run"], e["point"], e["replicate"], e["seed"], e["batch"], e["kind"],
                    *(repr(float(e["factors"][n])) for n in names),
                    "" if e["response"] is None else repr(float(e["response"]))])
    return atomic_write_text(path, buf.getvalue())


def search_plot(post: _Posterior, model, factors: Sequence[Factor], points: list[dict], rec: dict | None,
                unc: dict | None, target: float, tol: float, path: Path) -> Path:
    """GP mean over the two most influential factors (shortest length scales; the others held at the
    recommended point), the target's contour and ±tol, the slice's consistent region shaded, the projection of
    the sampled consistent set as dots, the evaluated points numbered in order, the recommended point starred."""
    from gingercal.doe.plots import _figure, _save

    plt = _figure()
    names = [f.name for f in factors]
    k = len(factors)
    held = np.array([rec["coded"][n] for n in names]) if rec else np.zeros(k)
    xp = np.array([[p["coded"][n] for n in names] for p in points])
    lab = lambda f: f.name + ("" if f.unit in ("", "1") else f" ({f.unit})")  # noqa: E731
    if k == 1:
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        g = np.linspace(-1, 1, 200)[:, None]
        mu, sd = post.mu_sd(g)
        xa = factors[0].to_actual(g[:, 0])
        ax.plot(xa, mu, color="tab:blue", label="GP mean")
        ax.fill_between(xa, mu - 2 * sd, mu + 2 * sd, color="tab:blue", alpha=0.2, label="± 2 SD")
        ax.axhspan(target - tol, target + tol, color="tab:green", alpha=0.2, label=f"target {target:g} ± {tol:g}")
        for p in points:
            for v in p["values"]:
                ax.plot(p["factors"][names[0]], v, "o", color="k", ms=4)
            ax.annotate(str(p["point"]), (p["factors"][names[0]], p["mean"] if p["mean"] is not None else target),
                        fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel(lab(factors[0]))
        ax.set_ylabel("response")
        ax.legend(fontsize=8)
        ax.set_title("GP sequential design")
        return _save(fig, path)
    ls = np.asarray(list(model.stats["length_scales_coded"].values()), dtype=float)
    i, j = (int(v) for v in np.argsort(ls, kind="stable")[:2])
    n = 80
    g = np.linspace(-1.0, 1.0, n)
    G1, G2 = np.meshgrid(g, g)
    X = np.tile(held, (n * n, 1))
    X[:, i], X[:, j] = G1.ravel(), G2.ravel()
    mu, sd = post.mu_sd(X)
    P = p_within(mu, sd, target, tol).reshape(n, n)
    M = mu.reshape(n, n)
    A1, A2 = factors[i].to_actual(G1), factors[j].to_actual(G2)
    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    cf = ax.contourf(A1, A2, M, levels=20, cmap="viridis")
    fig.colorbar(cf, ax=ax, label="GP mean")
    if M.min() < target < M.max():
        ax.contour(A1, A2, M, levels=[target], colors="w", linewidths=2.0)
    for lv in (target - tol, target + tol):
        if M.min() < lv < M.max():
            ax.contour(A1, A2, M, levels=[lv], colors="w", linewidths=0.8, linestyles="--")
    if P.max() >= CONSISTENT_P:
        ax.contourf(A1, A2, P, levels=[CONSISTENT_P, 1.01], colors="none", hatches=["///"])
        ax.contour(A1, A2, P, levels=[CONSISTENT_P], colors="tab:orange", linewidths=1.2)
    if unc and unc["coded"]:
        C = np.asarray(unc["coded"])
        ax.scatter(factors[i].to_actual(C[:, i]), factors[j].to_actual(C[:, j]), s=3, color="tab:orange", alpha=0.35,
                   label=f"consistent set, all factors ({unc['n_consistent']} of {unc['n_sampled']})")
    ax.scatter(factors[i].to_actual(xp[:, i]), factors[j].to_actual(xp[:, j]), s=22, color="k", zorder=5,
               label="evaluated (numbered in order)")
    for p, z in zip(points, xp):
        ax.annotate(str(p["point"]), (factors[i].to_actual(z[i]), factors[j].to_actual(z[j])), fontsize=7,
                    color="w", xytext=(3, 3), textcoords="offset points", zorder=6)
    if rec:
        ax.scatter([rec["factors"][names[i]]], [rec["factors"][names[j]]], marker="*", s=220, color="tab:red",
                   edgecolor="w", zorder=7, label=f"recommended {rec['run_id']}")
    others = ", ".join(f"{names[m]}={factors[m].to_actual(held[m]):.4g}" for m in range(k) if m not in (i, j))
    ax.set_title(f"GP mean, target {target:g} (white), P(|f−T|<{tol:g}) ≥ {CONSISTENT_P:g} hatched"
                 + (f"\nslice at {others}" if others else ""), fontsize=9)
    ax.set_xlabel(lab(factors[i]))
    ax.set_ylabel(lab(factors[j]))
    ax.set_xlim(factors[i].low, factors[i].high)
    ax.set_ylim(factors[j].low, factors[j].high)
    # below the axes: inside, it would hide evaluated points
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2, framealpha=0.8)
    return _save(fig, path)


def optimise_search(
    out: str | os.PathLike,
    factors: Sequence[Factor],
    target: float,
    materials: str | os.PathLike,
    scene: str | None = "repose",
    clump: str | os.PathLike | None = None,
    population: str | os.PathLike | None = None,
    mapping: Mapping[str, str] | None = None,
    flank: str = "pooled",
    scene_file: str | os.PathLike | None = None,
    options: Mapping[str, Any] | None = None,
    method: str = "gp",
    task: Callable[[RunSpec, Path], dict] | None = None,
    measure: str = "image",
    **search: Any,
) -> SearchResult:
    """The ``gingercal optimise search`` step: :func:`sequential_search` on a scene's simulations.

    Parameters
    ----------
    out : path
        Search folder (``runs/`` as ``optimise run``'s, with its ``batch_key.json``; the state, summary, CSV, plot).
    factors : sequence of Factor
        The search box; each factor needs a materials target (``mapping`` over ``optimise run``'s defaults e1, f3, f4).
    target : float
        The measured response to reach (repose: the angle, degrees).
    materials, scene, clump, population, mapping, flank, scene_file, options, measure
        As :func:`gingercal.doe.scene_task.optimise_run`.
    method : str
        ``gp`` (the only sequential method).
    task : callable, optional
        Use this batch task instead of the scene's (tests).
    **search
        :func:`sequential_search`'s keywords (budget, tol, initial, batch_size, replicates, seed, kernel, workers,
        scheduler, cluster, retries, progress, on_batch).
    """
    from gingercal.doe.scene_task import SceneTask, _check_batch_key, prepare_task

    if method != "gp":
        raise InputError(f"--method {method!r}: optimise search has gp; for the response-surface path use "
                         "optimise design, run and fit")
    names = [f.name for f in factors]
    built, scene, observable, targets = prepare_task(names, materials, scene, clump, population, mapping, flank,
                                                     scene_file, options, "optimise search", measure)
    for f in factors:  # the box's corners must be valid material values before anything runs
        for v in (f.low, f.high):
            built.materials_for(RunSpec("check", {g.name: (v if g is f else g.low) for g in factors}))
    use = built if task is None else task
    keys = ("budget", "tol", "initial", "batch_size", "replicates", "workers", "scheduler", "cluster")
    resolve_settings(factors, target, **{k: search[k] for k in keys if k in search})  # bad settings: before any file
    if isinstance(use, SceneTask):
        _check_batch_key(Path(out) / RUNS_DIR, use)
    settings = {k: v for k, v in search.items() if k not in ("progress", "on_batch")}
    prov = provenance("optimise search", {"materials": materials,
                                          **({"clump": clump} if clump else {"population": population}),
                                          **({"scene_file": scene_file} if scene_file else {})},
                      {"scene": scene, "observable": observable, "flank": flank, "target": target,
                       "factors": [f.__dict__ for f in factors], "map": {f: f"{s}.{p}" for f, (s, p) in targets.items()},
                       "options": dict(options or {}), "method": method, **settings})
    res = sequential_search(use, factors, target, out, provenance_block=prov, **search)
    return res


__all__ = ["CSV_FILE", "FORMAT", "FunctionTask", "PLOT_FILE", "STATE_FILE", "SUMMARY_FILE", "SearchResult",
           "consistent_set", "optimise_search", "p_within", "propose_batch", "sequential_search", "target_ei"]
